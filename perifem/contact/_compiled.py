"""The numba functions behind :mod:`perifem.contact.kernels` (imported only when numba is).

Module-level functions, so that numba's on-disk cache (``cache=True``) serves them across
processes; see :mod:`perifem.contact.kernels` for what each computes.
"""
# pragma: no cover - compiled code, checked against the numpy path in tests/test_contact.py
import numba
import numpy as np

_JIT = numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")


@_JIT
def pairs(e, r, v_rel, rel, rel_prev, xi_old, k, m_red, Rc, zeta, mu, kt_ratio,
          force, xi, energy, sliding, fn):
    dim = e.shape[1]
    for p in range(r.shape[0]):
        delta = Rc[p] - r[p]
        vn = 0.0
        for d in range(dim):
            vn += v_rel[p, d] * e[p, d]
        f = max(k[p] * delta + 2.0 * zeta[p] * np.sqrt(k[p] * m_red[p]) * vn, 0.0)
        fn[p] = f
        energy[p] = 0.5 * k[p] * delta**2
        sliding[p] = False
        for d in range(dim):
            force[p, d] = -f * e[p, d]
            xi[p, d] = 0.0
        if not mu[p] > 0:
            continue
        kt = kt_ratio[p] * k[p]
        on = 0.0
        sn = 0.0
        for d in range(dim):
            on += xi_old[p, d] * e[p, d]
            sn += (rel[p, d] - rel_prev[p, d]) * e[p, d]
        n_old = 0.0
        n_new = 0.0
        for d in range(dim):
            t = xi_old[p, d] - on * e[p, d]
            n_old += xi_old[p, d] * xi_old[p, d]
            n_new += t * t
        n_old, n_new = np.sqrt(n_old), np.sqrt(n_new)
        scale = n_old / n_new if n_new > 1e-300 else 1.0
        c_t = 2.0 * zeta[p] * np.sqrt(kt * m_red[p])
        ft_norm = 0.0
        for d in range(dim):
            xf = (xi_old[p, d] - on * e[p, d]) * scale + ((rel[p, d] - rel_prev[p, d]) - sn * e[p, d])
            vt = v_rel[p, d] - vn * e[p, d]
            ft = -kt * xf - c_t * vt
            xi[p, d] = xf
            force[p, d] = ft  # trial tangential force, added to the normal one below
            ft_norm += ft * ft
        ft_norm = np.sqrt(ft_norm)
        limit = mu[p] * f
        slide = ft_norm > limit
        sliding[p] = slide
        ratio = limit / ft_norm if slide else 1.0
        xx = 0.0
        for d in range(dim):
            ft = force[p, d] * ratio
            if slide:
                xi[p, d] = -ft / kt
            xx += xi[p, d] * xi[p, d]
            force[p, d] = -f * e[p, d] + ft
        energy[p] += 0.5 * kt * xx


@_JIT
def _below(dist, Rc):
    """Indices of the pairs with dist < Rc, in order."""
    n = 0
    for c in range(dist.shape[0]):
        n += dist[c] < Rc[c]
    idx = np.empty(n, np.int64)
    j = 0
    for c in range(dist.shape[0]):
        if dist[c] < Rc[c]:
            idx[j] = c
            j += 1
    return idx


@_JIT
def _gather(idx, dist, keys, k, m_red, Rc, zeta, mu, kt_ratio, h_keys, dim):
    """The active pairs' keys, scalars (rows r, k, m_red, Rc, zeta, mu, kt_ratio), per-pair vector
    buffers (e, rel, rel_prev, xi_old, v_rel) and the row of each in the sorted history (-1: new)."""
    n, nh = idx.shape[0], h_keys.shape[0]
    active_keys = np.empty(n, np.int64)
    scalars = np.empty((7, n))
    row = np.empty(n, np.int64)
    q = 0
    for i in range(n):
        c = idx[i]
        key = keys[c]
        active_keys[i] = key
        scalars[0, i], scalars[1, i], scalars[2, i], scalars[3, i] = dist[c], k[c], m_red[c], Rc[c]
        scalars[4, i], scalars[5, i], scalars[6, i] = zeta[c], mu[c], kt_ratio[c]
        if i == 0 or key < active_keys[i - 1]:  # keys out of order: a binary search
            q = np.searchsorted(h_keys, key) if nh else 0
        while q < nh and h_keys[q] < key:  # keys in order (the callers' case): a merge with the history
            q += 1
        row[i] = q if q < nh and h_keys[q] == key else -1
    return active_keys, scalars, np.empty((5, n, dim)), row


