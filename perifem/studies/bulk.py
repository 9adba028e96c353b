"""The 400-grain entanglement study: scenes, runs and their rows (``experiments/entanglement_study.py``).

Design (what the study holds fixed and what it varies):

* every shape starts from the same bulk packing fraction ``phi0`` (a dilute random deposition,
  ``packing.method = "deposition"``), not from a lattice whose cell follows the outer radius;
* boxes ``width_grains`` outer diameters wide (15-20 keeps the walls' share of the weight small);
* replicate k of a shape draws its positions and orientations from
  :func:`perifem.studies.design.replicate_seed` of the shape's label and k, so no two shapes share
  draws;
* the free-standing column is a separate, smaller pile of fixed aspect ratio (height over width
  ``column_aspect`` at the shape's settled windowed fraction, :func:`column_grains`), so that the
  column test does not follow each shape's area; its piles are small enough for the kinematic
  interlocking measures (at most 100 grains);
* rigid grains; the peridynamic check reruns a subset with deformable grains.

:func:`run_folder` runs one scene with ``perifem run`` in a fresh process (two at a time on two
cores, see :func:`run_all`) and reuses a folder whose scene text is unchanged and whose summary is
complete, so an interrupted study continues where it stopped; a run stopped mid-way resumes from
its checkpoint. Every row carries the digest of its scene text (:func:`scene_digest`), so that the
study's committed record (``runs.json``) stands for its runs where their folders are gone
(:func:`recorded_rows`): another machine continues the study without running them again.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterable

from perifem.studies.design import grains_for_aspect, replicate_seed
from perifem.studies.settling import DEG, GRAIN, Shape, circumradius, grain_area

__all__ = ["BulkSettings", "study_shapes", "settle_scene", "CONTROLS", "control_settings", "pd_check_settings", "kn_check_settings", "column_scene_text",
           "column_grains", "Job", "finished_summary", "run_folder", "run_all", "ROW_KEYS", "row_of", "phi_of",
           "scene_digest", "recorded_rows", "recorded_runs"]


@dataclass(frozen=True)
class BulkSettings:
    """Everything a run needs besides the shape and the replicate (SI units: m, kg/m^3, Pa, N/m^7, s).

    ``internal_damping`` (1/s) is the material damping of peridynamic grains (0: none, the key left
    out; rigid grains have no internal motion). ``Kn`` is the node-pair stiffness; the deepest
    penetration of every run is reported so that a too-soft contact shows. ``skin`` is the Verlet
    skin over Rc (a dilute fall rebuilds less often).
    """

    grains: int = 400
    seeds: int = 10
    model: str = "rigid"
    size: float = 1.0e-3
    mesh_size: float = 2.0e-4
    rc_factor: float = 0.95
    width_grains: float = 18.0
    phi0: float = 0.15
    rho: float = 1200.0
    K: float = 2.0e9
    internal_damping: float = 0.0
    Kn: float = 2.0e21
    friction: float = 0.5
    restitution: float = 0.5
    gravity: float = 9.81
    settle_speed: float = 1.0e-3
    settle_window: float = 0.01
    t_end: float = 0.6
    skin: float = 1.0
    column_aspect: float = 1.0
    column_width_grains: float = 7.0
    column_time: float = 0.1
    every: int = 2000
    checkpoint_every: int = 20000
    variant: str = ""
    draws: str | None = None

    @property
    def label_suffix(self) -> str:
        """`` (variant)`` for a control or check run, empty for the main study."""
        return f" ({self.variant})" if self.variant else ""

    @property
    def seed_suffix(self) -> str:
        """What the replicate seeds are drawn from beside the shape's label: ``draws`` when given
        (runs that must start alike, e.g. rigid and peridynamic grains; "" for the main study's
        starts), else the variant's suffix."""
        if self.draws is None:
            return self.label_suffix
        return f" ({self.draws})" if self.draws else ""

    @property
    def contact_radius(self) -> float:
        """Rc = rc_factor h (m)."""
        return self.rc_factor * self.mesh_size


def study_shapes(per_family: int = 3) -> list[Shape]:
    """Crosses (arm 1, width 0.25) by hook 0.25-1.25, C-shapes (inner radius 0.75) by mouth
    20-60 deg, pacmen by mouth 20-90 deg: ``per_family`` evenly spaced values of each (3 or 5)."""
    def spread(lo: float, hi: float) -> list[float]:
        return [lo + (hi - lo) * k / (per_family - 1) for k in range(per_family)] if per_family > 1 else [lo]

    cross = (("arm", 1.0), ("width", 0.25))
    return ([Shape("cross", "hook", round(h, 4), cross) for h in spread(0.25, 1.25)]
            + [Shape("cshape", "mouth", round(m, 4) * DEG, (("inner", 0.75),)) for m in spread(20.0, 60.0)]
            + [Shape("pacman", "mouth", round(m, 4) * DEG) for m in spread(20.0, 90.0)])


