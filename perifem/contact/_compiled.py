"""The numba functions behind :mod:`perifem.contact.kernels` (imported only when numba is).

Module-level functions, so that numba's on-disk cache (``cache=True``) serves them across
processes; see :mod:`perifem.contact.kernels` for what each computes.
"""
# pragma: no cover - compiled code, checked against the numpy path in tests/test_contact.py
import numba
import numpy as np

_JIT = numba.njit(cache=True, nogil=True, boundscheck=False)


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
def walls(xb, v, bidx, node, plane, wall, keys, normal, P, Rc, zeta, mu, kt_ratio, k, mass, wall_velocity,
          h_keys, h_xi, h_rel, out, react):
    m, dim = normal.shape
    s = np.empty(m)
    n_hit = 0
    for c in range(m):
        acc = 0.0
        for d in range(dim):
            acc += (xb[node[c], d] - P[plane[c], d]) * normal[c, d]
        s[c] = acc
        n_hit += acc < Rc[c]
    hit = np.empty(n_hit, np.int64)
    j = 0
    for c in range(m):
        if s[c] < Rc[c]:
            hit[j] = c
            j += 1
    e, rel, prev = np.empty((n_hit, dim)), np.empty((n_hit, dim)), np.empty((n_hit, dim))
    xi_old, v_rel = np.empty((n_hit, dim)), np.empty((n_hit, dim))
    r, kh, mh, rch = np.empty(n_hit), np.empty(n_hit), np.empty(n_hit), np.empty(n_hit)
    zh, muh, kth = np.empty(n_hit), np.empty(n_hit), np.empty(n_hit)
    hk = np.empty(n_hit, np.int64)
    q = 0  # merge with the sorted history keys
    for i in range(n_hit):
        c = hit[i]
        hk[i], r[i], kh[i], mh[i] = keys[c], s[c], k[c], mass[c]
        rch[i], zh[i], muh[i], kth[i] = Rc[c], zeta[c], mu[c], kt_ratio[c]
        while q < h_keys.shape[0] and h_keys[q] < keys[c]:
            q += 1
        found = q < h_keys.shape[0] and h_keys[q] == keys[c]
        for d in range(dim):
            e[i, d] = -normal[c, d]
            rel[i, d] = xb[node[c], d] - P[plane[c], d]
            v_rel[i, d] = v[bidx[node[c]], d] - wall_velocity[wall[c], d]
            prev[i, d] = h_rel[q, d] if found else rel[i, d]
            xi_old[i, d] = h_xi[q, d] if found else 0.0
    force, xi = np.empty((n_hit, dim)), np.empty((n_hit, dim))
    energy, fn, sliding = np.empty(n_hit), np.empty(n_hit), np.empty(n_hit, np.bool_)
    pairs(e, r, v_rel, rel, prev, xi_old, kh, mh, rch, zh, muh, kth, force, xi, energy, sliding, fn)
    racc = np.zeros(react.shape)
    acc = np.zeros(dim)
    overlap, total = 0.0, 0.0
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
    return hk, xi, rel, overlap, total


@_JIT
def grains(X, V, pa, pb, Rc, zeta, mu, kt_ratio, pk, pm, pkey, pweight, nb, h_keys, h_xi, h_rel
           ):
    dim = X.shape[1]
    m = pa.shape[0]
    d = np.empty((m, dim))
    r = np.empty(m)
    n_act = 0
    for p in range(m):
        acc = 0.0
        for c in range(dim):
            d[p, c] = X[pb[p], c] - X[pa[p], c]
            acc += d[p, c] * d[p, c]
        r[p] = np.sqrt(acc)
        n_act += r[p] < Rc[p]
    act = np.empty(n_act, np.int64)
    j = 0
    for p in range(m):
        if r[p] < Rc[p]:
            act[j] = p
            j += 1
    e, rel, prev = np.empty((n_act, dim)), np.empty((n_act, dim)), np.empty((n_act, dim))
    xi_old, v_rel = np.empty((n_act, dim)), np.empty((n_act, dim))
    ra, ka, ma, rca = np.empty(n_act), np.empty(n_act), np.empty(n_act), np.empty(n_act)
    za, mua, kta = np.empty(n_act), np.empty(n_act), np.empty(n_act)
    keys = np.empty(n_act, np.int64)
    n_hist = h_keys.shape[0]
    for i in range(n_act):
        p = act[i]
        keys[i], ra[i], ka[i], ma[i] = pkey[p], r[p], pk[p], pm[p]
        rca[i], za[i], mua[i], kta[i] = Rc[p], zeta[p], mu[p], kt_ratio[p]
        q = np.searchsorted(h_keys, pkey[p]) if n_hist else 0
        found = q < n_hist and h_keys[q] == pkey[p]
        inv = max(r[p], 1e-300)
        for c in range(dim):
            e[i, c] = d[p, c] / inv
            rel[i, c] = -d[p, c]
            v_rel[i, c] = V[pa[p], c] - V[pb[p], c]
            prev[i, c] = h_rel[q, c] if found else rel[i, c]
            xi_old[i, c] = h_xi[q, c] if found else 0.0
    force, xi = np.empty((n_act, dim)), np.empty((n_act, dim))
    energy, fn, sliding = np.empty(n_act), np.empty(n_act), np.empty(n_act, np.bool_)
    pairs(e, ra, v_rel, rel, prev, xi_old, ka, ma, rca, za, mua, kta, force, xi, energy, sliding, fn)
    acc = np.zeros((nb, dim))
    partners = np.zeros(nb, np.int64)
    for i in range(n_act):  # the a-sides, then the b-sides (the order of a bincount over [a, b])
        a = pa[act[i]]
        if a < nb:
            partners[a] += 1
            for c in range(dim):
                acc[a, c] += force[i, c]
    for i in range(n_act):
        b = pb[act[i]]
        if b < nb:
            partners[b] += 1
            for c in range(dim):
                acc[b, c] += -force[i, c]
    w_act, w_slide, total = 0.0, 0.0, 0.0
    ratio, overlap = np.inf, -np.inf
    for i in range(n_act):
        w = pweight[act[i]]
        w_act += w
        w_slide += w if sliding[i] else 0.0
        total += energy[i] * w
        ratio = min(ratio, ra[i] / rca[i])
        overlap = max(overlap, rca[i] - ra[i])
    most = partners.max() if nb else 0
    return acc, keys, xi, rel, act, w_act, w_slide, ratio, overlap, most, total
