"""Between two rebuilds of the contact candidate lists a rigid step places and sums only the nodes
of those candidates (:meth:`perifem.solver.body_engine.BodyForces.nodes_needed`): the bound on the
nodes' motion holds, and the trajectory is the one of a step that places every node, bit for bit,
serially and on two ranks."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import VALIDATION, build_scene, scene_data, write_placement
from mpi4py import MPI

from perifem.rigid import RigidBody, RigidSystem
from perifem.solver.body_engine import BodyForces
from perifem.solver.rigid_run import build_rigid

pytest.importorskip("numba")


def _bodies(dim: int, rng: np.random.Generator, nb: int = 9, per: int = 13) -> RigidSystem:
    if dim == 2:
        bodies = [RigidBody(1.0, rng.normal(size=2) * 0.01, 0.2) for _ in range(nb)]
        orientation = rng.uniform(-3, 3, nb)
    else:
        bodies = [RigidBody(1.0, rng.normal(size=3) * 0.01, np.diag(rng.uniform(0.1, 0.3, 3))) for _ in range(nb)]
        q = rng.normal(size=(nb, 4))
        orientation = q / np.linalg.norm(q, axis=1, keepdims=True)
    node_body = np.repeat(np.arange(nb), per)
    node_ref = rng.normal(size=(nb * per, dim)) * 0.3
    return RigidSystem(bodies, node_body, node_ref, rng.normal(size=(nb, dim)), orientation)


@pytest.mark.parametrize("dim", [2, 3])
def test_moved_since_bounds_every_node_and_is_exact_for_a_shift(dim):
    """Random moves (turns up to a full one): every node's displacement is at most the bound, and
    the farthest node of a body turned by phi moves by exactly 2 sin(phi/2) r_max."""
    rng = np.random.default_rng(dim)
    s = _bodies(dim, rng)
    for trial in range(50):
        pose, x0 = s.pose(), s.node_state()[0]
        s.x[:] += rng.normal(size=s.x.shape) * 0.1 * rng.random()
        if dim == 2:
            s.theta[:] += rng.uniform(-1, 1, len(s.theta)) * math.pi * rng.random()
        else:
            turn = rng.normal(size=(len(s.q), 3)) * rng.random()
            s.pi[:] = turn * s.inertia
            s.drift(1.0)
        moved = np.linalg.norm(s.node_state()[0] - x0, axis=1).max()
        assert moved <= s.moved_since(pose) * (1 + 1e-12)
    pose, x0 = s.pose(), s.node_state()[0]
    s.x[:] += [0.3] + [0.0] * (dim - 1)
    assert s.moved_since(pose) == pytest.approx(0.3, rel=1e-12)
    pose = s.pose()
    if dim == 2:
        s.theta[:] += 0.7
    else:
        s.pi[:] = 0.0
        s.pi[:, 2] = 0.7 * s.inertia[:, 2]  # a turn of 0.7 rad about each body's third axis
        s.drift(1.0)
    far = np.linalg.norm(s.r_body, axis=1) if dim == 2 else np.linalg.norm(s.r_body[:, :2], axis=1)
    assert s.moved_since(pose) >= 2 * math.sin(0.35) * far.max() * (1 - 1e-12)
    if dim == 2:
        assert s.moved_since(pose) == pytest.approx(2 * math.sin(0.35) * s.r_max.max(), rel=1e-12)


def _pile(tmp: Path):
    """Three disks of the resting-grain scene, two on the floor and one dropped on top (it lands near
    step 3000), in a box, with a thin Verlet skin (the lists are rebuilt often)."""
    top = 0.00119 + math.sqrt(2.2**2 - 1.1**2) * 1e-3
    write_placement(tmp / "pile.csv", [[-1.1e-3, 0.00119, 0.3], [1.1e-3, 0.00119, 0.0], [0.0, top, 0.1]])
    changes = {"grains.0.placement": str(tmp / "pile.csv"), "packing.container": [-0.004, 0.0, 0.004, 0.006],
               "contact.skin": 0.1, "output.xdmf": False, "output.png": False}
    return build_scene(scene_data(VALIDATION / "resting_grain.toml", changes), base_dir=VALIDATION)


def _run(scene, comm, steps: int, plan: bool, inner: bool, monkeypatch) -> tuple[np.ndarray, int, int, int]:
    """Every body state after ``steps`` steps (by global grain id, on every rank), the steps whose
    evaluation placed only some nodes, the Verlet-list builds and the inner lists taken."""
    import perifem.solver.body_engine as body_engine

    if not inner:
        monkeypatch.setattr(body_engine, "INNER_SKIN", 0.0)
    placed = []
    if plan:
        def counted(self, system):
            live = original(self, system)
            placed.append(len(system.node_body) if live is None else len(live))
            return live

        original = BodyForces.nodes_needed
        monkeypatch.setattr(BodyForces, "nodes_needed", counted)
    else:
        monkeypatch.setattr(BodyForces, "nodes_needed", None)
    engine = build_rigid(scene, comm).engine
    for _ in range(steps):
        engine.step()
    monkeypatch.undo()
    partial = int(np.sum(np.array(placed) < len(engine.bodies.node_body)))
    rows = np.zeros((engine.n_grains, engine.bodies.state().shape[1]))
    rows[engine.grain] = engine.bodies.state()
    contact = engine.forces.contact
    return comm.allreduce(rows, op=MPI.SUM), comm.allreduce(partial, op=MPI.SUM), contact.builds, contact.inner_builds


@pytest.mark.mpi
def test_a_step_over_the_candidates_nodes_is_the_full_step_bit_for_bit(tmp_path_factory, monkeypatch):
    """The dropped disk lands, bounces and rolls; with the plan most evaluations place only the
    candidates' nodes, and the body states equal, bit for bit, those of every node placed, with
    and without the inner contact list (on two ranks: one grain each, the halo's nodes among the
    placed ones)."""
    comm = MPI.COMM_WORLD
    tmp = Path(comm.bcast(str(tmp_path_factory.mktemp("plan")) if comm.rank == 0 else None)) / f"r{comm.rank}"
    tmp.mkdir()
    scene = _pile(tmp)
    planned, partial, builds, inner = _run(scene, comm, 4000, True, True, monkeypatch)
    measured, none, _, inner_measured = _run(scene, comm, 4000, False, True, monkeypatch)
    plain, _, _, no_inner = _run(scene, comm, 4000, False, False, monkeypatch)
    assert none == 0 and partial > 3000 and builds > 5 and inner > 2 * builds and inner_measured > 2 * builds
    assert no_inner == 0
    assert np.abs(planned[2, 4]) > 0.05  # the top disk is moving: (vx, vy) of body 2
    assert np.array_equal(planned, plain) and np.array_equal(measured, plain)
