# %% [markdown]
# # Two-disk impact: modal grains against full peridynamics, error against the number of modes
#
# Two identical PMB disks (R = 1 mm, mesh size h, horizon 3h, E = 2.67 GPa, rho = 1200 kg/m^2 per
# unit thickness) meet head on at 1 m/s relative speed, 0.2 R off-centre, with the node-pair
# penalty contact of `perifem.contact` (no dashpot, no friction, contact radius 0.95 h). No
# damping anywhere, so the only loss of rebound is the vibration the impact leaves in the grains:
# what a rigid grain cannot have and the modes are there to carry.
#
# Models, each stepped at 0.8 of its own stable step:
#
# - `pd`: the full peridynamic grains (velocity Verlet on all nodes, bonds + contact);
# - `modal-pd k`: rigid body + the k lowest modes of the linearized peridynamic operator of the
#   same node set (`perifem.modal`), k = 4, 8, 16, 32, 64;
# - `modal-p1 k`: the same with P1-elasticity modes of the same mesh (nu = 1/3, the bond-based value);
# - `rigid`: the rigid grains of `perifem.rigid`, the k = 0 limit.
#
# Measured per run: the restitution e = -(relative normal velocity of the centres after) /
# (before); the contact duration (first to last step with an active node pair); the fraction of
# the initial kinetic energy left in vibration after separation (total minus rigid-body kinetic
# energy); steps and wall time (ratios to `pd` measured in this one run; the machine is shared).
# Three contact stiffnesses, fractions 1e-4, 1e-2 and 1 of the materials-derived
# Kn = 18 K/(pi delta^5) (`perifem.contact.law.kn_from_materials`, the same scaling with the mesh
# whatever h): from a long, quasi-static contact to a short one that rings the grains.
#
#     OMP_NUM_THREADS=1 .venv/bin/python experiments/validation/modal_vs_pd.py [--h 1e-4]
#
# writes `experiments/results/modal_vs_pd/h<h>.{json,md}`.


# %%
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from perifem.contact import ContactModel
from perifem.contact.law import ContactNodes, LawTable, PairLaw, kn_from_materials
from perifem.contact.timestep import max_partners, node_contact_time_step, rigid_contact_time_step
from perifem.mesh.grain import mesh_grain
from perifem.mesh.nodes import NodeCloud
from perifem.modal import ModalSystem, grain_modes
from perifem.pd.bonds import find_bonds
from perifem.pd.integrator import silling_askari_time_step
from perifem.pd.material import PMB
from perifem.pd.operator import BondOperator
from perifem.rigid import GrainTemplate, RigidSystem
from perifem.rigid.body import boundary_mask, lumped_volumes

OUT = Path(__file__).parent.parent / "results" / "modal_vs_pd"
RADIUS, SPEED, OFFSET = 1e-3, 1.0, 0.2e-3
KS = (4, 8, 16, 32, 64)
KN_FRACTIONS = (1e-4, 1e-2, 1.0)
SAFETY = 0.8
STEPS_PER_CONTACT = 60


# %% [markdown]
# ## Set-up: one reference disk, placed twice
#
# The disks start with their nearest boundary nodes 1.5 Rc apart (x) and offset by 0.2 R in y;
# grain 1 is the copy of grain 0 turned by pi (the same node set, mirrored).


# %%
def setup(h: float) -> dict:
    ref = mesh_grain("circle", size=RADIUS, h=h)
    mat = PMB(E=2.67e9, rho=1200.0, delta=3 * h, dim=2)
    volume = lumped_volumes(ref.points, ref.cells)
    boundary = boundary_mask(ref.cells, len(ref.points))
    centre = (volume[:, None] * ref.points).sum(axis=0) / volume.sum()
    X = ref.points - centre
    rc = 0.95 * h
    reach = float(X[boundary, 0].max())
    sep = 2 * reach + 1.5 * rc
    pos = np.array([[0.0, 0.0], [sep, OFFSET]])
    return dict(ref=ref, mat=mat, volume=volume, boundary=boundary, X=X, rc=rc, pos=pos,
                vel=np.array([[0.5 * SPEED, 0.0], [-0.5 * SPEED, 0.0]]), angle=np.array([0.0, math.pi]))


