"""Seeded lattice packings of identical 3D grains in a box, optionally compacted.

Grains sit at the nodes of a jittered lattice (simple cubic, or face-centred cubic: the nodes
(i, j, k) a / sqrt(2) with i + j + k even, nearest neighbours ``a`` apart) at orientations drawn
uniformly on SO(3) (Shoemake's quaternions), filled layer by layer from the floor up; the top
layer takes a random subset of its nodes. The nearest-neighbour spacing is

    a = 2 R + gap + 2 sqrt(3) j,

with R the grain's circumscribed radius about its reference origin and j the jitter amplitude
(each grain moves by a uniform offset in [-j, j]^3 from its node): grains whose centres are at
least 2 R + gap apart never come within ``gap`` of each other, whatever their orientations.

Compaction (``compact=True``) places the grains one at a time: each starts above every grain
placed so far, over the next cell of a square grid covering the floor (cells ``a`` wide, visited
in serpentine order, pass after pass, odd passes shifted by half a cell along x and y so that
grains fall into the hollows of the layer below), and is dropped straight down, pushed sideways along x
(towards -x on even passes, +x on odd ones) and along y, and dropped again, each move to first
contact at distance ``gap`` from a grain, a wall or the floor. A move advances by the current
margin (the exact mesh distance to the nearest grain or wall minus ``gap``, see
:func:`perifem.mesh.surface_3d.clearance`), which can never bring the grain closer than ``gap``
because a distance changes by at most the length of a translation; it stops when the margin
falls below a thousandth of the grain radius.
"""
from __future__ import annotations

import math

import numpy as np

from perifem.mesh.surface_3d import Placed, Solid, uniform_rotations
from perifem.packing.random_3d import Box, Neighbours, Packing3D, checked_box

LAYOUTS_3D = ("cubic", "fcc")
#: Sphere-tracing moves per compaction step at most.
MAX_MOVES = 200


def lattice_packing_3d(grain: Solid, count: int, container: Box, *, seed: int, gap: float = 0.0,
                       jitter: float = 0.05, layout: str = "fcc", compact: bool = False,
                       obstacles: list[Placed] | None = None) -> Packing3D:
    """Place ``count`` copies of ``grain`` on a jittered 3D lattice at uniformly random orientations.

    Parameters
    ----------
    grain : Solid
        The grain's tetrahedral mesh at its physical size (m), reference origin at its centre.
    count : int
        Number of grains, >= 1.
    container : (xmin, ymin, zmin, xmax, ymax, zmax)
        Container box (m); gravity along -z.
    seed : int
        Seed of numpy's default generator: the same seed gives the same packing.
    gap : float
        Minimum distance between grains, and to the walls and floor (m), >= 0.
    jitter : float
        Amplitude of each grain's random offset from its node, in units of R, in [0, 1].
    layout : {"cubic", "fcc"}
        Lattice without compaction.
    compact : bool
        Drop and push the grains to first contact (module docstring).
    obstacles : list of Placed, optional
        Grains already in the container: nodes whose grain would come within ``gap`` of them stay
        empty, and compaction stops on them.

    Returns
    -------
    Packing3D
        ``fill_height`` is the top of the highest grain plus ``gap`` above the floor.

    Raises
    ------
    ValueError
        Invalid argument, or ``count`` above the number of grains the container holds.
    """
    box = checked_box(count, container, gap)
    if not 0 <= jitter <= 1:
        raise ValueError(f"jitter = {jitter:g} is outside its valid range [0, 1] (units of the circumscribed radius)")
    if layout not in LAYOUTS_3D:
        raise ValueError(f"layout = {layout!r} must be one of {LAYOUTS_3D}")
    j = jitter * grain.radius
    cell = 2 * grain.radius + gap + 2 * math.sqrt(3) * j
    margin = grain.radius + gap + j  # node to wall
    lo, hi = np.array(box[:3]) + margin, np.array(box[3:]) - margin
    if np.any(hi < lo):
        size = " x ".join(f"{box[d + 3] - box[d]:.4g}" for d in range(3))
        raise ValueError(f"container {size} m is smaller than one lattice cell: a grain of circumscribed radius "
                         f"{grain.radius:.4g} m needs {2 * margin:.4g} m on each side")
    rng = np.random.default_rng(seed)
    others = Neighbours(obstacles or [], gap)
    if compact:
        placed, examined = _compact(grain, count, box, lo, hi, cell, j, others, rng)
        rotations = np.array([p.rotation for p in placed])
        positions = np.array([p.translation for p in placed])
    else:
        nodes, layer = _lattice_nodes(lo, hi, cell, layout)
        rot = uniform_rotations(rng, len(nodes))
        pos = nodes + rng.uniform(-j, j, nodes.shape)
        free = np.array([others.free(Placed(grain, r, t)) for r, t in zip(rot, pos)], dtype=bool)
        _check_capacity(count, int(free.sum()), f"{int(layer.max()) + 1} {layout} layers, spacing {cell:.4g} m")
        order = np.lexsort((rng.random(len(nodes)), layer))
        chosen = order[free[order]][:count]
        chosen = chosen[np.lexsort((pos[chosen, 1], pos[chosen, 0], layer[chosen]))]
        rotations, positions, examined = rot[chosen], pos[chosen], len(nodes)
    top = max(Placed(grain, r, t).highest(2) for r, t in zip(rotations, positions)) + gap - box[2]
    area = (box[3] - box[0]) * (box[4] - box[1])
    return Packing3D(rotations, positions, top, count * grain.volume / (area * top), examined)


