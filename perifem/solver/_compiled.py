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
