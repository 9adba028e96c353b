"""Convert a PeriDEM 2D or 3D scene (YAML deck, MSH 2.2 meshes, placement CSV) into a perifem scene.

:func:`import_peridem` reads the deck (:mod:`.yaml_input`), the meshes (:mod:`perifem.io.gmsh22`) and the
placement file, builds the scene as a dict of the perifem schema, writes it as TOML next to one
placement CSV per grain type, and validates the result with :func:`perifem.scene.load_scene`.

How PeriDEM's scene maps:

- zones that are not walls become grain types with their mesh as ``mesh_file`` (the mesh is the
  grain at the zone's reference radius ``size``; each grain's ``size`` column is its radius from
  the placement file, i.e. PeriDEM's radius scale). Particles of one zone that differ in
  constraint or initial velocity get grain types of their own (``zone1_circle_fixed``,
  ``zone2_circle_v1``), so per-particle settings need no per-particle keys;
- wall zones become ``kind = "mesh"`` walls; all dofs constrained gives ``fixed = true`` with the
  velocity of their linear ``Displacement_BC`` (a moving lid);
- each contact law is written per pair with an absolute contact radius,
  ``Contact_Radius_Factor`` times PeriDEM's ``h_min``, the smallest node spacing over all placed
  particles (meshes scaled to their radius) and walls (:func:`smallest_mesh_size`);
  ``Damping_On = false`` is restitution 1 and ``Friction_On = false`` is friction 0; damping is
  PeriDEM's particle-level law (``damping = "peridem"``, :mod:`perifem.contact.peridem_damping`)
  with ``Beta_n_Factor`` as ``damping_factor``. Contact between two walls is dropped (walls do
  not move against each other's contact in perifem); every node of a particle, interior ones
  too, is a contact candidate (``contact.surface = "all_nodes"``), as in PeriDEM's contact
  neighbour search (``DEMModel::updateContactNeighborlist`` searches all nodes);
- in 3D, a particle's orientation is a rotation about the z axis (``particle::ParticleTransform``
  with axis (0, 0, 1), as ``DEMModel::createParticlesFromFile`` builds it), written as the
  quaternion (cos(o/2), 0, 0, sin(o/2)); PeriDEM's ``sphere`` is perifem's ``sphere_pacman``
  without a mouth (the ball). The container carries no force in PeriDEM; an axis along which it
  has no extent (a 3D deck's ``cuboid`` of zero depth) becomes the particles' extent along it.
  Meshed wall zones (``Is_Wall``) of a 3D deck are refused;
- PeriDEM's ``dt = Final_Time / Time_Steps`` is kept (``force_dt = true``: the run reports its
  stability margin instead of refusing it), and its time scheme: ``central_difference``
  (``DEMModel::integrateCD``, symplectic Euler) as ``time.scheme = "central_difference"``,
  ``velocity_verlet`` as ``"verlet"``.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from perifem.io.gmsh22 import SimplexMesh, node_spacing, read_msh22, regenerate, write_msh22
from perifem.peridem.yaml_input import BODY_SHAPES, PeriDEMInput, PeriDEMInputError, ZoneSpec, read_input

__all__ = ["Conversion", "import_peridem", "read_placement", "to_toml"]

#: Tolerances of the check that a grain mesh is its zone's shape at the reference radius
#: (relative area or volume; centroid offset over the radius).
AREA_TOLERANCE = 0.05
CENTRE_TOLERANCE = 1e-3


@dataclass
class Conversion:
    """What :func:`import_peridem` produced.

    Attributes
    ----------
    deck : PeriDEMInput
    scene : dict
        The scene as written (TOML structure).
    toml : str
        The TOML text.
    out : Path
        The scene file.
    meshes : dict
        Zone number -> SimplexMesh actually referenced.
    particle_ids : dict
        Grain-type or wall name -> PeriDEM particle ids, in placement-row order.
    placements : dict
        Grain-type name -> rows of the placement CSV: (n, 4) x, y, theta, size in 2D;
        (n, 8) x, y, z, qw, qx, qy, qz, size in 3D.
    zone_of : dict
        Grain-type or wall name -> PeriDEM zone number.
    bodies : dict
        Name -> placed SimplexMesh of each deformable body (a ``cuboid`` particle).
    """

    deck: PeriDEMInput
    scene: dict
    toml: str
    out: Path
    meshes: dict = field(default_factory=dict)
    particle_ids: dict = field(default_factory=dict)
    placements: dict = field(default_factory=dict)
    zone_of: dict = field(default_factory=dict)
    bodies: dict = field(default_factory=dict)

    @property
    def n_grains(self) -> int:
        """Number of grains (PeriDEM particles that are not walls)."""
        return sum(len(p) for p in self.placements.values())

    def grain_nodes(self) -> int:
        """Nodes of all grains: reference mesh nodes times placements."""
        return sum(self.meshes[self.zone_of[name]].n_nodes * len(p) for name, p in self.placements.items())

    def wall_nodes(self) -> int:
        """Nodes of all meshed walls."""
        return sum(self.meshes[z.index].n_nodes for z in self.deck.zones if z.is_wall)

    def summary(self) -> str:
        """One line of counts: grains, walls, nodes, zones."""
        n, w = self.grain_nodes(), self.wall_nodes()
        b = sum(m.n_nodes for m in self.bodies.values())
        walls = sum(z.is_wall for z in self.deck.zones)
        bodies = f", {len(self.bodies)} deformable bod{'y' if len(self.bodies) == 1 else 'ies'} ({b} nodes)" \
            if self.bodies else ""
        return (f"{self.n_grains} grains ({n} nodes){bodies} and {walls} meshed wall(s) ({w} nodes): {n + b + w} nodes "
                f"in {len(self.deck.zones)} zones")


# --- TOML writer --------------------------------------------------------------------------------
_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _key(k: str) -> str:
    return k if _BARE.fullmatch(k) else _string(k)


def _string(s: str) -> str:
    out = s.replace("\\", "\\\\").replace('"', '\\"')
    out = re.sub(r"[\x00-\x1f\x7f]", lambda m: f"\\u{ord(m.group()):04x}", out)
    return f'"{out}"'


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)  # shortest round-trip form, valid TOML (1e-06, 3.0000000000000004e-07)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }" if v else "{}"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _emit(table: dict, path: list[str], lines: list[str], inline_dicts: bool) -> None:
    for k, v in table.items():
        if (not isinstance(v, dict) or inline_dicts) and not _is_table_array(v):
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in table.items():
        sub = path + [_key(k)]
        if isinstance(v, dict) and not inline_dicts:
            if not v or any(not isinstance(x, dict) for x in v.values()):  # else only sub-tables
                lines += ["", f"[{'.'.join(sub)}]"]
            _emit(v, sub, lines, False)
        elif _is_table_array(v):
            for item in v:
                lines += ["", f"[[{'.'.join(sub)}]]"]
                _emit(item, sub, lines, True)


def to_toml(doc: dict, comment: str = "") -> str:
    """TOML text of a dict of str, bool, int, float, lists and nested dicts.

    Dicts become ``[tables]``, lists of dicts ``[[arrays of tables]]``; a dict inside an array
    entry is written inline. ``comment`` lines go on top as ``#`` comments.
    """
    lines = [f"# {c}".rstrip() for c in comment.splitlines()] if comment else []
    if lines:
        lines.append("")
    _emit(doc, [], lines, False)
    while lines and lines[0] == "":
        lines.pop(0)
    return "\n".join(lines) + "\n"


# --- placement file -----------------------------------------------------------------------------
def read_placement(deck: PeriDEMInput) -> np.ndarray:
    """PeriDEM's placement rows as an array (n, 3 + dim): zone (from 1), x, y (, z) (m), radius
    (m), orientation (rad).

    Column 0 of the file is the 0-based zone of the particle, then x, y, z, r and (for
    ``loc_rad_orient``) the orientation; the file's row order is PeriDEM's particle numbering
    (``rw::reader::readParticleWithOrientCsvFile``). A 2D deck needs z = 0.
    """
    path = deck.placement_file
    ncol = 6 if deck.placement_format == "loc_rad_orient" else 5
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        cells = [c.strip() for c in line.split(",")]
        if not line.strip() or (lineno == 1 and not re.fullmatch(r"[-+.\deE]+", cells[0])):
            continue
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            raise ValueError(f"{path}:{lineno}: not a row of numbers: {line!r}") from None
        if len(vals) != ncol:
            raise ValueError(f"{path}:{lineno}: {len(vals)} columns, {deck.placement_format} has {ncol}")
        rows.append(vals + [0.0] * (6 - ncol))
    if not rows:
        raise ValueError(f"{path}: no particles")
    a = np.asarray(rows)
    zone = a[:, 0] + 1
    bad = np.flatnonzero((zone != np.round(zone)) | (zone < 1) | (zone > len(deck.zones)))
    if bad.size == 0:
        walls = np.array([z.is_wall for z in deck.zones])
        bad = np.flatnonzero(walls[zone.astype(int) - 1])
    if bad.size:
        raise ValueError(f"{path}: particle {bad[0]} has zone index {a[bad[0], 0]:g}, not a particle zone "
                         f"(0-based, of {len(deck.zones)} zones)")
    bad = np.flatnonzero(((a[:, 3] != 0.0) & (deck.dim == 2)) | (a[:, 4] <= 0.0))
    if bad.size:
        raise ValueError(f"{path}: particle {bad[0]} needs a positive radius" + (" and z = 0" if deck.dim == 2 else ""))
    return np.column_stack([zone, a[:, 1:1 + deck.dim], a[:, 4], a[:, 5]])


def _radius(rows: np.ndarray) -> np.ndarray:
    """The radius column of :func:`read_placement` rows (m)."""
    return rows[:, -2]


def _placement_rows(rows: np.ndarray, dim: int) -> np.ndarray:
    """perifem placement rows of :func:`read_placement` rows: x, y, theta, size (2D), or x, y, z and
    the quaternion (cos(o/2), 0, 0, sin(o/2)) of the turn o about z, then size (3D)."""
    pos, orient = rows[:, 1:1 + dim], rows[:, -1]
    turn = [orient] if dim == 2 else [np.cos(orient / 2), 0 * orient, 0 * orient, np.sin(orient / 2)]
    return np.column_stack([pos, *turn, _radius(rows)])


# --- particle states ----------------------------------------------------------------------------
@dataclass
class _State:
    """Per-particle prescriptions: fixed particles, initial velocities, held boxes of deformable
    bodies (particle id -> boxes), wall dof rates."""

    fixed: np.ndarray
    velocity: np.ndarray
    held: dict = field(default_factory=dict)
    wall_rates: dict = field(default_factory=dict)


def _states(deck: PeriDEMInput, zone: np.ndarray) -> _State:
    """Prescriptions of the placed particles (zone numbers ``zone``, in particle order: grains and
    deformable bodies) and wall bodies."""
    walls = [z for z in deck.zones if z.is_wall]
    n_grains = len(zone)
    n_all = n_grains + len(walls)
    constrained = np.array([z.all_dofs_constrained for z in deck.zones])
    body = np.array([z.is_body for z in deck.zones])[zone.astype(int) - 1]
    st = _State(constrained[zone.astype(int) - 1], np.zeros((n_grains, deck.dim)), {},
                {w.index: {} for w in walls})
    for s in deck.displacements:
        for p in s.particles:
            if p >= n_all:
                raise PeriDEMInputError(f"{s.key}.Particle_List: particle {p} does not exist ({n_grains} "
                                        f"particles, then {len(walls)} wall(s))", f"{s.key}.Particle_List")
            if s.region is not None and not (p < n_grains and body[p]):
                raise PeriDEMInputError(f"{s.key}.Region: particle {p} is not a deformable body "
                                        f"({', '.join(BODY_SHAPES)}); holding the nodes of a region is supported "
                                        "on those only", f"{s.key}.Region")
            if p < n_grains:
                if s.directions != tuple(range(deck.dim)) or s.velocity != 0.0:
                    raise PeriDEMInputError(f"{s.key}: particle {p}: only holding all its dofs (or all dofs of "
                                            "its nodes in a region) at zero is supported", s.key)
                if s.region is None:
                    st.fixed[p] = True
                else:
                    st.held.setdefault(p, []).append(list(s.region))
                continue
            rates = st.wall_rates[walls[p - n_grains].index]
            for d in s.directions:
                if rates.get(d, s.velocity) != s.velocity:
                    raise PeriDEMInputError(f"{s.key}: direction {d + 1} of particle {p} is prescribed twice "
                                            "with different rates", s.key)
                rates[d] = s.velocity
    for v in deck.velocities:
        for p in v.particles:
            if p >= n_grains or (body[p] and any(v.velocity)):
                raise PeriDEMInputError(f"{v.key}.Particle_List: particle {p} is not a grain (initial velocities "
                                        "of walls and deformable bodies are not supported)", f"{v.key}.Particle_List")
            if st.fixed[p] and any(v.velocity):
                raise PeriDEMInputError(f"{v.key}: particle {p} is fixed by Displacement_BC", v.key)
            st.velocity[p] = v.velocity
    return st


def _wall_motion(zone: ZoneSpec, rates: dict, dim: int) -> tuple[bool, list[float] | None]:
    """(fixed, velocity) of a wall body."""
    if zone.all_dofs_constrained or sorted(rates) == list(range(dim)):
        return True, [float(rates.get(d, 0.0)) for d in range(dim)]
    if rates:
        raise PeriDEMInputError(f"Displacement_BC: wall zone {zone.index} has only direction(s) "
                                f"{[d + 1 for d in sorted(rates)]} prescribed; partly constrained bodies are "
                                "not supported", "Displacement_BC")
    return False, None


# --- meshes -------------------------------------------------------------------------------------
def _meshes(deck: PeriDEMInput, mesh_dir: Path | None) -> dict[int, tuple[Path, SimplexMesh]]:
    out, cache = {}, {}
    for z in deck.zones:
        src = z.mesh_file
        if mesh_dir is not None:
            if src not in cache:
                cache[src] = regenerate(src.with_suffix(".geo"), mesh_dir / src.name, deck.dim)
            src = cache[src]
        elif not src.is_file():
            raise PeriDEMInputError(f"Mesh.Zone_{z.index}.File: no such file {src}; its .geo is there: import "
                                    "with --regenerate-meshes (regenerate_meshes=True)", f"Mesh.Zone_{z.index}.File")
        mesh = read_msh22(src)
        if mesh.dim != deck.dim:
            raise PeriDEMInputError(f"Mesh.Zone_{z.index}.File: {src} is a {mesh.dim}D mesh in a {deck.dim}D scene",
                                    f"Mesh.Zone_{z.index}.File")
        out[z.index] = (src, mesh)
    return out


def _check_grain_mesh(zone: ZoneSpec, mesh: SimplexMesh) -> None:
    from perifem.shapes import get_family

    family, params = zone.family()
    fam = get_family(family)
    exact = fam.exact_measure(fam.resolve(params)) * zone.radius**mesh.dim
    path = f"Mesh.Zone_{zone.index}.File"
    what, unit = ("area", "m^2") if mesh.dim == 2 else ("volume", "m^3")
    if abs(mesh.measure() / exact - 1.0) > AREA_TOLERANCE:
        raise PeriDEMInputError(f"{path}: mesh {what} {mesh.measure():.4g} {unit} is not that of a {zone.shape} of "
                                f"radius {zone.radius:g} m ({exact:.4g} {unit})", path)
    if np.linalg.norm(mesh.centroid()) > CENTRE_TOLERANCE * zone.radius:
        raise PeriDEMInputError(f"{path}: mesh is not centred at its centroid ({mesh.centroid()} m)", path)


# --- the scene ----------------------------------------------------------------------------------
def _rel(path: Path, base: Path) -> str:
    return Path(os.path.relpath(path.resolve(), base.resolve())).as_posix()


def _group_name(zone: ZoneSpec, fixed: bool, velocity: tuple, velocities: list) -> str:
    """``zone<k>_<shape>``, with ``_fixed`` or ``_v<n>`` (n-th distinct initial velocity) appended."""
    base = f"zone{zone.index}_{zone.shape}"
    if fixed:
        return base + "_fixed"
    if any(velocity):
        return f"{base}_v{velocities.index(velocity) + 1}"
    return base


def _material_table(zone: ZoneSpec) -> dict:
    m = zone.material
    table = {"rho": m.rho, "K": m.K, "G": m.G, "Gc": m.Gc, "model": m.model, "influence": m.influence}
    if m.model == "lps":
        table["convention"] = "peridem"  # PeriDEM's PDState applies its 3D formulas in 2D
    return table


def smallest_mesh_size(deck: PeriDEMInput, rows: np.ndarray, meshes: dict) -> float:
    """PeriDEM's ``h_min`` (m): the smallest mesh size over every particle and wall of the scene.

    Each placed particle's mesh is its zone's mesh scaled by its radius over the zone's reference
    radius, so its mesh size scales too (``DEMModel::setupContact`` takes the minimum over all
    particles, walls included; every ``Contact_Radius_Factor`` multiplies this one value).
    """
    spacing = {k: node_spacing(m.points) for k, (_, m) in meshes.items()}
    h = [spacing[int(zone)] * k for zone, k in zip(rows[:, 0], _scales(deck, rows))]
    h += [spacing[z.index] for z in deck.zones if z.is_wall]
    return float(min(h))


def _scales(deck: PeriDEMInput, rows: np.ndarray) -> np.ndarray:
    """PeriDEM's scale of each placed particle's mesh (``DEMModel::createGeometryAtSite``): its
    radius over the zone's reference radius for a grain; for a ``cuboid`` body, the placed cuboid's
    xmin over the reference's, ``(x - r/2) / xmin_ref`` (PeriDEM's own expression: 1 for a
    reference centred at the origin placed at x = 0 with ``r`` its x length, as in
    ``sphere_wall_impact``)."""
    zones = {z.index: z for z in deck.zones}
    out = []
    for p, (zone, x, r) in enumerate(zip(rows[:, 0], rows[:, 1], _radius(rows))):
        z = zones[int(zone)]
        k = (x - 0.5 * r) / z.parameters[0] if z.is_body else r / z.radius
        if not (math.isfinite(k) and k > 0):
            raise PeriDEMInputError(f"Particle_Generation.From_File: particle {p} of zone {z.index} ({z.shape}) "
                                    f"gets PeriDEM's mesh scale {k:g}, not a positive number",
                                    "Particle_Generation.From_File")
        out.append(k)
    return np.array(out)


def _turn(orient: float, dim: int) -> np.ndarray:
    """Rotation matrix of the turn ``orient`` (rad) about z (PeriDEM's ``util::rotate`` about (0, 0, 1))."""
    c, s = math.cos(orient), math.sin(orient)
    r = np.eye(dim)
    r[:2, :2] = [[c, -s], [s, c]]
    return r


def _body_walls(deck: PeriDEMInput, rows: np.ndarray, st: _State, meshes: dict, folder: Path, out_dir: Path):
    """``[[walls]]`` entries of the deformable bodies: each particle's mesh placed as PeriDEM places
    it (site + scale x turned reference node), written to ``folder``; with its placed mesh, particle
    id and zone."""
    entries, placed, ids, zone_of = [], {}, {}, {}
    scales = _scales(deck, rows)
    for z in (z for z in deck.zones if z.is_body):
        mine = np.flatnonzero(rows[:, 0] == z.index)
        for p in mine:
            name = f"zone{z.index}_{z.shape}" + (f"_{p}" if len(mine) > 1 else "")
            ref = meshes[z.index][1]
            pts = rows[p, 1:1 + deck.dim] + scales[p] * ref.points @ _turn(rows[p, -1], deck.dim).T
            placed[name] = SimplexMesh(pts, ref.cells)
            path = write_msh22(placed[name], folder / f"{name}.msh")
            m = z.material
            entries.append({"kind": "mesh", "name": name, "mesh_file": _rel(path, out_dir), "fixed": bool(st.fixed[p]),
                            "material": f"zone{m.source}", "horizon": m.horizon}
                           | ({"held": st.held[p]} if p in st.held else {}))
            ids[name], zone_of[name] = np.array([p]), z.index
    return entries, placed, ids, zone_of


def _law(deck: PeriDEMInput, za: int, zb: int, h_min: float, where: str) -> dict:
    pair = (min(za, zb), max(za, zb))
    law = deck.contact.get(pair)
    key = f"Contact.Zone_{pair[0]}{pair[1]}"
    if law is None:
        raise PeriDEMInputError(f"{key}: missing (needed for {where})", key)
    if law.Kn <= 0.0:
        raise PeriDEMInputError(f"{key}.Kn = 0 (no contact) between {where}: perifem cannot switch off "
                                "contact of a grain", f"{key}.Kn")
    return {"Kn": law.Kn, "contact_radius": law.radius_factor * h_min,
            "restitution": law.restitution if law.damping_on else 1.0,
            "friction": law.friction if law.friction_on else 0.0, "damping": "peridem",
            "damping_factor": law.beta_n_factor}


def _scheme(deck: PeriDEMInput) -> str:
    """perifem's ``time.scheme`` of PeriDEM's ``Discretization_Type.Time``."""
    return "central_difference" if deck.time_scheme == "central_difference" else "verlet"


def _header(deck: PeriDEMInput, conv_counts: str) -> str:
    return "\n".join([
        f"Imported from PeriDEM: {deck.path}",
        f"dt = Final_Time / Time_Steps = {deck.final_time!r} / {deck.time_steps} s (kept: force_dt = true)",
        conv_counts,
        "Grain meshes are the zones' reference grains at radius `size`; the placement `size` column",
        "is each grain's radius (PeriDEM's radius scale). Contact radii are absolute:",
        "Contact_Radius_Factor x the smallest node spacing of all placed particles and walls.",
        f"PeriDEM time scheme {deck.time_scheme!r}: time.scheme = {_scheme(deck)!r}.",
    ])


def _grain_types(deck: PeriDEMInput, rows: np.ndarray, st: _State, meshes: dict, h: dict, out: Path):
    """``[[grains]]`` entries: one per zone and (fixed, initial velocity), with their placements."""
    grains, ids, placements, zone_of, velocities = [], {}, {}, {}, []
    for z in deck.zones:
        mine = np.flatnonzero(rows[:, 0] == z.index)
        if z.is_wall or z.is_body or not mine.size:
            continue
        _check_grain_mesh(z, meshes[z.index][1])
        keys = [(bool(st.fixed[p]), tuple(float(c) for c in st.velocity[p])) for p in mine]
        for fixed, vel in dict.fromkeys(keys):
            if any(vel) and vel not in velocities:
                velocities.append(vel)
            name = _group_name(z, fixed, vel, velocities)
            family, params = z.family()
            m = z.material
            grains.append({
                "name": name, "family": family, "params": params, "size": z.radius,
                "horizon": m.horizon, "horizon_factor": m.horizon / h[z.index],
                "mesh_file": _rel(meshes[z.index][0], out.parent), "material": f"zone{m.source}",
                "placement": f"{out.stem}.{name}.csv", "velocity": list(vel), "fixed": fixed,
            })
            ids[name] = mine[[k == (fixed, vel) for k in keys]]
            zone_of[name] = z.index
            placements[name] = _placement_rows(rows[ids[name]], deck.dim)
    return grains, ids, placements, zone_of


def _container(deck: PeriDEMInput, rows: np.ndarray, meshes: dict) -> list[float]:
    """The deck's container, with each axis of no extent replaced by the particles' extent (m)."""
    dim = deck.dim
    lo, hi = np.array(deck.container[:dim]), np.array(deck.container[dim:])
    reach = np.array([np.linalg.norm(meshes[int(z)][1].points, axis=1).max() * k
                      for z, k in zip(rows[:, 0], _scales(deck, rows))])
    pos = rows[:, 1:1 + dim]
    flat = hi <= lo
    lo[flat] = (pos - reach[:, None]).min(axis=0)[flat]
    hi[flat] = (pos + reach[:, None]).max(axis=0)[flat]
    return [float(v) for v in np.concatenate([lo, hi])]


def import_peridem(input_yaml: str | Path, out: str | Path, regenerate_meshes: bool = False) -> Conversion:
    """Convert a PeriDEM 2D or 3D scene into a perifem scene file.

    Parameters
    ----------
    input_yaml : path
        PeriDEM's ``input_0.yaml``.
    out : path
        The TOML scene to write; one placement CSV per grain type is written next to it
        (``<stem>.<grain type>.csv``).
    regenerate_meshes : bool
        Mesh each zone's ``.geo`` (next to its ``.msh``) again with Gmsh into ``<stem>_meshes/``
        instead of reading the ``.msh`` files.

    Returns
    -------
    Conversion

    Raises
    ------
    PeriDEMInputError
        A physics key that cannot be mapped (the message names its path in the deck).
    perifem.scene.SceneError
        The converted scene does not validate.

    Warns
    -----
    IgnoredKeysWarning
        The deck's keys without physical meaning here, in one warning.
    """
    from perifem.scene.load import load_scene

    deck = read_input(input_yaml)
    if deck.dim == 3 and any(z.is_wall for z in deck.zones):
        k = next(z.index for z in deck.zones if z.is_wall)
        raise PeriDEMInputError(f"Zone.Zone_{k}.Is_Wall: meshed wall bodies of 3D scenes are not supported",
                                f"Zone.Zone_{k}.Is_Wall")
    out = Path(out)
    out_dir = out.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    meshes = _meshes(deck, out_dir / f"{out.stem}_meshes" if regenerate_meshes else None)
    h = {k: m.min_edge() for k, (_, m) in meshes.items()}
    rows = read_placement(deck)
    st = _states(deck, rows[:, 0])
    h_min = smallest_mesh_size(deck, rows, meshes)

    materials = {f"zone{z.material.source}": _material_table(z) for z in deck.zones}
    grains, ids, placements, zone_of = _grain_types(deck, rows, st, meshes, h, out)
    walls, bodies, body_ids, body_zone = _body_walls(deck, rows, st, meshes, out_dir / f"{out.stem}_bodies", out_dir)
    ids |= body_ids
    zone_of |= body_zone
    for w, z in enumerate(z for z in deck.zones if z.is_wall):
        fixed, vel = _wall_motion(z, st.wall_rates[z.index], deck.dim)
        name = f"zone{z.index}_wall"
        walls.append({"kind": "mesh", "name": name, "mesh_file": _rel(meshes[z.index][0], out_dir),
                      "fixed": fixed, "material": f"zone{z.material.source}"}
                     | ({"velocity": vel} if vel is not None else {}))
        ids[name], zone_of[name] = np.array([len(rows) + w]), z.index  # walls follow the placed particles

    pairs = []
    names = [g["name"] for g in grains]
    for i, a in enumerate(names):  # deformable bodies are walls of the scene: they meet grains only
        for b in names[i:] + [w["name"] for w in walls]:
            pairs.append({"between": [a, b], **_law(deck, zone_of[a], zone_of[b], h_min, f"{a} and {b}")})
    contact = {k: v for k, v in pairs[0].items() if k != "between"} if pairs else {}
    contact["surface"] = "all_nodes"  # PeriDEM searches contact partners among all nodes
    contact["pairs"] = pairs

    conv = Conversion(deck, {}, "", out, {k: m for k, (_, m) in meshes.items()}, ids, placements, zone_of, bodies)
    counts = conv.summary()
    scene: dict[str, Any] = {
        "description": f"PeriDEM scene {deck.path.parent.name}: {counts}",
        "packing": {"dim": deck.dim, "container": _container(deck, rows, meshes)},
        "model": {"kind": "peridynamic"},
        "materials": materials,
        "grains": grains,
    }
    if walls:
        scene["walls"] = walls
    scene["loads"] = {"gravity": list(deck.gravity)}
    scene["time"] = {"dt": deck.dt, "steps": deck.time_steps, "force_dt": True, "scheme": _scheme(deck)}
    scene["contact"] = contact
    if deck.output_interval is not None:
        scene["output"] = {"every": deck.output_interval}

    header = "x,y,theta,size" if deck.dim == 2 else "x,y,z,qw,qx,qy,qz,size"
    for name, p in placements.items():
        lines = [header] + [",".join(repr(float(v)) for v in row) for row in p]
        (out_dir / f"{out.stem}.{name}.csv").write_text("\n".join(lines) + "\n")
    conv.scene, conv.toml = scene, to_toml(scene, _header(deck, counts))
    out.write_text(conv.toml)
    load_scene(out)
    return conv
