"""numba loops of the rigid step (imported only when numba is; see :mod:`perifem.rigid.integrator`):
node placement and load sums in 2D and 3D, the 3D free-rotor drift.

The same floating-point operations as the numpy path, in the same order, so both give the same
node states, body loads and orientations (``tests/test_rigid_kernels.py``: the same trajectory
bit for bit); module-level for numba's disk cache.
"""
import numba
import numpy as np

_JIT = numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")


@_JIT
def move_nodes_2d(pos, vel, node_body, r, live, xn, vn):
    """Positions ``xn`` and velocities ``vn`` (n, 2) of the nodes ``live`` (sorted indices; the
    other rows are left as they are) of bodies at ``pos`` (x, y, angle) and ``vel`` (vx, vy,
    omega), node offsets ``r`` in the body frame."""
    nb = pos.shape[0]
    c, s = np.empty(nb), np.empty(nb)
    for b in range(nb):
        c[b], s[b] = np.cos(pos[b, 2]), np.sin(pos[b, 2])
    n = live.shape[0]
    k = 0
    while k < n:  # a run of nodes of one body: its values loaded once
        b = node_body[live[k]]
        cb, sb, px, py, vx, vy, w = c[b], s[b], pos[b, 0], pos[b, 1], vel[b, 0], vel[b, 1], vel[b, 2]
        while k < n and node_body[live[k]] == b:
            i = live[k]
            ax = cb * r[i, 0] - sb * r[i, 1]
            ay = cb * r[i, 1] + sb * r[i, 0]
            xn[i, 0], xn[i, 1] = px + ax, py + ay
            vn[i, 0], vn[i, 1] = vx + (0.0 * ax - w * ay), vy + (0.0 * ay + w * ax)
            k += 1


@_JIT
def loads_2d(xn, f, pos, node_body, live, weight, load):
    """Body loads ``load`` (N, 3: fx, fy, torque) from the node forces ``f`` at ``xn`` plus
    ``weight``, summed over the nodes ``live`` (sorted indices; the forces elsewhere are zero)."""
    nb = load.shape[0]
    acc = np.zeros((nb, 3))
    n = live.shape[0]
    k = 0
    while k < n:  # a run of nodes of one body: its sums in registers, the same additions in order
        b = node_body[live[k]]
        sx, sy, st = acc[b, 0], acc[b, 1], acc[b, 2]
        px, py = pos[b, 0], pos[b, 1]
        while k < n and node_body[live[k]] == b:
            i = live[k]
            lx, ly = xn[i, 0] - px, xn[i, 1] - py
            sx += f[i, 0]
            sy += f[i, 1]
            st += lx * f[i, 1] + (-ly) * f[i, 0]
            k += 1
        acc[b, 0], acc[b, 1], acc[b, 2] = sx, sy, st
    for b in range(nb):
        load[b, 0], load[b, 1], load[b, 2] = weight[b, 0] + acc[b, 0], weight[b, 1] + acc[b, 1], acc[b, 2]


@_JIT
def move_nodes_3d(x, v, R, w, node_body, r, live, xn, vn):
    """Positions ``xn`` and velocities ``vn`` (n, 3) of the nodes ``live`` (sorted indices) of bodies at ``x`` with rotations ``R``
    (N, 3, 3), velocities ``v`` and space-frame angular velocities ``w``; offsets ``r`` in the
    body (principal) frame: arm = R r, xn = x + arm, vn = v + w x arm. The three terms of R r
    are summed as numpy's ``einsum("nij,nj->ni")`` sums them, (0 + 2) + 1 (the numpy path's order;
    ``tests/test_rigid_kernels.py`` checks it bit for bit)."""
    n = live.shape[0]
    k = 0
    while k < n:  # a run of nodes of one body: its values loaded once
        b = node_body[live[k]]
        r00, r01, r02, r10, r11, r12 = R[b, 0, 0], R[b, 0, 1], R[b, 0, 2], R[b, 1, 0], R[b, 1, 1], R[b, 1, 2]
        r20, r21, r22 = R[b, 2, 0], R[b, 2, 1], R[b, 2, 2]
        x0, x1, x2, v0, v1, v2 = x[b, 0], x[b, 1], x[b, 2], v[b, 0], v[b, 1], v[b, 2]
        w0, w1, w2 = w[b, 0], w[b, 1], w[b, 2]
        while k < n and node_body[live[k]] == b:
            i = live[k]
            a0 = (r00 * r[i, 0] + r02 * r[i, 2]) + r01 * r[i, 1]
            a1 = (r10 * r[i, 0] + r12 * r[i, 2]) + r11 * r[i, 1]
            a2 = (r20 * r[i, 0] + r22 * r[i, 2]) + r21 * r[i, 1]
            xn[i, 0], xn[i, 1], xn[i, 2] = x0 + a0, x1 + a1, x2 + a2
            vn[i, 0] = v0 + (w1 * a2 - w2 * a1)
            vn[i, 1] = v1 + (w2 * a0 - w0 * a2)
            vn[i, 2] = v2 + (w0 * a1 - w1 * a0)
            k += 1


