r"""The modal model of ``perifem run``: each grain a rigid body plus the lowest elastic modes of its type.

``[model] kind = "modal"`` (or ``model = "modal"`` on every grain type): the grains are
:class:`perifem.modal.ModalSystem` bodies in their floating frame. The modes are those of each
reference mesh (:func:`perifem.modal.grain_modes`, cached on disk): the PMB bond operator
linearized about the reference (``model.mode_method = "pd"``, with the grain's horizon, the energy
correction and the mesh's segment filter, as the peridynamic run builds its bonds) or P1
elasticity on the same mesh (``"p1"``, with the material's Poisson's ratio, else the bond-based
value). ``model.modes`` (default 8) or ``model.mode_cutoff`` (rad/s) chooses them; each mode is
damped with the ratio ``model.modal_damping``; ``model.mode_mass_scale`` multiplies the modal
masses (slower modes, the same static compliance: a larger step for settling); a material's
``internal_damping`` gamma adds gamma sqrt(mu) / (2 omega_k) to the ratio of each mode
(:func:`modal_damping_ratios`). Zero modes leave the rigid body of
:mod:`perifem.solver.rigid_run` with the same mass, centroid and inertia (those of the mesh).

Contact: the boundary nodes of the :class:`~perifem.solver.build.GrainSystem` cloud, placed on
the deformed grains (x = c + R (X + Phi q)), with the same :class:`ContactModel`, walls and
:class:`~perifem.solver.body_engine.BodyForces` callback as a rigid run; the contact laws come
from the calibration pre-pass of rigid pairs (node damping calibrated to the restitution; the
modes add their own loss on top). The modal forces are the contact forces projected on the modes.

Time step: the modes are stepped by their exact damped propagators between the contact kicks
(:class:`perifem.modal.ModalSystem`), so no mode frequency bounds the step; for every pair of
reference meshes (and every wall and mesh) it is the stable step of the contact springs on the
effective inverse mass of a contact node of each grain, :math:`h^2 n k (1/m_a + 1/m_b) \le 4` with
:math:`1/m = 1/M + |r|^2/I_{min} + \max_{|n|=1}\sum_k (c_k/\mu)(\Phi_{ik}^T n)^2`,
:math:`c_k = 2\tan(\xi_k/2)/\xi_k`, :math:`\xi_k = h\omega_k/\sqrt\mu`
(:func:`perifem.modal.body.contact_inverse_mass`, solved for h by
:func:`perifem.modal.body.contact_step`; :math:`\mu` = ``model.mode_mass_scale``), damped by the
node dashpots' ratio on that effective mass (as
:func:`perifem.contact.timestep.rigid_contact_time_step`: without modes, the rigid grains' step).
The run keeps the modes this step resolves, :math:`\xi_k \le` ``MAX_PHASE`` (1 rad), the slowest
first with the step recomputed for each (:func:`modal_time_step`; the log says when modes are
left out): a ``model.modes`` or ``model.mode_cutoff`` reaching above is cut there. Then the
guards of :mod:`perifem.solver.time_step` (``time.safety_factor``, a given ``time.dt``, the
travel bound, ``time.max_steps``, the weight held).

Not supported yet (refused before any work): modal grains mixed with other models in one scene,
and fixed (kinematic) grain types or meshed walls beside modal grains.

:class:`ModalEngine` is the run loop's :class:`~perifem.solver.engine.Engine`: outputs, summary
keys, checkpoints (:mod:`perifem.solver.checkpoint`) and resume as for every model; XDMF of
every mesh node on the deformed grains. Kinetic energy: rigid plus modal; "elastic": the modal
strain energy plus the contact springs'.
"""
from __future__ import annotations

import functools
import math
from typing import Any, Callable

import numpy as np
from mpi4py import MPI
from scipy.spatial import cKDTree

from perifem.contact import ContactNodes, LawTable
from perifem.contact.timestep import max_partners
from perifem.mesh.assembly import RigidTransform
from perifem.mesh.cells import boundary_mask, lumped_volumes
from perifem.modal import ModalSystem, ModeSet, grain_modes
from perifem.modal.body import MAX_PHASE, contact_inverse_mass, contact_step
from perifem.pd.material import PMB, young_modulus
from perifem.pd.segment import mesh_segment_filter
from perifem.rigid import RigidBody
from perifem.rigid.body import body_from_mesh
from perifem.solver.body_engine import BodyEngine, BodyModel, calibrated_body_step
from perifem.solver.build import GrainSystem, build_grains

