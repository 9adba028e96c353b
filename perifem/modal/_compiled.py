"""numba loops of the 2D modal step (imported only when numba is; see :mod:`perifem.modal.body`).

Contact node states on the deformed grains and the grains' loads (force, torque, modal forces)
from the node forces, one pass over the nodes each; module-level for numba's disk cache.
"""
import numba
import numpy as np

_JIT = numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")


@_JIT
def place_nodes_2d(pos, vel, q, qdot, node_body, X, phi, xn, vn):
    """Positions ``xn`` and velocities ``vn`` (n, 2) of nodes at body-frame offsets ``X`` with mode
    rows ``phi`` (n, 2, k) on grains at ``pos`` (x, y, angle), ``vel`` (vx, vy, omega) with modal
    amplitudes ``q`` and rates ``qdot`` (N, k)."""
    nb, k = pos.shape[0], q.shape[1]
    c, s = np.empty(nb), np.empty(nb)
    for b in range(nb):
        c[b], s[b] = np.cos(pos[b, 2]), np.sin(pos[b, 2])
    for i in range(node_body.shape[0]):
        b = node_body[i]
        ux, uy, wx, wy = X[i, 0], X[i, 1], 0.0, 0.0
        for m in range(k):
            ux += phi[i, 0, m] * q[b, m]
            uy += phi[i, 1, m] * q[b, m]
            wx += phi[i, 0, m] * qdot[b, m]
            wy += phi[i, 1, m] * qdot[b, m]
        ax, ay = c[b] * ux - s[b] * uy, s[b] * ux + c[b] * uy
        xn[i, 0], xn[i, 1] = pos[b, 0] + ax, pos[b, 1] + ay
        w = vel[b, 2]
        vn[i, 0] = vel[b, 0] - w * ay + (c[b] * wx - s[b] * wy)
        vn[i, 1] = vel[b, 1] + w * ax + (s[b] * wx + c[b] * wy)


@_JIT
def loads_2d(xn, f, pos, node_body, phi, weight, load, modal):
    """Grain loads ``load`` (N, 3: fx, fy, torque; ``weight`` added) and modal forces ``modal``
    (N, k: phi^T R^T f) from the node forces ``f`` at ``xn``."""
    nb, k = load.shape[0], modal.shape[1]
    c, s = np.empty(nb), np.empty(nb)
    for b in range(nb):
        c[b], s[b] = np.cos(pos[b, 2]), np.sin(pos[b, 2])
    acc = np.zeros((nb, 3))
    modal[:] = 0.0
    for i in range(node_body.shape[0]):
        b = node_body[i]
        fx, fy = f[i, 0], f[i, 1]
        acc[b, 0] += fx
        acc[b, 1] += fy
        acc[b, 2] += (xn[i, 0] - pos[b, 0]) * fy - (xn[i, 1] - pos[b, 1]) * fx
        gx, gy = c[b] * fx + s[b] * fy, c[b] * fy - s[b] * fx  # R^T f
        for m in range(k):
            modal[b, m] += phi[i, 0, m] * gx + phi[i, 1, m] * gy
    for b in range(nb):
        load[b, 0], load[b, 1], load[b, 2] = weight[b, 0] + acc[b, 0], weight[b, 1] + acc[b, 1], acc[b, 2]