def _width(shape: Shape, s: BulkSettings, grains_wide: float) -> float:
    return grains_wide * 2.0 * circumradius(shape) * s.size


def _common(shape: Shape, s: BulkSettings, count: int) -> str:
    """The scene text after the container and walls: grains, loads, contact, stop and output."""
    tol = 0.5 * s.rho * grain_area(shape) * s.size**2 * s.settle_speed**2  # J per m of thickness
    damping = f"internal_damping = {s.internal_damping!r}\n" if s.internal_damping else ""
    return f"""[model]
kind = "{s.model}"
[materials.grain]
rho = {s.rho!r}
K = {s.K!r}
G = {0.665 * s.K!r}
model = "pmb"
{damping}[[grains]]
name = "{GRAIN}"
family = "{shape.family}"
params = {shape.toml_params()}
size = {s.size!r}
mesh_size = {s.mesh_size!r}
material = "grain"
count = {count}
[loads]
gravity = [0.0, {-s.gravity!r}]
[time]
t_end = {s.t_end!r}
[contact]
Kn = {s.Kn!r}
restitution = {s.restitution!r}
friction = {s.friction!r}
contact_radius_factor = {s.rc_factor!r}
skin = {s.skin!r}
[stop]
settle_tolerance = {tol!r}
settle_window = {s.settle_window!r}
[output]
every = {s.every}
checkpoint_every = {s.checkpoint_every}
xdmf = false
png = true
"""


def _box(width: float, height: float, extra: str, seed: int, method: str, description: str) -> str:
    """[packing] and the three planes of an open box ``width`` x ``height`` (m)."""
    walls = [("floor", [0.0, 0.0], [0.0, 1.0]), ("left", [0.0, 0.0], [1.0, 0.0]),
             ("right", [width, 0.0], [-1.0, 0.0])]
    planes = "".join(f'[[walls]]\nkind = "plane"\nname = "{name}"\npoint = {point}\nnormal = {normal}\n'
                     for name, point, normal in walls)
    return (f'description = "{description}"\n[packing]\ndim = 2\ncontainer = {[0.0, 0.0, width, height]}\n'
            f'method = "{method}"\nseed = {seed}\n{extra}' + planes)


def settle_scene(shape: Shape, s: BulkSettings, replicate: int) -> str:
    """Scene text of replicate ``replicate`` (0-based) of ``shape``: ``s.grains`` grains deposited at
    the bulk fraction ``s.phi0`` in a box ``s.width_grains`` outer diameters wide (floor and two side
    planes), settling under gravity until every grain's kinetic energy stays below that of the grain
    at ``s.settle_speed`` for ``s.settle_window`` (capped at ``s.t_end``)."""
    width = _width(shape, s, s.width_grains)
    r = circumradius(shape) * s.size + s.contact_radius
    fill = s.grains * grain_area(shape) * s.size**2 / (s.phi0 * (width - 2 * r))
    label = shape.label + s.label_suffix  # a control draws its own positions and orientations
    seed = replicate_seed(shape.label + s.seed_suffix, replicate)
    text = _box(width, 1.1 * fill + 6 * r, f"packing_fraction = {s.phi0!r}\n", seed,
                "deposition", f"entanglement study: {label}, replicate {replicate}")
    return text + _common(shape, s, s.grains)


#: The controls: contact radius 0.75 and 1.25 times the study's (the shapes' I_eff move with it),
#: and grains scaled to the reference shape's area or outer radius (the node spacing, hence Rc, kept).
CONTROLS = ("rc0.75", "rc1.25", "area", "circumradius")


def control_settings(shape: Shape, s: BulkSettings, control: str, reference: Shape) -> BulkSettings:
    """The settings of ``shape`` in the control run ``control`` (one of :data:`CONTROLS`):
    ``rcF`` multiplies the contact radius factor by F; ``area`` and ``circumradius`` scale the grain
    size so that its area or its outer radius is that of ``reference`` at the study's size."""
    if control.startswith("rc"):
        return replace(s, rc_factor=s.rc_factor * float(control[2:]), variant=control)
    if control == "area":
        scale = math.sqrt(grain_area(reference) / grain_area(shape))
    elif control == "circumradius":
        scale = circumradius(reference) / circumradius(shape)
    else:
        raise ValueError(f"control {control!r} is not one of {', '.join(CONTROLS)}")
    return replace(s, size=s.size * scale, variant=control)


