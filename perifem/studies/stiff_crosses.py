"""The stiff-crosses scene: a few hooked crosses dropped into a box, as rigid or peridynamic grains.

One scene shared by the rigid-against-peridynamic benchmark (``experiments/bench/bench_rigid_vs_pd.py``),
the engine benchmark and the validations that reuse its grains (the rigid time-step margin and the
rigid-against-PD height change under ``experiments/validation/``): 1 mm crosses (arm 1, width
0.25, hook 1), rho = 1200 kg/m^3, K = 2 GPa (no Gc), g = 5000 m/s^2, restitution 0.5 and friction
0.5, in a box, until ``perifem run``'s settle test holds. Each model has its damping calibrated to
the restitution: rigid grains node dashpots calibrated by a two-grain collision
(``zeta_from = "calibrated"``), peridynamic grains grain-centre dashpots with the spring-dashpot
damping ratio (``damping = "centre"``, ``zeta_from = "formula"``).
"""
from __future__ import annotations

__all__ = ["SETTLE_WINDOW", "GRAVITY", "scene_text"]

#: Settle window of the scene (s) and its gravity (m/s^2, along -y).
SETTLE_WINDOW = 2.0e-4
GRAVITY = 5000.0

_SCENE = """
description = "stiff crosses settling, {kind} grains"
[packing]
dim = 2
container = [0.0, 0.0, {width}, {height}]
seed = {seed}
height = {height}
[model]
kind = "{kind}"
{modal}[materials.stiff]
rho = 1200.0
K = {K}
{internal}[[grains]]
name = "cross"
family = "cross"
params = {{ hook = 1.0, arm = 1.0, width = 0.25 }}
size = 1.0e-3
mesh_size = {h}
material = "stiff"
count = {grains}
[[walls]]
kind = "box"
name = "box"
[loads]
gravity = [0.0, {gravity}]
[time]
t_end = {t_end}
[contact]
restitution = 0.5
friction = 0.5
damping = "{damping}"
zeta_from = "{zeta_from}"
[stop]
settle_tolerance = {tol}
settle_window = {window}
[output]
every = {every}
xdmf = false
png = false
"""


def scene_text(kind: str, h: float, grains: int, seed: int, width: float, height: float, t_end: float, tol: float,
               every: int, K: float = 2.0e9, modes: int = 8, modal_damping: float = 0.0,
               mode_mass_scale: float = 1.0, internal_damping: float = 0.0) -> str:
    """The scene (TOML text) for one grain model and mesh size.

    Parameters
    ----------
    kind : {"rigid", "peridynamic", "modal"}
        ``[model] kind`` (modal grains get the rigid grains' contact damping).
    h : float
        Mesh size (m).
    grains, seed : int
        Number of crosses and the packing seed.
    width, height : float
        Box (m), lower left corner at the origin.
    t_end : float
        Simulated time cap (s).
    tol : float
        Settle tolerance: every grain's rigid-body kinetic energy below it (J per m of thickness).
    every : int
        Output interval (steps).
    K : float
        Bulk modulus (Pa).
    modes, modal_damping, mode_mass_scale : int, float, float
        ``model.modes``, ``model.modal_damping`` and ``model.mode_mass_scale`` of modal grains.
    internal_damping : float
        The material's ``internal_damping`` (1/s; 0: undamped grains, the key left out).
    """
    if kind not in ("rigid", "peridynamic", "modal"):
        raise ValueError(f"[model] kind = {kind!r}: expected 'rigid', 'peridynamic' or 'modal'")
    bodies = kind != "peridynamic"  # rigid and modal grains: node dashpots calibrated on rigid pairs
    return _SCENE.format(kind=kind, h=h, grains=grains, seed=seed, width=width, height=height, t_end=t_end, tol=tol,
                         every=every, K=K, gravity=-GRAVITY, window=SETTLE_WINDOW,
                         internal=f"internal_damping = {internal_damping}\n" if internal_damping else "",
                         modal=(f"modes = {modes}\nmodal_damping = {modal_damping}\nmode_mass_scale = {mode_mass_scale}\n"
                                if kind == "modal" else ""),
                         damping="node" if bodies else "centre", zeta_from="calibrated" if bodies else "formula")
