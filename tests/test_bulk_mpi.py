"""``mpirun -n 2`` agrees with serial on the settled bulk measures, within the seed-to-seed spread;
every settled pile is static and the box carries its weight within 2%. Rigid crosses (the model the paper's settling scene runs with here, PD being ~100x
dearer to settle): rounding differs between rank counts (contact forces are summed in another
order), and a settling pile amplifies it, so the two runs of one seed are as close as the
physics allows, not bit-equal. Under plain pytest (one rank) the "parallel" run is serial and
must repeat seed 1 exactly.
"""
from pathlib import Path

import numpy as np
import pytest
from conftest import build_scene, set_keys
from mpi4py import MPI

from perifem.solver.run import run_scene

SCENE = {
    "packing": {"dim": 2, "container": [0.0, 0.0, 9.5e-3, 12.0e-3], "method": "lattice", "seed": 1},
    "model": {"kind": "rigid"},
    "materials": {"stiff": {"rho": 1200.0, "K": 2.0e9}},
    "grains": [{"name": "cross", "family": "cross", "params": {"hook": 0.75, "arm": 1.0, "width": 0.25},
                "size": 1.0e-3, "mesh_size": 2.5e-4, "material": "stiff", "count": 6}],
    "walls": [{"kind": "box", "name": "box"}],
    "loads": {"gravity": [0.0, -5000.0]},
    "time": {"t_end": 0.02},
    "contact": {"restitution": 0.5, "friction": 0.5},
    "stop": {"settle_tolerance": 1.0e-8, "settle_window": 2.0e-4},
    "output": {"every": 500, "xdmf": False, "png": False},
}


def _grain_mass(scene) -> float:
    from perifem.rigid.body import body_from_mesh
    from perifem.solver.build import reference_mesh

    ref = reference_mesh(scene.grains[0])
    return body_from_mesh(ref.points, ref.cells, scene.materials[scene.grains[0].material].rho).mass


MEASURES = ("height_max", "height_p95", "height_change", "packing_fraction", "coordination_number")


def _run(folder: Path, seed: int, comm: MPI.Comm) -> dict:
    return run_scene(build_scene(set_keys(SCENE, {"packing.seed": seed})), folder / "out", quiet=True, comm=comm)


@pytest.mark.slow
@pytest.mark.mpi
def test_two_ranks_agree_with_serial_within_the_seed_spread(tmp_path_factory):
    comm = MPI.COMM_WORLD
    base = Path(comm.bcast(str(tmp_path_factory.mktemp("bulk_mpi")) if comm.rank == 0 else None))
    par = _run(base / "parallel", 1, comm)
    serial = [_run(base / f"serial_{seed}_rank{comm.rank}", seed, MPI.COMM_SELF) for seed in (1, 2, 3)]
    assert par["provenance"]["ranks"] == comm.size
    assert par["settled"] and all(s["settled"] for s in serial)
    weight = 6 * _grain_mass(build_scene(SCENE)) * 5000.0
    for s in [par, *serial]:  # a settled pile is static and the box carries its weight
        assert s["max_grain_rigid_energy_final"] < 1.0e-8
        fx, fy = np.sum(s["wall_reactions"], axis=0)
        # the averages over the last output interval: vertical within 0.2% of the weight, horizontal
        # still carrying the residual rocking of a pile settled to 1e-8 J per grain (window to
        # window up to 2.5% of the weight over seeds 1-3)
        assert -fy == pytest.approx(weight, rel=0.02) and abs(fx) < 0.05 * weight
    for key in MEASURES:
        values = np.array([s[key] for s in serial])
        spread = values.max() - values.min()
        assert spread > 0, key  # the seeds do differ
        if comm.size == 1:
            assert par[key] == serial[0][key], key
        else:
            assert abs(par[key] - serial[0][key]) <= spread, (key, par[key], values)


@pytest.mark.mpi
def test_a_packing_that_does_not_fit_fails_on_every_rank(tmp_path_factory):
    """Rank 0 packs the grains; its error reaches every rank (no rank left waiting), before any step."""
    comm = MPI.COMM_WORLD
    base = Path(comm.bcast(str(tmp_path_factory.mktemp("bulk_mpi_bad")) if comm.rank == 0 else None))
    with pytest.raises(ValueError, match="count = 60 exceeds"):
        run_scene(build_scene(set_keys(SCENE, {"grains.0.count": 60})), base / "out", quiet=True, comm=comm)
    assert not (base / "out" / "energy.csv").exists()
