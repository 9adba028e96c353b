"""numba loops of the 2D rigid step (imported only when numba is; see :mod:`perifem.rigid.integrator`).

The same floating-point operations as the complex-number numpy path, in the same order, so both
give the same node states and body loads; module-level for numba's disk cache.
"""
import numba
import numpy as np

_JIT = numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")


@_JIT
def move_nodes_2d(pos, vel, node_body, r, xn, vn):
    """Node positions ``xn`` and velocities ``vn`` (n, 2) of bodies at ``pos`` (x, y, angle) and
    ``vel`` (vx, vy, omega), node offsets ``r`` in the body frame."""
    nb = pos.shape[0]
    c, s = np.empty(nb), np.empty(nb)
    for b in range(nb):
        c[b], s[b] = np.cos(pos[b, 2]), np.sin(pos[b, 2])
    for i in range(node_body.shape[0]):
        b = node_body[i]
        ax = c[b] * r[i, 0] - s[b] * r[i, 1]
        ay = c[b] * r[i, 1] + s[b] * r[i, 0]
        xn[i, 0], xn[i, 1] = pos[b, 0] + ax, pos[b, 1] + ay
        w = vel[b, 2]
        vn[i, 0], vn[i, 1] = vel[b, 0] + (0.0 * ax - w * ay), vel[b, 1] + (0.0 * ay + w * ax)


@_JIT
def loads_2d(xn, f, pos, node_body, weight, load):
    """Body loads ``load`` (N, 3: fx, fy, torque) from the node forces ``f`` at ``xn`` plus ``weight``."""
    nb = load.shape[0]
    acc = np.zeros((nb, 3))
    for i in range(node_body.shape[0]):
        b = node_body[i]
        lx, ly = xn[i, 0] - pos[b, 0], xn[i, 1] - pos[b, 1]
        acc[b, 0] += f[i, 0]
        acc[b, 1] += f[i, 1]
        acc[b, 2] += lx * f[i, 1] + (-ly) * f[i, 0]
    for b in range(nb):
        load[b, 0], load[b, 1], load[b, 2] = weight[b, 0] + acc[b, 0], weight[b, 1] + acc[b, 1], acc[b, 2]


@_JIT
def move_nodes_3d(x, v, R, w, node_body, r, xn, vn):
    """Node positions ``xn`` and velocities ``vn`` (n, 3) of bodies at ``x`` with rotations ``R``
    (N, 3, 3), velocities ``v`` and space-frame angular velocities ``w``; offsets ``r`` in the
    body (principal) frame: arm = R r, xn = x + arm, vn = v + w x arm. The three terms of R r
    are summed as numpy's ``einsum("nij,nj->ni")`` sums them, (0 + 2) + 1 (the numpy path's order;
    ``tests/test_rigid_kernels.py`` checks it bit for bit)."""
    for i in range(node_body.shape[0]):
        b = node_body[i]
        a0 = (R[b, 0, 0] * r[i, 0] + R[b, 0, 2] * r[i, 2]) + R[b, 0, 1] * r[i, 1]
        a1 = (R[b, 1, 0] * r[i, 0] + R[b, 1, 2] * r[i, 2]) + R[b, 1, 1] * r[i, 1]
        a2 = (R[b, 2, 0] * r[i, 0] + R[b, 2, 2] * r[i, 2]) + R[b, 2, 1] * r[i, 1]
        xn[i, 0], xn[i, 1], xn[i, 2] = x[b, 0] + a0, x[b, 1] + a1, x[b, 2] + a2
        vn[i, 0] = v[b, 0] + (w[b, 1] * a2 - w[b, 2] * a1)
        vn[i, 1] = v[b, 1] + (w[b, 2] * a0 - w[b, 0] * a2)
        vn[i, 2] = v[b, 2] + (w[b, 0] * a1 - w[b, 1] * a0)


@_JIT
def loads_3d(xn, f, x, node_body, weight, force, torque):
    """Body forces ``force`` (weight plus the node forces ``f``) and torques ``torque`` (N, 3),
    arm x f with the arm xn - x, summed over the nodes in order."""
    nb = force.shape[0]
    acc = np.zeros((nb, 6))
    for i in range(node_body.shape[0]):
        b = node_body[i]
        l0, l1, l2 = xn[i, 0] - x[b, 0], xn[i, 1] - x[b, 1], xn[i, 2] - x[b, 2]
        acc[b, 0] += f[i, 0]
        acc[b, 1] += f[i, 1]
        acc[b, 2] += f[i, 2]
        acc[b, 3] += l1 * f[i, 2] - l2 * f[i, 1]
        acc[b, 4] += l2 * f[i, 0] - l0 * f[i, 2]
        acc[b, 5] += l0 * f[i, 1] - l1 * f[i, 0]
    for b in range(nb):
        for d in range(3):
            force[b, d] = weight[b, d] + acc[b, d]
            torque[b, d] = acc[b, 3 + d]