def pd_check_settings(s: BulkSettings, grains: int = 100, K: float = 2.0e6,
                      internal_damping: float = 1.0e3) -> tuple[BulkSettings, BulkSettings]:
    """The peridynamic check: ``grains`` grains, in the column piles' box (``column_width_grains``
    outer diameters wide, so that the pile is deep enough for the windowed packing fraction), as
    peridynamic PMB grains of bulk modulus ``K`` (Pa: soft enough for a step near the rigid one's,
    stiff enough for contact strains below ~1e-3) with the material damping ``internal_damping``
    (1/s: their vibrations decay within a tenth of the settle window, as a real grain's do,
    instead of ringing on and shaking their neighbours), and the same piles with rigid grains,
    both from the same draws."""
    draws = f"n{grains}"
    s = replace(s, width_grains=s.column_width_grains)
    return (replace(s, grains=grains, model="rigid", variant=f"rigid {grains}", draws=draws),
            replace(s, grains=grains, model="peridynamic", K=K, internal_damping=internal_damping,
                    variant=f"pd {grains}", draws=draws))


def kn_check_settings(s: BulkSettings, factor: float = 4.0) -> BulkSettings:
    """The contact-stiffness check: ``factor`` times Kn (the deepest penetrations shrink by about its
    square root, the step too) from the main study's own starts, so each run pairs with one of it."""
    return replace(s, Kn=s.Kn * factor, variant=f"Kn x{factor:g}", draws="")


def column_grains(shape: Shape, s: BulkSettings, phi: float) -> int:
    """Grains of a column pile of height over width ``s.column_aspect`` at the settled fraction ``phi``."""
    return grains_for_aspect(grain_area(shape) * s.size**2, _width(shape, s, s.column_width_grains),
                             s.column_aspect, phi)


def column_scene_text(shape: Shape, s: BulkSettings, replicate: int, phi: float) -> str:
    """Scene text of the column pile of ``shape``: :func:`column_grains` grains deposited as the
    settle piles are, in a box ``s.column_width_grains`` diameters wide, settled, then the
    free-standing-column test (``[column]``: side walls removed) for ``s.column_time``."""
    s_col = replace(s, grains=column_grains(shape, s, phi), width_grains=s.column_width_grains)
    text = settle_scene(shape, s_col, replicate).replace("entanglement study:", "entanglement study column:")
    return text + f"[column]\nduration = {s.column_time!r}\n"


@dataclass(frozen=True)
class Job:
    """One run: its scene text and folder, and the summary keys a finished run must have."""

    text: str
    folder: Path
    require: tuple[str, ...] = ("settled",)


def finished_summary(job: Job) -> dict | None:
    """The summary of ``job``'s finished run in its folder (same scene text, complete), or None."""
    path, done = job.folder / "scene.toml", job.folder / "summary.json"
    if not (done.exists() and path.exists() and path.read_text() == job.text):
        return None
    summary = json.loads(done.read_text())
    if summary.get("interrupted") or not all(k in summary for k in job.require):
        return None
    return summary


def run_folder(job: Job, perifem: str | None = None, ranks: int = 1, rerun_stale: bool = False) -> dict:
    """Run ``job`` with ``perifem run`` in a fresh process (``ranks`` MPI ranks), or return the summary
    of the identical finished run in its folder; a run with a checkpoint and no complete summary
    resumes from it. ``rerun_stale``: a finished run whose recorded code no longer matches
    (:func:`perifem.studies.provenance.stale_reason`) runs again from its start. Returns the
    summary with ``wall_seconds`` (0 for a reused run)."""
    from perifem.studies.provenance import stale_reason

    summary = finished_summary(job)
    if summary is not None and not (rerun_stale and stale_reason((summary.get("provenance") or {}).get("code"))):
        return {**summary, "wall_seconds": 0.0}
    job.folder.mkdir(parents=True, exist_ok=True)
    scene = job.folder / "scene.toml"
    if summary is not None:  # stale: from the start, not from its final checkpoint
        (job.folder / "checkpoint.h5").unlink(missing_ok=True)
    resume = scene.exists() and scene.read_text() == job.text and (job.folder / "checkpoint.h5").exists()
    scene.write_text(job.text)
    (job.folder / "summary.json").unlink(missing_ok=True)
    exe = perifem or str(Path(sys.executable).with_name("perifem"))
    cmd = [exe, "run", str(scene), "--out", str(job.folder), "--quiet"] + (["--resume"] if resume else [])
    if ranks > 1:
        cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", str(ranks)] + cmd
    t0 = time.perf_counter()
    with open(job.folder / "run.log", "a") as log:
        code = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=os.environ.copy()).returncode
    if code != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (exit {code}); see {job.folder / 'run.log'}")
    summary = finished_summary(job)
    if summary is None:
        raise RuntimeError(f"{job.folder}: the run ended without a complete summary.json")
    return {**summary, "wall_seconds": time.perf_counter() - t0}


