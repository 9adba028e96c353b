"""numba loops of the 2D modal step (imported only when numba is; see :mod:`perifem.modal.body`).

One pass over the contact nodes each, the elastic displacements and the modal forces included
(no dense products, no intermediate node arrays): the node states on the deformed grains from
the amplitudes and their rates, and the grains' loads (force, torque) with the modal forces
Phi^T R^T f. A node's mode rows are ``phi[node_row[i], :, :node_k[i]]`` (one table row per
boundary node of each grain type). The sums over modes and over a grain's nodes run in order;
numpy's dense products (the reference path) may order them otherwise: both agree to rounding
(``tests/test_modal.py``). Module-level for numba's disk cache.
"""
import numba
import numpy as np

_JIT = numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")


@_JIT
def place_nodes_2d(pos, vel, node_body, node_row, node_k, phi, q, qdot, X, xn, vn):
    """Positions ``xn`` and velocities ``vn`` (n, 2) of nodes at body-frame offsets ``X`` with the
    elastic displacements Phi q and rates Phi qdot (body frame) of grains at ``pos`` (x, y, angle)
    with velocities ``vel`` (vx, vy, omega) and amplitudes ``q``, rates ``qdot`` (N, k_max)."""
    n = node_body.shape[0]
    i = 0
    while i < n:  # a run of nodes of one grain: its values loaded once
        b = node_body[i]
        c, s = np.cos(pos[b, 2]), np.sin(pos[b, 2])
        px, py, vx, vy, w = pos[b, 0], pos[b, 1], vel[b, 0], vel[b, 1], vel[b, 2]
        while i < n and node_body[i] == b:
            r = node_row[i]
            ux, uy, dx, dy = 0.0, 0.0, 0.0, 0.0
            for j in range(node_k[i]):
                ux += phi[r, 0, j] * q[b, j]
                uy += phi[r, 1, j] * q[b, j]
                dx += phi[r, 0, j] * qdot[b, j]
                dy += phi[r, 1, j] * qdot[b, j]
            ux, uy = X[i, 0] + ux, X[i, 1] + uy
            ax, ay = c * ux - s * uy, s * ux + c * uy
            xn[i, 0], xn[i, 1] = px + ax, py + ay
            vn[i, 0] = vx - w * ay + (c * dx - s * dy)
            vn[i, 1] = vy + w * ax + (s * dx + c * dy)
            i += 1


@_JIT
def loads_2d(xn, f, pos, node_body, node_row, node_k, phi, weight, load, modal_force):
    """Grain loads ``load`` (N, 3: fx, fy, torque; ``weight`` added) and modal forces
    ``modal_force`` (N, k_max; Phi^T R^T f, zero beyond a grain's modes) of the node forces ``f``
    at ``xn``."""
    nb = load.shape[0]
    acc = np.zeros((nb, 3))
    modal_force[:, :] = 0.0
    n = node_body.shape[0]
    i = 0
    while i < n:  # a run of nodes of one grain: its sums in registers
        b = node_body[i]
        c, s = np.cos(pos[b, 2]), np.sin(pos[b, 2])
        sx, sy, st = acc[b, 0], acc[b, 1], acc[b, 2]
        px, py = pos[b, 0], pos[b, 1]
        while i < n and node_body[i] == b:
            fx, fy = f[i, 0], f[i, 1]
            sx += fx
            sy += fy
            st += (xn[i, 0] - px) * fy - (xn[i, 1] - py) * fx
            bx, by = c * fx + s * fy, c * fy - s * fx  # R^T f
            r = node_row[i]
            for j in range(node_k[i]):
                modal_force[b, j] += bx * phi[r, 0, j] + by * phi[r, 1, j]
            i += 1
        acc[b, 0], acc[b, 1], acc[b, 2] = sx, sy, st
    for b in range(nb):
        load[b, 0], load[b, 1], load[b, 2] = weight[b, 0] + acc[b, 0], weight[b, 1] + acc[b, 1], acc[b, 2]