__all__ = ["DEFAULT_MODES", "ModalEngine", "build_modal", "modal_damping_ratios", "modal_time_step",
           "reference_modes"]

#: Elastic modes per grain type when the scene gives neither ``model.modes`` nor ``model.mode_cutoff``.
DEFAULT_MODES = 8


def _no_modes(points: np.ndarray, cells: np.ndarray, rho: float, method: str) -> ModeSet:
    """The mode set of a grain kept rigid (``model.modes = 0``)."""
    n, dim = points.shape
    return ModeSet(method, points, lumped_volumes(points, cells), float(rho), np.zeros(0), np.zeros((n * dim, 0)),
                   np.zeros(0), np.zeros((0, 2), np.int64), boundary_mask(cells, n))


def reference_modes(scene: Any, system: GrainSystem) -> list[ModeSet]:
    """The retained modes of each reference mesh of ``system`` (serial; cached on disk).

    Raises
    ------
    ValueError
        Naming ``model.modes``, ``model.mode_cutoff`` or ``model.mode_method`` when the mesh has
        fewer elastic modes, the cut-off is below the lowest mode, or a ``"pd"`` mode set is asked
        of a material that is not PMB.
    """
    ms = scene.model
    k = ms.modes if ms.modes is not None or ms.mode_cutoff is not None else DEFAULT_MODES
    dim = scene.packing.dim
    out = []
    for ref, t in zip(system.references, system.reference_type):
        g = scene.grains[int(t)]
        m = scene.materials[g.material]
        n = len(ref.points)
        if k == 0:
            out.append(_no_modes(ref.points, ref.cells, m.rho, ms.mode_method))
            continue
        most = n * dim - (3 if dim == 2 else 6) - 1
        if k is not None and k > most:
            raise ValueError(f"model.modes = {k} exceeds the {most} elastic modes the mesh of grains[{int(t)}] "
                             f"{g.name!r} gives ({n} nodes); lower model.modes (or refine the mesh)")
        if ms.mode_method == "pd" and m.model != "pmb":
            raise ValueError(f"model.mode_method = 'pd' linearizes bond-based (pmb) materials; materials."
                             f"{g.material}.model = {m.model!r}: set model.mode_method = 'p1'")
        material = PMB(E=young_modulus(m, dim), rho=m.rho, delta=g.horizon, dim=dim, influence=m.influence)
        seg = mesh_segment_filter([ref], [0], [RigidTransform(np.eye(dim), np.zeros(dim))])
        try:
            out.append(grain_modes(ref.points, ref.cells, material, ms.mode_method, k=k, cutoff=ms.mode_cutoff,
                                   nu=m.nu, segment_filter=seg, segment_label="mesh"))
        except ValueError as err:
            key = "model.modes" if k is not None else "model.mode_cutoff"
            raise ValueError(f"{key}: grains[{int(t)}] {g.name!r}: {err}") from None
    return out


def modal_time_step(scene: Any, system: GrainSystem, modes: list[ModeSet], bodies: list[RigidBody], laws: LawTable,
                    wall_laws: dict) -> tuple[float, list[int]]:
    """Stable step (s) of the modal grains on their contact springs (see the module docstring), and
    how many of each reference mesh's modes it resolves.

    The modes are kept from the lowest up, all meshes together, while the contact step with them
    kept (which their compliance lowers) still turns the highest kept one by at most
    ``MAX_PHASE``: from the first that it does not resolve on, they are left out (rigid at the scale
    of the step; a slowest mode faster than the step leaves rigid grains)."""
    info = []
    for r, ref in enumerate(system.references):
        mask = modes[r].boundary
        vmax = float(modes[r].volume[mask].max())
        info.append((int(system.reference_type[r]), ref.points[mask], vmax, modes[r].rho * vmax))

    mu = scene.model.mode_mass_scale

    def limit_with(cut: float) -> tuple[float, list[int]]:
        kept = [int(np.searchsorted(m.omega, cut, side="right")) for m in modes]
        inverse = [functools.partial(contact_inverse_mass, m.lowest(j), b, mass_scale=mu)
                   for m, j, b in zip(modes, kept, bodies)]

        def coupled(n: int, k_pair: float, inv_m: Callable[[float], float], law_zeta: float, node_mass: float) -> float:
            # the node dashpots act on the effective mass with the ratio zeta sqrt(n m_node / m_eff)
            zeta_eff = law_zeta * math.sqrt(n * node_mass * inv_m(0.0))
            return contact_step(n * k_pair, inv_m, zeta_eff)

        limit = math.inf
        for (ta, pa, va, ma), inv_a in zip(info, inverse):
            for (tb, pb, vb, mb), inv_b in zip(info, inverse):
                law = laws.laws.get((min(ta, tb), max(ta, tb)))
                partners = max(max_partners(pa, law.Rc), max_partners(pb, law.Rc))
                limit = min(limit, coupled(partners, law.Kn * va * vb, lambda h, a=inv_a, b=inv_b: a(h) + b(h),
                                           law.zeta, ma * mb / (ma + mb)))
            for (w, t), law in wall_laws.items():
                if t == ta:
                    limit = min(limit, coupled(max_partners(pa, law.Rc), law.Kn * va * va, inv_a, law.zeta, ma))
        return limit, kept

    best = limit_with(0.0)
    for cut in np.unique(np.concatenate([m.omega for m in modes])):  # the slowest first, while resolved
        limit, kept = limit_with(cut)
        if limit * cut > MAX_PHASE * math.sqrt(mu) * (1 + 1e-12):
            break
        best = limit, kept
    return best