def run_all(jobs: Iterable[Job], workers: int = 2, done: Callable[[Job, dict], None] | None = None,
            rerun_stale: bool = False, perifem: str | None = None) -> list[dict | None]:
    """Run the jobs ``workers`` at a time (one rank each, :func:`run_folder`); ``done(job, summary)``
    after each. A run that fails (e.g. a start whose packing cannot place every grain) is reported
    on stderr with its log and gives None; the others go on, and the next call tries it again."""
    jobs = list(jobs)

    def one(job: Job) -> dict | None:
        try:
            summary = run_folder(job, perifem=perifem, rerun_stale=rerun_stale)
        except RuntimeError as err:
            print(f"run failed, the others go on: {err}", file=sys.stderr, flush=True)
            return None
        if done is not None:
            done(job, summary)
        return summary

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        return list(pool.map(one, jobs))


#: Summary keys kept per run.
ROW_KEYS = ("grains", "settled", "steps", "seconds", "simulated_time", "dt", "deepest_penetration_ratio",
            "height_max", "height_max_initial", "height_change", "height_window", "height_window_error",
            "height_window_initial", "packing_fraction_window", "packing_fraction_window_error",
            "packing_fraction_window_initial", "packing_fraction", "coordination_number",
            "coordination_number_rc110", "coordination_number_rc125", "coordination_number_force",
            "coordination_number_no_rattlers", "rattler_fraction", "hull_overlap_pairs_per_grain",
            "interlocked_pairs_per_grain", "interlock_undetermined_pairs", "locked_fraction", "locked_undetermined",
            "locked_fraction_upper", "lock_refine", "column_height_ratio", "column_height_ratio_p95", "column_spread",
            "column_collapse", "pullout_peak_weight", "pullout_work_weight", "pulled_grains")


def scene_digest(text: str) -> str:
    """The digest of a run's scene text (16 hex digits): the key of its row in the study's record."""
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def recorded_rows(record: Path) -> dict[str, dict]:
    """The rows of a study's record (its ``runs.json``) by their scene digest; rows without one
    (written before rows carried it) and a missing record give none."""
    if not record.exists():
        return {}
    return {r["scene"]: r for r in json.loads(record.read_text())["runs"] if r.get("scene")}


def recorded_runs(jobs: Iterable[Job], record: dict[str, dict], rerun_stale: bool = False) -> dict[Path, dict]:
    """The recorded rows, by folder, of the jobs whose folder holds no finished run and whose scene
    text is in ``record`` (:func:`recorded_rows`): those runs are done. ``rerun_stale``: not those
    whose recorded code is stale (:func:`perifem.studies.provenance.stale_reason`)."""
    from perifem.studies.provenance import stale_reason

    rows, cache = {}, {}
    for job in jobs:
        row = record.get(scene_digest(job.text))
        if row is None or finished_summary(job) is not None:
            continue
        if not (rerun_stale and stale_reason(row.get("code"), cache=cache)):
            rows[job.folder] = row
    return rows


def row_of(shape: Shape, replicate: int, summary: dict, kind: str, variant: str = "", scene: str | None = None) -> dict:
    """One table row: the shape (its label with `` (variant)`` for a control), the replicate,
    ``kind`` ("settle" or "column"), the digest of the run's scene text ``scene`` (see
    :func:`scene_digest`) and :data:`ROW_KEYS`; ``window_height_change`` is the change
    of the windowed height (from the grain area over width times the windowed fraction: the same
    for every start at one phi0, unlike the node maximum)."""
    row = {"shape": shape.label + (f" ({variant})" if variant else ""), "family": shape.family, "param": shape.param,
           "value": shape.value, "variant": variant, "replicate": replicate, "kind": kind,
           "wall_seconds": summary.get("wall_seconds"), "scene": scene}
    row.update({k: summary.get(k) for k in ROW_KEYS})
    row["code"] = (summary.get("provenance") or {}).get("code")
    n, undecided = summary.get("grains"), summary.get("locked_undetermined")
    row["locked_undetermined_fraction"] = undecided / n if n and undecided is not None else None
    h0, h = summary.get("height_window_initial"), summary.get("height_window")
    row["window_height_change"] = (h0 - h) / h0 if h0 and h is not None else None
    return row


def phi_of(rows: list[dict], label: str, first: int = 2) -> float | None:
    """Mean settled windowed fraction of a shape's settle replicates ``0 .. first - 1`` (None until
    all of them are done): the column pile's size, fixed once those runs exist."""
    vals = [r["packing_fraction_window"] for r in rows if r["shape"] == label and r["kind"] == "settle"
            and r["replicate"] < first and r.get("packing_fraction_window") is not None]
    return sum(vals) / len(vals) if len(vals) == first else None


def isfinite(value) -> bool:
    """A number that is not None, NaN or infinite."""
    return value is not None and math.isfinite(value)