def rotate(X: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return X @ np.array([[c, -s], [s, c]]).T


class Recorder:
    """Contact forces of the shared contact model, with the first and last active step."""

    def __init__(self, nodes: ContactNodes, law: PairLaw) -> None:
        self.model = ContactModel(nodes, LawTable.uniform(law))
        self.first = self.last = None
        self.t = 0.0

    def __call__(self, x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
        f = np.zeros_like(x)
        st = self.model.forces(x, v, f)
        if st.n_active:
            self.first = t if self.first is None else self.first
            self.last = t
        return f

    @property
    def separated(self) -> bool:
        """No active pair for as long as the contact lasted (and 10 us): the bounce is over."""
        return self.last is not None and self.t > self.last + max(self.last - self.first, 1e-5)

    @property
    def duration(self) -> float:
        return (self.last - self.first) if self.first is not None else 0.0


def finish(name: str, k: int, rec: Recorder, v_centres: np.ndarray, e_total: float, e_rigid: float,
           e0: float, steps: int, dt: float, wall: float) -> dict:
    e = (v_centres[1, 0] - v_centres[0, 0]) / SPEED  # they approached at -SPEED along x
    return dict(model=name, k=k, restitution=float(e), contact_duration=rec.duration,
                vibration_fraction=float((e_total - e_rigid) / e0), steps=steps, dt=dt, wall=wall)


def contact_partners(s: dict) -> int:
    return max_partners(s["X"][s["boundary"]], s["rc"], surfaces=1)


# %% [markdown]
# ## Full peridynamics
#
# Velocity Verlet of all nodes of both disks: one node cloud, bonds within each grain, the contact
# forces on the boundary nodes added to the bond forces.


# %%
def run_pd(s: dict, law: PairLaw, t_max: float) -> dict:
    mat, X, n1 = s["mat"], s["X"], len(s["X"])
    x = np.vstack([s["pos"][g] + rotate(X, s["angle"][g]) for g in range(2)])
    volume = np.concatenate([s["volume"]] * 2)
    grain = np.repeat([0, 1], n1)
    cloud = NodeCloud(MPI.COMM_SELF, x, volume, grain, 0, 2 * n1, np.concatenate([s["boundary"]] * 2))
    op = BondOperator(cloud, find_bonds(cloud, mat.delta), mat)
    rec = Recorder(ContactNodes.from_cloud(cloud, mat.rho), law)
    vmax = float(volume.max())
    dt = SAFETY * min(silling_askari_time_step(op),
                      node_contact_time_step(law.Kn, vmax, mat.rho, vmax, mat.rho, 0.0, contact_partners(s)))
    m = mat.rho * volume
    y, v = x.copy(), np.repeat(s["vel"], n1, axis=0)

    def accel(y, v, t):
        return (op.forces(y).reshape(-1, 2) + rec(y, v, t)) / m[:, None]

    a = accel(y, v, 0.0)
    e0 = 0.5 * float((m[:, None] * v**2).sum())
    t0, steps = time.perf_counter(), 0
    while not rec.separated and rec.t < t_max:
        v += 0.5 * dt * a
        y += dt * v
        rec.t += dt
        a = accel(y, v, rec.t)
        v += 0.5 * dt * a
        steps += 1
    wall = time.perf_counter() - t0
    M = np.array([m[grain == g].sum() for g in range(2)])
    vc = np.array([(m[grain == g, None] * v[grain == g]).sum(axis=0) / M[g] for g in range(2)])
    # rigid-body energy of each grain: centre translation + rotation about the centre
    e_rigid = 0.0
    for g in range(2):
        sel = grain == g
        r = y[sel] - (m[sel, None] * y[sel]).sum(axis=0) / M[g]
        w = (m[sel] * (r[:, 0] * (v[sel, 1] - vc[g, 1]) - r[:, 1] * (v[sel, 0] - vc[g, 0]))).sum() / \
            (m[sel] * (r**2).sum(axis=1)).sum()
        e_rigid += 0.5 * M[g] * float(vc[g] @ vc[g]) + 0.5 * w**2 * float((m[sel] * (r**2).sum(axis=1)).sum())
    e_total = 0.5 * float((m[:, None] * v**2).sum()) + op.elastic_energy(y)
    return finish("pd", -1, rec, vc, e_total, e_rigid, e0, steps, dt, wall)


# %% [markdown]
# ## Modal and rigid grains
#
# The same contact model on the boundary nodes of the deformed (modal) or rigid grains; the step
# is the smaller of the stable step of the modes and contact springs together
# (`ModalSystem.time_step`: the highest retained mode plus the node springs on the effective mass
# of the truncated grain; for rigid grains `rigid_contact_time_step`) and the estimated contact
# duration of the rigid parts over 60 (the resolution `perifem.contact.calibrate` uses): a stable
# step alone can be longer than the whole contact.


# %%
def run_reduced(s: dict, law: PairLaw, t_max: float, method: str | None, k: int) -> dict:
    mat, ref = s["mat"], s["ref"]
    n_springs = contact_partners(s)
    k_pair = law.Kn * float(s["volume"][s["boundary"]].max()) ** 2
    if method is None:
        template = GrainTemplate.from_mesh(ref.points, ref.cells, mat.rho)
        system = RigidSystem.from_templates([template], [0, 0],
                                            s["pos"], s["angle"], velocity=s["vel"])
        lever = float(np.sqrt((system.r_body**2).sum(axis=1).max()))
        dt = SAFETY * rigid_contact_time_step(k_pair, n_springs, [template.body], lever)
    else:
        modes = grain_modes(ref.points, ref.cells, mat, method, k=k)
        system = ModalSystem([modes], [0, 0], s["pos"], s["angle"], velocity=s["vel"])
        dt = SAFETY * system.time_step(k_pair, n_springs)
    # resolve the contact of the rigid parts: pi sqrt(m_red / (P k)) in STEPS_PER_CONTACT steps
    mass = float(system.mass[0] if method is None else system.rigid.mass[0])
    dt = min(dt, math.pi * math.sqrt(0.5 * mass / (n_springs * k_pair)) / STEPS_PER_CONTACT)
    nodes = ContactNodes(MPI.COMM_SELF, system.node_volume, system.node_mass, system.node_body,
                         np.zeros(len(system.node_body), np.int64), np.arange(len(system.node_body)),
                         np.ones(len(system.node_body), bool))
    rec = Recorder(nodes, law)
    rigid = system if method is None else system.rigid
    system.dt = dt
    system.set_force_fn(rec)
    e0 = rigid.kinetic_energy()
    t0, steps = time.perf_counter(), 0
    while not rec.separated and rec.t < t_max:
        system.step()
        rec.t += dt
        steps += 1
    wall = time.perf_counter() - t0
    e_total = rigid.kinetic_energy() + (0.0 if method is None else sum(system.modal_energy()))
    return finish("rigid" if method is None else f"modal-{method}", k, rec, rigid.v, e_total,
                  rigid.kinetic_energy(), e0, steps, dt, wall)


# %% [markdown]
# ## The scan


# %%
def main() -> None:
    parser = argparse.ArgumentParser(description="two-disk impact: modal grains against full peridynamics")
    parser.add_argument("--h", type=float, default=1e-4, help="mesh size (m)")
    args = parser.parse_args()
    s = setup(args.h)
    t_max = 2e-3
    rows = []
    mat = s["mat"]
    for fraction in KN_FRACTIONS:
        kn = fraction * kn_from_materials(mat.K, mat.K, mat.delta)
        law = PairLaw(Kn=kn, Rc=s["rc"])
        ref = run_pd(s, law, t_max)
        runs = [ref, run_reduced(s, law, t_max, None, 0)]
        runs += [run_reduced(s, law, t_max, method, k) for method in ("pd", "p1") for k in KS]
        for r in runs:
            r.update(Kn=kn, Kn_fraction=fraction, e_error=r["restitution"] - ref["restitution"],
                     duration_error=r["contact_duration"] / ref["contact_duration"] - 1.0,
                     wall_ratio=r["wall"] / ref["wall"])
            print(json.dumps(r))
        rows += runs
    OUT.mkdir(parents=True, exist_ok=True)
    stem = f"h{args.h:g}"
    (OUT / f"{stem}.json").write_text(json.dumps(dict(h=args.h, nodes=len(s["X"]), rows=rows), indent=2))
    lines = [f"Two disks, {len(s['X'])} nodes each (h = {args.h:g} m), 1 m/s, no damping.", "",
             "| Kn / Kn_mat | model | k | e | e - e_pd | contact (us) | rel. error | vibration / E0 | dt (ns) | steps "
             "| wall / pd |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['Kn_fraction']:g} | {r['model']} | {r['k'] if r['k'] >= 0 else ''} | {r['restitution']:.4f} | "
              f"{r['e_error']:+.4f} | {1e6 * r['contact_duration']:.2f} | {r['duration_error']:+.3f} | "
              f"{r['vibration_fraction']:.4f} | {1e9 * r['dt']:.2f} | {r['steps']} | {r['wall_ratio']:.3f} |"
              for r in rows]
    (OUT / f"{stem}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