def modal_damping_ratios(scene: Any, system: GrainSystem, modes: list[ModeSet]) -> list[np.ndarray]:
    """Damping ratio of every retained mode of each reference mesh: ``model.modal_damping`` plus
    the material's internal damping gamma as gamma sqrt(mu) / (2 omega_k)
    (:mod:`perifem.solver.internal_damping`; mu = ``model.mode_mass_scale``: each mode's amplitude
    decays at gamma / 2, as the peridynamic grain's)."""
    mu = scene.model.mode_mass_scale
    rates = [scene.materials[scene.grains[int(t)].material].internal_damping for t in system.reference_type]
    return [scene.model.modal_damping + gamma * math.sqrt(mu) / (2.0 * m.omega) if gamma > 0 and m.k
            else np.full(m.k, float(scene.model.modal_damping)) for m, gamma in zip(modes, rates)]


class ModalEngine(BodyEngine):
    """The grains of this rank as modal bodies carrying the cloud's boundary nodes: the run loop's
    engine of an all-modal scene (:class:`~perifem.solver.body_engine.BodyEngine`).

    Parameters
    ----------
    scene, system
        The validated all-modal scene and its built grains.
    modes, bodies : list
        The :class:`ModeSet` and the rigid body (mass, centroid, inertia) of each reference mesh.
    dt : float
        Time step (s).
    comm : MPI.Comm
    laws, wall_laws : LawTable, dict
        The contact laws of grain-type pairs and of (wall, type) pairs.

    Attributes
    ----------
    bodies : ModalSystem
        Bodies in the order of ``grain`` (global grain ids owned here, sorted).
    """

    kind = "modal"
    non_finite = "modal grain state"

    def __init__(self, scene: Any, system: GrainSystem, modes: list[ModeSet], bodies: list[RigidBody], dt: float,
                 comm: MPI.Comm, laws: LawTable, wall_laws: dict) -> None:
        super().__init__(scene, system, comm)
        cloud = self.cloud
        refs = system.grain_ref[self.grain]
        position, orientation, velocity = self.initial_poses(scene, np.array([bodies[r].centroid for r in refs]))
        modal = ModalSystem(modes, refs, position, orientation, velocity=velocity,
                            zeta=modal_damping_ratios(scene, system, modes), gravity=scene.loads.gravity, dt=dt,
                            bodies=bodies, mass_scale=scene.model.mode_mass_scale)
        # each cloud node's reference node: the key (local body, reference node) -> cloud index
        body = np.searchsorted(self.grain, cloud.grain)
        ref_xy = np.einsum("nji,nj->ni", self.R[body], cloud.x - self.shift[body])
        ref_node = np.empty(cloud.n, np.int64)
        for r in np.unique(refs):
            on = np.flatnonzero(refs[body] == r)
            dist, ref_node[on] = cKDTree(modes[r].points).query(ref_xy[on])
            if len(on) and dist.max() > 1e-9 * np.ptp(modes[r].points):
                raise ValueError("ModalEngine: the cloud's nodes do not match the reference mesh nodes")
        width = max(len(m.points) for m in modes)
        key = body * width + ref_node
        order = np.argsort(key)

        def cloud_index(b: np.ndarray, node: np.ndarray) -> np.ndarray:
            return order[np.searchsorted(key[order], b * width + node)]

        idx = cloud_index(modal.node_body, modal.node_index)
        if not np.array_equal(np.sort(idx), np.flatnonzero(cloud.boundary)):
            raise ValueError("ModalEngine: the modes' boundary nodes are not the cloud's boundary nodes")
        _, _, g_mesh, n_mesh = modal.mesh_node_state()
        self._mesh_index = cloud_index(g_mesh, n_mesh)
        vol = cloud.volume[idx]
        rho = np.array([scene.materials[g.material].rho for g in scene.grains])[system.node_type[idx]]
        self.attach(scene, modal, ContactNodes(comm, vol, rho * vol, cloud.grain[idx], system.node_type[idx],
                                               cloud.global_index[idx], np.ones(len(idx), bool)),
                    laws, wall_laws)

    @property
    def frame(self) -> Any:
        """The :class:`~perifem.rigid.RigidSystem` of the grains' rigid motion (the bodies' rigid part)."""
        return self.bodies.rigid

    def node_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m) and velocities (m/s) of every owned mesh node on the deformed grains (n, dim)."""
        xm, vm, _, _ = self.bodies.mesh_node_state()
        x, v = np.empty_like(xm), np.empty_like(vm)
        x[self._mesh_index], v[self._mesh_index] = xm, vm
        return x, v

    def internal_energy(self) -> tuple[float, float]:
        """Modal kinetic and strain energy (J) of this rank's grains."""
        return self.bodies.modal_energy()

    def restore_bodies(self, rows: np.ndarray, t: float, steps: int) -> None:
        """Set the bodies' and amplitudes' checkpoint rows (:meth:`ModalSystem.state`), time (s) and
        step count."""
        self.bodies.restore(rows, t, steps)


