"""Rigid pose of each grain from its node positions, and placed grain outlines.

:func:`rigid_fit` is the weighted Kabsch (orthogonal Procrustes) fit, vectorised over many grains
of different node counts: per grain it returns the proper rotation R and translation t that
minimise sum_i w_i |R p_i + t - q_i|^2 over the grain's nodes (reference p, current q). A rigid
grain is recovered exactly; a deformed peridynamic grain gets its best-fit rigid pose, and the
weighted rms residual measures its deformation. :func:`grain_polygons` places reference
outlines at those poses (shapely arrays, 2D).
"""
from __future__ import annotations

import numpy as np
import shapely
from scipy import sparse


def rigid_fit(reference_points: np.ndarray, current_points: np.ndarray, grain: np.ndarray | None = None,
              weights: np.ndarray | None = None, n_grains: int | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best-fit rigid transform of each grain (Kabsch), ``current ~ reference @ R.T + t``.

    Parameters
    ----------
    reference_points : ndarray, shape (n, dim)
        Node positions in the reference configuration (m), dim = 2 or 3.
    current_points : ndarray, shape (n, dim)
        The same nodes now (m).
    grain : ndarray of int, shape (n,), optional
        Grain index of each node, in [0, n_grains); nodes may come in any order. Without it all
        nodes are one grain and the results lose their leading grain axis.
    weights : ndarray, shape (n,), optional
        Non-negative node weights, e.g. nodal volumes (default: all 1). Each grain needs a
        positive total weight.
    n_grains : int, optional
        Number of grains (default: ``grain.max() + 1``); every grain needs at least one node.

    Returns
    -------
    rotation : ndarray, shape (n_grains, dim, dim)
        Proper rotations (det = +1). A grain whose centred nodes span less than dim - 1
        dimensions (e.g. a single node) has an undetermined rotation; the identity, or a
        rotation about the spanned line, is returned.
    translation : ndarray, shape (n_grains, dim)
        Translations (m).
    rms : ndarray, shape (n_grains,)
        Weighted root-mean-square residual sqrt(sum w |R p + t - q|^2 / sum w) (m); 0 for a
        rigid motion.

    Raises
    ------
    ValueError
        Mismatched shapes, dim not 2 or 3, a grain index out of range, a grain without nodes or
        weight, or negative weights.
    """
    p = np.asarray(reference_points, dtype=float)
    q = np.asarray(current_points, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"reference_points has shape {p.shape}; expected (n, 2) or (n, 3)")
    if q.shape != p.shape:
        raise ValueError(f"current_points has shape {q.shape}; expected {p.shape} like reference_points")
    n, dim = p.shape
    single = grain is None
    g = np.zeros(n, dtype=np.int64) if single else np.asarray(grain).astype(np.int64, copy=False)
    if g.shape != (n,):
        raise ValueError(f"grain has shape {g.shape}; expected ({n},), one index per node")
    if n and g.min() < 0:
        raise ValueError(f"grain index {g.min()} must be >= 0")
    count = int(g.max()) + 1 if n_grains is None and n else int(n_grains or 0)
    if count < 1:
        raise ValueError(f"n_grains = {count} must be >= 1 (no nodes given?)")
    if n and g.max() >= count:
        raise ValueError(f"grain index {g.max()} must be < n_grains = {count}")
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (n,):
        raise ValueError(f"weights has shape {w.shape}; expected ({n},)")
    if n and w.min() < 0:
        raise ValueError(f"weights must be >= 0, got {w.min():g}")
    # S sums node quantities into grains (with the weights): (count, n) sparse.
    S = sparse.csr_matrix((w, (g, np.arange(n))), shape=(count, n))
    total = np.asarray(S.sum(axis=1)).ravel()
    empty = np.flatnonzero(total <= 0)
    if empty.size:
        raise ValueError(f"grain {empty[0]} has no nodes or zero total weight ({empty.size} such grains)")
    pc, qc = (S @ p) / total[:, None], (S @ q) / total[:, None]
    dp, dq = p - pc[g], q - qc[g]
    H = (S @ (dp[:, :, None] * dq[:, None, :]).reshape(n, dim * dim)).reshape(count, dim, dim)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("gji,gkj->gik", Vt, U)))  # det(V U^T)
    d[d == 0] = 1.0
    D = np.ones((count, dim))
    D[:, -1] = d
    R = np.einsum("gji,gj,gkj->gik", Vt, D, U)  # V diag(D) U^T
    t = qc - np.einsum("gij,gj->gi", R, pc)
    res = np.einsum("nij,nj->ni", R[g], dp) - dq
    rms = np.sqrt((S @ np.einsum("ni,ni->n", res, res)) / total)
    if single:
        return R[0], t[0], rms[0]
    return R, t, rms


def rotation_angle(rotation: np.ndarray) -> np.ndarray:
    """Counter-clockwise angle (rad, in (-pi, pi]) of 2D rotation matrices, shape (..., 2, 2)."""
    rotation = np.asarray(rotation, dtype=float)
    return np.arctan2(rotation[..., 1, 0], rotation[..., 0, 0])


def grain_polygons(outlines, rotations: np.ndarray, translations: np.ndarray,
                   kind: np.ndarray | None = None) -> np.ndarray:
    """Outlines placed at rigid poses, x -> R x + t (2D), as an array of shapely geometries.

    Parameters
    ----------
    outlines : shapely geometry or array-like of them
        Reference outlines (m), polygons or multipolygons, in the grains' reference frames. One
        geometry for all grains; or one per grain type with ``kind``; or one per grain.
    rotations : ndarray, shape (n,) or (n, 2, 2)
        Rotation angles (rad, counter-clockwise) or rotation matrices.
    translations : ndarray, shape (n, 2)
        Translations (m).
    kind : ndarray of int, shape (n,), optional
        Index into ``outlines`` of each grain.

    Returns
    -------
    ndarray of shapely geometries, shape (n,)
        New geometries (the inputs are not modified).
    """
    t = np.asarray(translations, dtype=float)
    if t.ndim != 2 or t.shape[1] != 2:
        raise ValueError(f"translations has shape {t.shape}; expected (n, 2)")
    n = len(t)
    rot = np.asarray(rotations, dtype=float)
    if rot.shape == (n,):
        c, s = np.cos(rot), np.sin(rot)
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    if rot.shape != (n, 2, 2):
        raise ValueError(f"rotations has shape {rot.shape}; expected ({n},) angles or ({n}, 2, 2) matrices")
    base = np.atleast_1d(np.asarray(outlines, dtype=object))
    if kind is not None:
        kind = np.asarray(kind)
        if kind.shape != (n,) or (n and (kind.min() < 0 or kind.max() >= len(base))):
            raise ValueError(f"kind must hold {n} indices in [0, {len(base)})")
        base = base[kind]
    elif len(base) == 1:
        base = np.repeat(base, n)
    if len(base) != n:
        raise ValueError(f"outlines: {len(base)} geometries for {n} grains; give one, one per grain, or kind")
    if n == 0:
        return np.empty(0, dtype=object)
    gtype, coords, offsets = shapely.to_ragged_array(base)
    owner = np.repeat(np.arange(n), _coordinate_counts(offsets, n))
    moved = np.einsum("nij,nj->ni", rot[owner], coords) + t[owner]
    return shapely.from_ragged_array(gtype, moved, offsets)


def _coordinate_counts(offsets: tuple[np.ndarray, ...], n: int) -> np.ndarray:
    """Number of coordinates of each geometry, from ragged-array offsets (rings -> parts -> geometries)."""
    idx = np.arange(n + 1)
    for off in reversed(offsets):
        idx = off[idx]
    return np.diff(idx)
