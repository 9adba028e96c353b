"""Candidate pairs of geometries from a shapely STRtree query, each unordered pair once."""
from __future__ import annotations

import numpy as np
import shapely


def query_pairs(geometries: np.ndarray, predicate: str, distance: float | None = None) -> np.ndarray:
    """Pairs (i, j), i < j, of geometries satisfying an STRtree predicate.

    Parameters
    ----------
    geometries : ndarray of shapely geometries, shape (n,)
    predicate : str
        A :meth:`shapely.STRtree.query` predicate, e.g. ``"intersects"`` or ``"dwithin"``.
    distance : float, optional
        Distance (m) for ``"dwithin"``.

    Returns
    -------
    ndarray of int, shape (m, 2)
        Sorted lexicographically.
    """
    geometries = np.asarray(geometries, dtype=object)
    if len(geometries) < 2:
        return np.empty((0, 2), dtype=np.int64)
    tree = shapely.STRtree(geometries)
    kw = {} if distance is None else {"distance": distance}
    i, j = tree.query(geometries, predicate=predicate, **kw)
    keep = i < j
    pairs = np.stack([i[keep], j[keep]], axis=1).astype(np.int64)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