@_JIT
def _evaluate(scalars, vectors, row, h_xi, h_rel):
    """History into the vector buffers (new pairs: xi = 0, no increment), then the pair law."""
    e, rel, prev, xi_old, v_rel = vectors[0], vectors[1], vectors[2], vectors[3], vectors[4]
    n, dim = e.shape
    for i in range(n):
        for d in range(dim):
            prev[i, d] = h_rel[row[i], d] if row[i] >= 0 else rel[i, d]
            xi_old[i, d] = h_xi[row[i], d] if row[i] >= 0 else 0.0
    force, xi = np.empty((n, dim)), np.empty((n, dim))
    energy, fn, sliding = np.empty(n), np.empty(n), np.empty(n, np.bool_)
    pairs(e, scalars[0], v_rel, rel, prev, xi_old, scalars[1], scalars[2], scalars[3], scalars[4], scalars[5],
          scalars[6], force, xi, energy, sliding, fn)
    return force, xi, energy, sliding


@_JIT
def walls(xb, v, bidx, node, plane, wall, keys, normal, P, Rc, zeta, mu, kt_ratio, k, mass, wall_velocity,
          h_keys, h_xi, h_rel, out, react):
    m, dim = normal.shape
    s = np.empty(m)
    for c in range(m):
        acc = 0.0
        for d in range(dim):
            acc += (xb[node[c], d] - P[plane[c], d]) * normal[c, d]
        s[c] = acc
    hit = _below(s, Rc)
    hk, scalars, vectors, row = _gather(hit, s, keys, k, mass, Rc, zeta, mu, kt_ratio, h_keys, dim)
    for i in range(hit.shape[0]):
        c = hit[i]
        for d in range(dim):
            vectors[0, i, d] = -normal[c, d]
            vectors[1, i, d] = xb[node[c], d] - P[plane[c], d]
            vectors[4, i, d] = v[bidx[node[c]], d] - wall_velocity[wall[c], d]
    force, xi, energy, sliding = _evaluate(scalars, vectors, row, h_xi, h_rel)
    racc = np.zeros(react.shape)
    acc = np.zeros(dim)
    overlap, total = 0.0, 0.0
    n_hit = hit.shape[0]
    for i in range(n_hit):  # one node's pairs are consecutive (keys sorted): summed, then added
        c = hit[i]
        for d in range(dim):
            acc[d] += force[i, d]
            racc[wall[c], d] += force[i, d]
        if i + 1 == n_hit or node[hit[i + 1]] != node[c]:
            for d in range(dim):
                out[bidx[node[c]], d] += acc[d]
                acc[d] = 0.0
        overlap = max(overlap, Rc[c] - s[c])
        total += energy[i]
    for w in range(react.shape[0]):
        for d in range(dim):
            react[w, d] = -racc[w, d]
    return hk, xi, vectors[1].copy(), overlap, total


#: A pair with squared distance above NEAR Rc^2 is not within Rc, whatever the rounding of the root.
NEAR = 1.0 + 1e-9


@_JIT
def _row(X, HX, i, c):
    """Component ``c`` of node ``i``: an owned row of ``X``, then the halo rows ``HX``."""
    n = X.shape[0]
    return X[i, c] if i < n else HX[i - n, c]


@_JIT
def _distance2(X, HX, a, b):
    """Squared distance of nodes ``a`` and ``b`` (rows of ``X`` then ``HX``), summed in axis order."""
    acc2 = 0.0
    for c in range(X.shape[1]):
        dc = _row(X, HX, b, c) - _row(X, HX, a, c)
        acc2 += dc * dc
    return acc2


@_JIT
def within_reach(X, HX, pa, pb, Rc, extra):
    """Indices of the pairs closer than Rc + extra (squared distances against NEAR (Rc + extra)^2)."""
    m = pa.shape[0]
    near = np.empty(m, np.int64)
    n = 0
    for p in range(m):
        acc2 = _distance2(X, HX, pa[p], pb[p])
        reach = Rc[p] + extra
        if acc2 < NEAR * reach * reach:
            near[n] = p
            n += 1
    return near[:n].copy()