def _check_capacity(count: int, capacity: int, what: str) -> None:
    if count > capacity:
        raise ValueError(f"count = {count} exceeds the {capacity} grains that fit the container ({what}); "
                         "lower count or enlarge the container")


def _lattice_nodes(lo: np.ndarray, hi: np.ndarray, cell: float, layout: str) -> tuple[np.ndarray, np.ndarray]:
    """Lattice nodes in the box [lo, hi] (centred horizontally, from its bottom up) and their layer index."""
    unit = cell / math.sqrt(2) if layout == "fcc" else cell
    eps = 1e-9 * cell
    n = np.floor((hi - lo + eps) / unit).astype(int) + 1
    i, k, m = np.meshgrid(*(np.arange(c) for c in n), indexing="ij")
    ijk = np.stack([i, k, m], -1).reshape(-1, 3)
    if layout == "fcc":
        ijk = ijk[ijk.sum(1) % 2 == 0]
    offset = lo + 0.5 * (hi - lo - (n - 1) * unit) * np.array([1.0, 1.0, 0.0])
    return offset + unit * ijk, ijk[:, 2]


def _compact(grain: Solid, count: int, box: Box, lo: np.ndarray, hi: np.ndarray, cell: float, j: float,
             others: Neighbours, rng: np.random.Generator) -> tuple[list[Placed], int]:
    """Grains dropped, pushed along x and y and dropped again, one at a time (module docstring)."""
    gap = others.gap
    nx = int(np.floor((hi[0] - lo[0]) / cell + 1e-9)) + 1
    ny = int(np.floor((hi[1] - lo[1]) / cell + 1e-9)) + 1
    grid = [(a, b if a % 2 == 0 else ny - 1 - b) for a in range(nx) for b in range(ny)]  # serpentine
    placed: list[Placed] = []
    examined, floor_top = 0, box[2]
    top = max([g.highest(2) for g in others.grains] + [floor_top])
    while len(placed) < count:
        a, b = grid[examined % len(grid)]
        odd = (examined // len(grid)) % 2
        sign = -1.0 if odd else 1.0
        examined += 1
        if examined > 4 * count * len(grid):
            _check_capacity(count, len(placed), f"{examined} compaction candidates")
        xy = np.minimum(lo[:2] + cell * (np.array([a, b]) + 0.5 * odd), hi[:2]) + rng.uniform(-j, j, 2)
        start = np.array([*xy, max(top, box[2]) + grain.radius + gap + 1e-6 * grain.radius])
        cand = Placed(grain, uniform_rotations(rng, 1)[0], start)
        if not others.free(cand):
            continue
        for axis, direction in ((2, -1.0), (0, -sign), (1, -sign), (2, -1.0)):
            cand = _advance(cand, axis, direction, box, others)
        if cand.highest(2) > box[5] - gap:
            _check_capacity(count, len(placed), "compacted up to the lid")
        others.add(cand)
        placed.append(cand)
        top = max(top, cand.highest(2))
    return placed, examined


def _advance(grain: Placed, axis: int, direction: float, box: Box, others: Neighbours) -> Placed:
    """Translate ``grain`` along ``direction`` e_axis until it comes within the gap of a grain or wall."""
    gap, reach = others.gap, 0.2 * grain.radius
    tol = 1e-3 * grain.radius
    for _ in range(MAX_MOVES):
        wall = (grain.lowest(axis) - box[axis] if direction < 0 else box[axis + 3] - grain.highest(axis)) - gap
        step = min(wall, others.margin(grain, reach))
        if step < tol:
            break
        shift = np.zeros(3)
        shift[axis] = direction * step * (1 - 1e-9)
        grain = Placed(grain.solid, grain.rotation, grain.translation + shift)
    return grain