def build_modal(scene: Any, comm: MPI.Comm = MPI.COMM_WORLD, log: Callable[[str], None] | None = None,
                max_steps: int | None = None) -> BodyModel:
    """Build the modal model of a validated, all-modal scene: grains, modes (rank 0, cached,
    broadcast), calibrated laws, time step (a run above ``time.max_steps`` or a contact too soft for
    the weight is refused before the calibration), bodies and force callback."""
    log = log or (lambda line: None)
    system = build_grains(scene, comm)
    cloud = system.cloud
    result = None
    if comm.rank == 0:
        try:
            result = reference_modes(scene, system)
        except ValueError as err:
            result = err
    result = comm.bcast(result, root=0)
    if isinstance(result, ValueError):
        raise ValueError(str(result))
    modes = result
    rho = [scene.materials[scene.grains[int(t)].material].rho for t in system.reference_type]
    bodies = [body_from_mesh(ref.points, ref.cells, r) for ref, r in zip(system.references, rho)]
    zeta = scene.model.modal_damping
    top = max(float(m.omega.max(initial=0.0)) for m in modes)
    log(f"modal model: {system.n_grains} grains, {cloud.n_global} nodes, "
        + ", ".join(f"{m.k}" for m in modes) + f" {scene.model.mode_method} modes per reference mesh "
        f"(highest {top:.4g} rad/s, modal damping {zeta:g}) on {comm.size} rank(s)")

    kept: list[int] = []

    def limit_of(laws: LawTable, wall_laws: dict) -> float:
        limit, kept[:] = modal_time_step(scene, system, modes, bodies, laws, wall_laws)
        return limit

    # the last evaluation is that of the calibrated laws: ``kept`` holds the modes its step resolves
    laws, wall_laws, ts, v_admissible, _ = calibrated_body_step(
        scene, system, comm, log, max_steps, limit_of, "modal contact (contact springs on the effective mass)",
        " (calibrated on rigid pairs)")
    if kept != [m.k for m in modes]:
        log(f"modes resolved by the contact step (at most {MAX_PHASE:g} rad per step): " + ", ".join(
            f"{j} of {m.k}" for m, j in zip(modes, kept)) + " per reference mesh; the faster ones are left out")
        modes = [m.lowest(j) for m, j in zip(modes, kept)]
    log(f"dt = {ts.dt:.4g} s ({ts.source}; modal contact limit {ts.contact:.4g} s)")
    engine = ModalEngine(scene, system, modes, bodies, ts.dt, comm, laws, wall_laws)
    return BodyModel(system, engine, ts, v_admissible, laws, wall_laws, modes=modes)
