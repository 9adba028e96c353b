"""The peridynamic model of a scene: grains, bond operators, contact, walls, time step, stepper.

1. mesh and place the grains, distribute them whole per rank; meshed walls are kinematic bodies
   (:mod:`perifem.solver.bodies`), rigid grain types of a mixed scene move as bodies over their
   nodes (:mod:`perifem.solver.rigid_nodes`);
2. one bond operator (PMB, or the state-based LPS) per (material, horizon) group, bonds filtered
   by the grain meshes (no bond across a mouth), the contact model of the boundary nodes and the
   walls;
3. time step (:mod:`perifem.solver.time_step`): the smaller of the peridynamic (Silling-Askari)
   and contact limits times the scene's safety factor, bounded by ``t_end`` and the travel per
   step; a user ``dt`` above the limit is refused (naming ``time.dt`` and the limit) unless
   ``time.force_dt``; the largest initial approach speed is checked against what the contact can
   stop within Rc/2.

Material moduli: :mod:`perifem.pd.material` (``bulk_modulus``, ``young_modulus``,
``shear_modulus``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from mpi4py import MPI

from perifem.contact import ContactModel, ContactNodes
from perifem.contact.law import LawTable, damping_mode, laws_from_scene
from perifem.contact.peridem_damping import PeriDEMDashpots
from perifem.contact.timestep import admissible_speed, max_partners, node_contact_time_step
from perifem.contact.walls import AnalyticWall, WallSet
from perifem.mesh.cells import boundary_mask, lumped_volumes
from perifem.io.gmsh22 import node_spacing
from perifem.pd.bonds import Bonds, find_bonds
from perifem.pd.integrator import sharp_time_step
from perifem.pd.lps import LPS, StateOperator
from perifem.pd.material import PMB, bulk_modulus, shear_modulus, young_modulus
from perifem.pd.operator import BondOperator
from perifem.pd.segment import mesh_segment_filter
from perifem.solver.bodies import body_contact_grain, fixed_grains, fixed_types, held_nodes, is_body
from perifem.solver.build import GrainSystem, build_grains
from perifem.solver.internal_damping import InternalDamping
from perifem.solver.model_choice import choose_models
from perifem.solver.rigid_nodes import rigid_nodes
from perifem.solver.stepper import CoupledStepper, stable_time_step
from perifem.solver.time_step import (TimeStep, check_before_calibration, check_run_length, choose_time_step,
                                      rigid_time_step)

__all__ = ["Model", "build_model", "bond_operators", "contact_time_limit", "LawsOf"]

#: ``laws_of(scene, system) -> (LawTable, wall laws)``: the contact laws of a scene.
LawsOf = Callable[[Any, GrainSystem], tuple[LawTable, dict]]


def _subset(bonds: Bonds, keep: np.ndarray, comm: MPI.Comm) -> Bonds:
    return Bonds(bonds.i[keep], bonds.j[keep], bonds.xi[keep], bonds.vol_i[keep], bonds.vol_j[keep],
                 bonds.beta[keep], bonds.delta, comm.allreduce(int(keep.sum()), op=MPI.SUM))


def bond_operators(scene: Any, system: GrainSystem, rigid_type: np.ndarray | None = None) -> list[BondOperator]:
    """One PMB or LPS operator per (material, horizon) group of the deformable grain types
    (not fixed, not in ``rigid_type``) (collective)."""
    cloud, comm = system.cloud, system.cloud.comm
    dim = cloud.dim
    seg = mesh_segment_filter(system.references, system.grain_ref, system.transforms)
    node_type = system.node_type
    groups: dict[tuple[str, float], list[int]] = {}
    for t, g in enumerate(scene.grains):
        if not g.fixed and not (rigid_type is not None and rigid_type[t]):  # kinematic and rigid: no bonds
            groups.setdefault((g.material, g.horizon), []).append(t)
    ops = []
    for (mat_name, horizon), types in groups.items():
        m = scene.materials[mat_name]
        gc = None if (m.Gc is None or math.isinf(m.Gc)) else m.Gc
        if m.model == "lps" and m.convention == "peridem":  # PeriDEM's bond family: no segment filter
            h_ref = np.array([node_spacing(r.points) for r in system.references])
            bonds = find_bonds(cloud, horizon, peridem_h=h_ref[system.grain_ref][cloud.grain])
        else:
            bonds = find_bonds(cloud, horizon, seg)
        index = bonds.i - cloud.offset
        subset = _subset(bonds, np.isin(node_type[index], types), comm)
        if m.model == "lps":
            material = LPS(K=bulk_modulus(m), G=shear_modulus(m), rho=m.rho, delta=horizon, dim=dim, Gc=gc,
                           influence="linear" if m.influence == "conical" else "constant",
                           convention=m.convention)
            ops.append(StateOperator(cloud, subset, material))
        else:
            material = PMB(E=young_modulus(m, dim), rho=m.rho, delta=horizon, dim=dim, Gc=gc,
                           influence=m.influence)
            ops.append(BondOperator(cloud, subset, material))
    return ops


def contact_time_limit(scene: Any, system: GrainSystem, laws: Any, wall_laws: dict,
                       rigid_type: np.ndarray | None = None) -> float:
    """Contact stable step (s): node pairs of every grain-type pair and every wall, with damping;
    pairs of rigid grain types (``rigid_type``, with fixed ones and walls) by the rigid-body bound
    (:func:`perifem.solver.time_step.rigid_time_step`: a node of a rigid grain moves with the
    grain's mass, not its own)."""
    limit = math.inf
    refs = {int(t): system.references[k] for k, t in enumerate(system.reference_type)}
    rigid = set()
    if rigid_type is not None and np.any(rigid_type):
        rigid = {t for t, g in enumerate(scene.grains) if rigid_type[t] or g.fixed}
        limit = rigid_time_step(scene, system, laws, wall_laws, rigid)[0]
    vmax, partners = {}, {}
    every_node = scene.contact.surface == "all_nodes"  # every node a contact candidate
    for t, ref in refs.items():
        vol = lumped_volumes(ref.points, ref.cells)
        vmax[t] = float(vol.max())
        partners[t] = ref.points if every_node else ref.points[boundary_mask(ref.cells, len(ref.points))]
    rho = {t: scene.materials[g.material].rho for t, g in enumerate(scene.grains)}
    for (a, b), law in laws.laws.items():
        if a in refs and b in refs and not {a, b} <= rigid:
            p = max_partners(partners[a], law.Rc)
            limit = min(limit, node_contact_time_step(law.Kn, vmax[a], rho[a], vmax[b], rho[b], law.zeta, p))
    for (w, t), law in wall_laws.items():
        if t in refs and t not in rigid:
            p = max_partners(partners[t], law.Rc)
            limit = min(limit, node_contact_time_step(law.Kn, vmax[t], rho[t], vmax[t], math.inf, law.zeta, p))
    return limit


def choose_pd_time_step(scene: Any, ops: list[BondOperator], contact_limit: float, rc: float) -> TimeStep:
    """The run's step (:func:`perifem.solver.time_step.choose_time_step`) from the peridynamic
    (Silling-Askari; the sharper estimate for a given ``time.dt`` above it) and contact limits."""
    limit, parts = stable_time_step(ops, contact_limit)
    return choose_time_step(scene, parts["pd_silling_askari"], contact_limit, rc,
                            sharper=lambda: min(sharp_time_step(op)[0] for op in ops))


def peridem_dashpots(scene: Any, system: GrainSystem, cloud: Any, grain_rho: np.ndarray, fixed_grain: np.ndarray,
                     zeta: np.ndarray, laws: Any, contact: ContactModel) -> PeriDEMDashpots:
    """PeriDEM's particle-level dashpots of a scene (``contact.damping = "peridem"``)."""
    K = np.array([bulk_modulus(scene.materials[g.material]) for g in scene.grains])
    K_eff = 2.0 * np.outer(K, K) / np.add.outer(K, K)
    radius = np.array([system.references[k].size for k in system.grain_ref])
    site = np.array([t.translation for t in system.transforms], float).reshape(len(radius), -1)
    wall = np.array([is_body(scene.grains[t]) for t in system.grain_type], bool)
    wall_nodes = np.concatenate(cloud.comm.allgather(cloud.global_index[wall[cloud.grain]]))
    return PeriDEMDashpots(cloud.comm, cloud.grain, cloud.volume, cloud.x, site, system.grain_type, radius,
                           grain_rho, fixed_grain, wall, wall_nodes, zeta, K_eff, laws.table["Rc"], contact)


@dataclass
class Model:
    """What a peridynamic run steps: grains, operators, contact, walls, time step, stepper."""

    system: GrainSystem
    ops: list
    n_bonds: int
    laws: Any
    wall_laws: dict
    walls: WallSet | None
    ts: TimeStep
    stepper: CoupledStepper
    adaptive: None = None  # the peridynamic step is fixed (rigid runs: an AdaptiveStep with time.adaptive)

    @property
    def engine(self) -> CoupledStepper:
        """The stepper, as the run loop's :class:`~perifem.solver.engine.Engine`."""
        return self.stepper


def build_model(scene: Any, comm: MPI.Comm, laws_of: LawsOf | None = None, log=lambda message: None,
                max_steps: int | None = None) -> Model:
    """Grains, bond operators, contact, walls, time step and stepper of a scene (collective).

    ``laws_of(scene, system)`` gives the contact laws (the run's calibration pre-pass,
    :func:`perifem.solver.calibration.contact_laws`); default: the scene's laws with Tsuji's
    damping ratio. A run above ``time.max_steps`` (``max_steps``: the command line's cap) or a
    contact too soft for the weight is refused before it is called (:mod:`perifem.solver.time_step`).
    """
    system = build_grains(scene, comm)
    cloud = system.cloud
    dim = cloud.dim
    log(f"{system.n_grains} grains, {cloud.n_global} nodes on {comm.size} rank(s)")
    kinds = choose_models(scene).kinds
    rigid_type = np.array([k == "rigid" and not g.fixed for k, g in zip(kinds, scene.grains)], bool)
    if rigid_type.any():
        log(f"{int(rigid_type[system.grain_type].sum())} grains move as rigid bodies over their nodes "
            "(perifem.solver.rigid_nodes)")
    ops = bond_operators(scene, system, rigid_type)
    n_bonds = sum(op.bonds.n_global for op in ops)
    grain_rho = np.array([scene.materials[scene.grains[t].material].rho for t in system.grain_type])
    nodes = ContactNodes.from_cloud(cloud, grain_rho, system.grain_type)
    if scene.contact.surface == "all_nodes":  # interior nodes are contact candidates too (PeriDEM's search)
        nodes = dataclasses.replace(nodes, boundary=np.ones(cloud.n, bool))
    mode = damping_mode(scene)
    rc = check_before_calibration(scene, system, stable_time_step(ops, math.inf)[0],
                                  lambda laws, walls: contact_time_limit(scene, system, laws, walls, rigid_type),
                                  max_steps, log)
    laws, wall_laws = laws_from_scene(scene) if laws_of is None else laws_of(scene, system)
    fixed_grain = fixed_grains(scene, system.grain_type)
    providers = []
    if mode == "peridem":  # particle-level dashpots instead of node-pair ones
        beta = laws.table["zeta"].copy()
        laws = LawTable(laws.n_types, {k: dataclasses.replace(law, zeta=0.0) for k, law in laws.laws.items()})
    if mode == "centre":  # the grain-pair dashpots act on grain masses (see ContactModel)
        _, local = np.unique(cloud.grain, return_inverse=True)
        nodes = dataclasses.replace(nodes, mass=np.bincount(local, weights=nodes.mass)[local])
    kinematic = fixed_grain[cloud.grain]  # infinite mass in the pair dashpots, one grain id for the search
    contact = ContactModel(dataclasses.replace(nodes, grain=body_contact_grain(cloud.grain, fixed_grain),
                                               mass=np.where(kinematic, np.inf, nodes.mass)), laws,
                           skin=scene.contact.skin * laws.max_rc, damping="node" if mode == "peridem" else mode)
    if mode == "peridem" and np.any(beta > 0):  # without damping PeriDEM's dashpot force is zero
        providers.append(peridem_dashpots(scene, system, cloud, grain_rho, fixed_grain, beta, laws, contact))
    walls = WallSet(nodes, [AnalyticWall.from_scene(w) for w in scene.walls], wall_laws, len(scene.grains),
                    skin_factor=scene.contact.skin) if scene.walls else None
    ts = choose_pd_time_step(scene, ops, contact_time_limit(scene, system, laws, wall_laws, rigid_type), rc)
    check_run_length(scene, ts.dt, max_steps)
    log(f"dt = {ts.dt:.4g} s ({ts.source}; stability margin limit/dt = {ts.limit / ts.dt:.3g}; PD limit "
        f"{ts.pd:.4g} s, contact limit {ts.contact:.4g} s); {n_bonds} bonds")
    if ts.dt > ts.limit:
        log(f"warning: time.dt is {ts.dt / ts.limit:.3g} x the estimated stable limit (time.force_dt = true)")
    mass = grain_rho[cloud.grain] * cloud.volume
    body_of_type = {t: k for k, t in enumerate(fixed_types(scene))}
    body = np.array([body_of_type.get(int(t), -1) for t in system.grain_type], np.int64)[cloud.grain]
    kinematic_node = fixed_grain[cloud.grain] | held_nodes(scene, system.grain_type[cloud.grain], cloud.x)
    rigid = rigid_nodes(scene, system, rigid_type[system.grain_type])
    rate = np.array([scene.materials[g.material].internal_damping for g in scene.grains])[system.grain_type]
    skip = kinematic_node | (rigid_type[system.grain_type][cloud.grain])
    stepper = CoupledStepper(cloud, mass, ops, contact, walls, scene.loads.gravity, ts.dt, kinematic_node,
                             body, providers, rigid, scene.solver.runaway_factor, scheme=scene.time.scheme,
                             internal=InternalDamping(cloud.grain, mass, rate[cloud.grain], skip))
    velocity = np.array([scene.grains[t].velocity for t in system.grain_type], float).reshape(-1, dim)
    stepper.set_velocity(velocity[cloud.grain])
    vmax = comm.allreduce(float(np.abs(stepper.v).max()) if cloud.n else 0.0, op=MPI.MAX)
    stiff = min(law.Kn for law in laws.laws.values())
    v_admissible = admissible_speed(stiff * float(cloud.volume.max()) ** 2, float(mass.max()),
                                    min(law.Rc for law in laws.laws.values()))
    if vmax > v_admissible:
        log(f"warning: initial speed {vmax:.3g} m/s exceeds what contact stops within Rc/2 "
            f"({v_admissible:.3g} m/s): raise Kn or lower the speed")

    return Model(system, ops, n_bonds, laws, wall_laws, walls, ts, stepper)
