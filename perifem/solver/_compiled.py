"""numba loops of the coupled Velocity-Verlet step (imported only when numba is; see
:mod:`perifem.solver.stepper`).

Each performs the floating-point operations of the numpy expressions it replaces, in the same
order (grain sums in node order, as ``np.bincount``), so both paths give the same trajectories bit
for bit; one pass each instead of numpy's several passes and temporaries. Module level for
numba's disk cache.
"""
import numba
import numpy as np

_JIT = numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")


@_JIT
def grain_mean_velocity(grain, mass, v, grain_mass, out):
    """``out[n] <- sum_{grain} m v / M`` of node n's grain (m/s), (n, dim); ``grain`` local ids."""
    n, dim = v.shape
    p = np.zeros((grain_mass.shape[0], dim))
    for d in range(dim):
        for k in range(n):
            p[grain[k], d] += mass[k] * v[k, d]
    for g in range(grain_mass.shape[0]):
        for d in range(dim):
            p[g, d] = p[g, d] / grain_mass[g]
    for k in range(n):
        for d in range(dim):
            out[k, d] = p[grain[k], d]


@_JIT
def accelerate(f, mass, gravity, fixed, a):
    """``a <- f / m + g`` (m/s^2), zero on fixed nodes; (n, dim) arrays."""
    n, dim = f.shape
    for k in range(n):
        for d in range(dim):
            a[k, d] = 0.0 if fixed[k] else f[k, d] / mass[k] + gravity[d]


@_JIT
def kick(v, a, half):
    """``v <- v + half a`` (flat arrays)."""
    for k in range(v.shape[0]):
        v[k] += half * a[k]


@_JIT
def kick_drift(v, a, x, half, dt):
    """``v <- v + half a``, then ``x <- x + dt v`` (flat arrays)."""
    for k in range(v.shape[0]):
        v[k] += half * a[k]
        x[k] += dt * v[k]


@_JIT
def within(x, x0, span):
    """Whether every ``|x - x0| < span`` (False for NaN; flat arrays)."""
    for k in range(x.shape[0]):
        if not abs(x[k] - x0[k]) < span:
            return False
    return True


@_JIT
def rigid_moments(nodes, group, mass, total, x, v, centre, given, mean, moment, inertia):
    """Per group of the nodes ``nodes`` (rows of ``x``, ``v``; ``group``, ``mass`` per entry): the
    centre of mass into ``centre`` (unless ``given``), the mean velocity ``mean``, the angular
    momentum ``moment`` about the centre ((g, 1) 2D z, (g, 3) 3D) and the inertia ``inertia``
    ((g, 1): sum m |r|^2; (g, 9): the tensor); outputs zeroed on entry; every sum in node order,
    as bincount's (:mod:`perifem.solver.rigid_fit`)."""
    dim = x.shape[1]
    for q in range(nodes.shape[0]):
        k, g = nodes[q], group[q]
        for d in range(dim):
            if not given:
                centre[g, d] += mass[q] * x[k, d]
            mean[g, d] += mass[q] * v[k, d]
    for g in range(total.shape[0]):
        for d in range(dim):
            if not given:
                centre[g, d] = centre[g, d] / total[g]
            mean[g, d] = mean[g, d] / total[g]
    r = np.empty(3)
    u = np.empty(3)
    for q in range(nodes.shape[0]):
        k, g = nodes[q], group[q]
        if dim == 2:
            r0, r1 = x[k, 0] - centre[g, 0], x[k, 1] - centre[g, 1]
            u0, u1 = v[k, 0] - mean[g, 0], v[k, 1] - mean[g, 1]
            moment[g, 0] += mass[q] * (r0 * u1 - r1 * u0)
            inertia[g, 0] += mass[q] * (r0 * r0 + r1 * r1)
            continue
        for d in range(3):
            r[d] = x[k, d] - centre[g, d]
            u[d] = v[k, d] - mean[g, d]
        rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
        for i in range(3):
            a, b = (i + 1) % 3, (i + 2) % 3
            moment[g, i] += mass[q] * (r[a] * u[b] - r[b] * u[a])
            for j in range(3):
                inertia[g, 3 * i + j] += mass[q] * (rr * (1.0 if i == j else 0.0) - r[i] * r[j])


@_JIT
def relax_to_rigid(nodes, group, x, v, centre, mean, spin, factor):
    """``v[nodes] <- rigid + (v[nodes] - rigid) factor`` with the rigid velocity
    ``mean + spin x (x - centre)`` of each node's group (spin (g, 1) 2D, (g, 3) 3D; ``group`` per
    entry of ``nodes``; :mod:`perifem.solver.internal_damping`)."""
    dim = x.shape[1]
    w = np.empty(dim)
    for q in range(nodes.shape[0]):
        k, g = nodes[q], group[q]
        if dim == 2:
            r0, r1 = x[k, 0] - centre[g, 0], x[k, 1] - centre[g, 1]
            w[0] = mean[g, 0] + (-spin[g, 0] * r1)
            w[1] = mean[g, 1] + spin[g, 0] * r0
        else:
            r0, r1, r2 = x[k, 0] - centre[g, 0], x[k, 1] - centre[g, 1], x[k, 2] - centre[g, 2]
            w[0] = mean[g, 0] + (spin[g, 1] * r2 - spin[g, 2] * r1)
            w[1] = mean[g, 1] + (spin[g, 2] * r0 - spin[g, 0] * r2)
            w[2] = mean[g, 2] + (spin[g, 0] * r1 - spin[g, 1] * r0)
        for d in range(dim):
            v[k, d] = w[d] + (v[k, d] - w[d]) * factor[q]