@_JIT
def grains(X, V, HX, HV, pa, pb, Rc, zeta, mu, kt_ratio, pk, pm, pkey, pweight, nb, h_keys, h_xi, h_rel, out, acc,
           partners):
    """The grain-pair pass over the owned nodes ``X``, ``V`` and the halo nodes ``HX``, ``HV`` (node
    ``i >= len(X)`` is halo row ``i - len(X)``); adds the nodal sums into ``out`` (nb, dim) at the
    touched nodes only. ``acc`` (nb, dim) and ``partners`` (nb,) are zero scratch arrays, left
    zero on return."""
    dim = X.shape[1]
    m = pa.shape[0]
    r = np.empty(m)
    near = np.empty(m, np.int64)
    n_near = 0
    for p in range(m):
        acc2 = _distance2(X, HX, pa[p], pb[p])
        if acc2 < NEAR * Rc[p] * Rc[p]:  # far pairs skip the root: sqrt(acc2) > Rc for them
            r[p] = np.sqrt(acc2)
            if r[p] < Rc[p]:
                near[n_near] = p
                n_near += 1
    act = near[:n_near]
    keys, scalars, vectors, row = _gather(act, r, pkey, pk, pm, Rc, zeta, mu, kt_ratio, h_keys, dim)
    for i in range(act.shape[0]):
        p = act[i]
        inv = max(r[p], 1e-300)
        for c in range(dim):
            dc = _row(X, HX, pb[p], c) - _row(X, HX, pa[p], c)
            vectors[0, i, c] = dc / inv
            vectors[1, i, c] = -dc
            vectors[4, i, c] = _row(V, HV, pa[p], c) - _row(V, HV, pb[p], c)
    force, xi, energy, sliding = _evaluate(scalars, vectors, row, h_xi, h_rel)
    n_act = act.shape[0]
    touched = np.empty(2 * n_act, np.int64)
    n_touched = 0
    for i in range(n_act):  # the a-sides, then the b-sides (the order of a bincount over [a, b])
        a = pa[act[i]]
        if a < nb:
            if partners[a] == 0:
                touched[n_touched] = a
                n_touched += 1
            partners[a] += 1
            for c in range(dim):
                acc[a, c] += force[i, c]
    for i in range(n_act):
        b = pb[act[i]]
        if b < nb:
            if partners[b] == 0:
                touched[n_touched] = b
                n_touched += 1
            partners[b] += 1
            for c in range(dim):
                acc[b, c] += -force[i, c]
    most = 0
    for j in range(n_touched):  # out += acc where acc is not zero; the scratch back to zero
        t = touched[j]
        for c in range(dim):
            out[t, c] += acc[t, c]
            acc[t, c] = 0.0
        most = max(most, partners[t])
        partners[t] = 0
    w_act, w_slide, total = 0.0, 0.0, 0.0
    ratio, overlap = np.inf, -np.inf
    for i in range(n_act):
        w = pweight[act[i]]
        w_act += w
        w_slide += w if sliding[i] else 0.0
        total += energy[i] * w
        ratio = min(ratio, scalars[0, i] / scalars[3, i])
        overlap = max(overlap, scalars[3, i] - scalars[0, i])
    return keys, xi, vectors[1].copy(), act, w_act, w_slide, ratio, overlap, most, total


@_JIT
def _max_rows2(a, b, dim):
    """Largest |a_i - b_i|^2 over rows of ``dim`` (2 or 3) columns: four running maxima over
    consecutive rows (independent chains the CPU overlaps), squares summed in axis order."""
    n = a.shape[0]
    m = np.zeros(4)
    i = 0
    while i + 4 <= n:
        for k in range(4):
            j = i + k
            d = (a[j, 0] - b[j, 0]) ** 2 + (a[j, 1] - b[j, 1]) ** 2
            if dim == 3:
                d += (a[j, 2] - b[j, 2]) ** 2
            m[k] = d if d > m[k] else m[k]
        i += 4
    for j in range(i, n):
        d = (a[j, 0] - b[j, 0]) ** 2 + (a[j, 1] - b[j, 1]) ** 2
        if dim == 3:
            d += (a[j, 2] - b[j, 2]) ** 2
        m[0] = d if d > m[0] else m[0]
    return max(max(m[0], m[1]), max(m[2], m[3]))


@_JIT
def max_distance(a, b):
    """Largest row distance |a_i - b_i| (0 for no rows): the maximum of the same squares in any
    order, so the same value as one running maximum."""
    dim = a.shape[1]
    if dim == 2 or dim == 3:
        return np.sqrt(_max_rows2(a, b, dim))
    best = 0.0
    for i in range(a.shape[0]):
        acc = 0.0
        for d in range(dim):
            acc += (a[i, d] - b[i, d]) ** 2
        best = max(best, acc)
    return np.sqrt(best)