@_JIT
def loads_3d(xn, f, x, node_body, live, weight, force, torque):
    """Body forces ``force`` (weight plus the node forces ``f``) and torques ``torque`` (N, 3),
    arm x f with the arm xn - x, summed over the nodes ``live`` in order (sorted indices; the
    forces elsewhere are zero)."""
    nb = force.shape[0]
    acc = np.zeros((nb, 6))
    n = live.shape[0]
    k = 0
    while k < n:  # a run of nodes of one body: its sums in registers, the same additions in order
        b = node_body[live[k]]
        s0, s1, s2, s3, s4, s5 = acc[b, 0], acc[b, 1], acc[b, 2], acc[b, 3], acc[b, 4], acc[b, 5]
        x0, x1, x2 = x[b, 0], x[b, 1], x[b, 2]
        while k < n and node_body[live[k]] == b:
            i = live[k]
            l0, l1, l2 = xn[i, 0] - x0, xn[i, 1] - x1, xn[i, 2] - x2
            s0 += f[i, 0]
            s1 += f[i, 1]
            s2 += f[i, 2]
            s3 += l1 * f[i, 2] - l2 * f[i, 1]
            s4 += l2 * f[i, 0] - l0 * f[i, 2]
            s5 += l0 * f[i, 1] - l1 * f[i, 0]
            k += 1
        acc[b, 0], acc[b, 1], acc[b, 2], acc[b, 3], acc[b, 4], acc[b, 5] = s0, s1, s2, s3, s4, s5
    for b in range(nb):
        for d in range(3):
            force[b, d] = weight[b, d] + acc[b, d]
            torque[b, d] = acc[b, 3 + d]


@_JIT
def free_rotor_drift(q, pi, moments, h):
    """The five exact rotations R1(h/2) R2(h/2) R3(h) R2(h/2) R1(h/2) of
    :func:`perifem.rigid.integrator.free_rotor_drift` in place on ``q`` (N, 4) and ``pi`` (N, 3), before the normalisation: per part the numpy path's
    operations in its order (the Hamilton product with the zero components of the axis
    quaternion included, its dot product summed in axis order)."""
    dq = np.zeros(4)
    for b in range(q.shape[0]):
        for part in range(5):
            k = 1 if part == 1 or part == 3 else (2 if part == 2 else 0)
            step = h if part == 2 else 0.5 * h
            phi = step * pi[b, k] / moments[b, k]
            c, s = np.cos(phi), np.sin(phi)
            i, j = (k + 1) % 3, (k + 2) % 3
            pi_i, pi_j = pi[b, i], pi[b, j]
            pi[b, i] = c * pi_i + s * pi_j
            pi[b, j] = -s * pi_i + c * pi_j
            dq[:] = 0.0
            dq[0] = np.cos(0.5 * phi)
            dq[1 + k] = np.sin(0.5 * phi)
            pw, p1, p2, p3 = q[b, 0], q[b, 1], q[b, 2], q[b, 3]
            q1, q2, q3 = dq[1], dq[2], dq[3]
            q[b, 0] = pw * dq[0] - ((p1 * q1 + p2 * q2) + p3 * q3)
            q[b, 1] = (pw * q1 + dq[0] * p1) + (p2 * q3 - p3 * q2)
            q[b, 2] = (pw * q2 + dq[0] * p2) + (p3 * q1 - p1 * q3)
            q[b, 3] = (pw * q3 + dq[0] * p3) + (p1 * q2 - p2 * q1)


@_JIT
def moved_since_2d(pos, ref, r_max):
    """The bound of :meth:`perifem.rigid.RigidSystem.moved_since` in 2D: the largest
    |c - c0| + 2 |sin((angle - angle0) / 2)| r_max over the bodies at ``pos`` against ``ref``."""
    best = 0.0
    for b in range(pos.shape[0]):
        dx, dy = pos[b, 0] - ref[b, 0], pos[b, 1] - ref[b, 1]
        d = np.sqrt(dx * dx + dy * dy) + 2.0 * abs(np.sin(0.5 * (pos[b, 2] - ref[b, 2]))) * r_max[b]
        best = d if d > best else best
    return best
