"""numba loops of the 2D modal step (imported only when numba is; see :mod:`perifem.modal.body`).

Contact node states on the deformed grains from their elastic displacements, and the grains'
loads (force, torque) with the node forces in the body frames (for the modal forces), one pass
over the nodes each; module-level for numba's disk cache.
"""
import numba
import numpy as np

_JIT = numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")


@_JIT
def place_nodes_2d(pos, vel, node_body, X, u, udot, xn, vn):
    """Positions ``xn`` and velocities ``vn`` (n, 2) of nodes at body-frame offsets ``X`` with elastic
    displacements ``u`` and rates ``udot`` (body frame) on grains at ``pos`` (x, y, angle) and
    ``vel`` (vx, vy, omega)."""
    nb = pos.shape[0]
    c, s = np.empty(nb), np.empty(nb)
    for b in range(nb):
        c[b], s[b] = np.cos(pos[b, 2]), np.sin(pos[b, 2])
    for i in range(node_body.shape[0]):
        b = node_body[i]
        ux, uy = X[i, 0] + u[i, 0], X[i, 1] + u[i, 1]
        ax, ay = c[b] * ux - s[b] * uy, s[b] * ux + c[b] * uy
        xn[i, 0], xn[i, 1] = pos[b, 0] + ax, pos[b, 1] + ay
        w = vel[b, 2]
        vn[i, 0] = vel[b, 0] - w * ay + (c[b] * udot[i, 0] - s[b] * udot[i, 1])
        vn[i, 1] = vel[b, 1] + w * ax + (s[b] * udot[i, 0] + c[b] * udot[i, 1])


@_JIT
def loads_2d(xn, f, pos, node_body, weight, load, f_body):
    """Grain loads ``load`` (N, 3: fx, fy, torque; ``weight`` added) from the node forces ``f`` at
    ``xn``, and the forces in the body frames, ``f_body`` = R^T f (n, 2)."""
    nb = load.shape[0]
    c, s = np.empty(nb), np.empty(nb)
    for b in range(nb):
        c[b], s[b] = np.cos(pos[b, 2]), np.sin(pos[b, 2])
    acc = np.zeros((nb, 3))
    for i in range(node_body.shape[0]):
        b = node_body[i]
        fx, fy = f[i, 0], f[i, 1]
        acc[b, 0] += fx
        acc[b, 1] += fy
        acc[b, 2] += (xn[i, 0] - pos[b, 0]) * fy - (xn[i, 1] - pos[b, 1]) * fx
        f_body[i, 0], f_body[i, 1] = c[b] * fx + s[b] * fy, c[b] * fy - s[b] * fx
    for b in range(nb):
        load[b, 0], load[b, 1], load[b, 2] = weight[b, 0] + acc[b, 0], weight[b, 1] + acc[b, 1], acc[b, 2]