@_JIT
def _cell_sweep(xs, gs, ustart, neighbour, r2, out_a, out_b):
    """Cross-grain node pairs closer than sqrt(r2) among the cell-sorted nodes ``xs``: the nodes of
    cell c (``ustart[c]:ustart[c + 1]``) against the later ones of c and all of the cells
    ``neighbour[c]`` (the half stencil; -1: no such cell), skipping two cells whose nodes are all
    of one grain. The first ``len(out_a)`` pairs go into ``out_a``, ``out_b``; returns how many
    there are."""
    dim = xs.shape[1]
    room = out_a.shape[0]
    count = 0
    n_cells = ustart.shape[0] - 1
    only = np.empty(n_cells, np.int64)  # the one grain of a cell's nodes, -1 for several
    for c in range(n_cells):
        g = gs[ustart[c]]
        for i in range(ustart[c] + 1, ustart[c + 1]):
            if gs[i] != g:
                g = -1
                break
        only[c] = g
    for c in range(n_cells):
        for i in range(ustart[c], ustart[c + 1]):
            for o in range(neighbour.shape[1]):
                cj = neighbour[c, o]
                if cj < 0 or (only[c] >= 0 and only[c] == only[cj]):  # no cell, or one grain in both
                    continue
                j0 = i + 1 if cj == c else ustart[cj]
                for j in range(j0, ustart[cj + 1]):
                    if gs[j] == gs[i]:
                        continue
                    d2 = 0.0
                    for d in range(dim):
                        t = xs[i, d] - xs[j, d]
                        d2 += t * t
                    if d2 <= r2:
                        if count < room:
                            out_a[count] = i
                            out_b[count] = j
                        count += 1
    return count


@_JIT
def cell_pairs(xs, gs, ustart, neighbour, r2, capacity):
    a = np.empty(capacity, dtype=np.int64)
    b = np.empty(capacity, dtype=np.int64)
    m = _cell_sweep(xs, gs, ustart, neighbour, r2, a, b)
    if m > capacity:  # more pairs than room: a second sweep with room for all
        a = np.empty(m, dtype=np.int64)
        b = np.empty(m, dtype=np.int64)
        _cell_sweep(xs, gs, ustart, neighbour, r2, a, b)
    return a[:m], b[:m]


@_JIT
def dense_cells(x, grain, lo, side, stride, cells, offsets):
    """The nodes ``x`` sorted into the cells of a dense grid by a counting sort (stable): their
    order, positions and grains in it, the start of each occupied cell (and the end), and the
    half-stencil neighbour table of the occupied cells (-1: no such cell; keys beyond the grid
    read its last cell, of the spare layer, never occupied). The keys are those of
    :meth:`perifem.contact.cells.CellGrid.keys`."""
    n, dim = x.shape
    key = np.empty(n, np.int64)
    start = np.zeros(cells + 1, np.int64)
    for i in range(n):
        k = 0
        for d in range(dim):
            k += (np.int64(np.floor((x[i, d] - lo[d]) / side)) + 1) * stride[d]
        key[i] = k
        start[k + 1] += 1
    occupied = 0
    for c in range(cells):
        occupied += start[c + 1] > 0
        start[c + 1] += start[c]
    fill = start[:cells].copy()
    order = np.empty(n, np.int64)
    xs = np.empty((n, dim))
    gs = np.empty(n, np.int64)
    for i in range(n):
        j = fill[key[i]]
        fill[key[i]] += 1
        order[j] = i
        gs[j] = grain[i]
        for d in range(dim):
            xs[j, d] = x[i, d]
    slot = np.full(cells, -1, np.int64)
    ukeys = np.empty(occupied, np.int64)
    ustart = np.empty(occupied + 1, np.int64)
    u = 0
    for c in range(cells):
        if start[c + 1] > start[c]:
            slot[c] = u
            ukeys[u] = c
            ustart[u] = start[c]
            u += 1
    ustart[occupied] = n
    neighbour = np.empty((occupied, offsets.shape[0]), np.int64)
    for u in range(occupied):
        for o in range(offsets.shape[0]):
            neighbour[u, o] = slot[min(ukeys[u] + offsets[o], cells - 1)]
    return order, xs, gs, ustart, neighbour
