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
