"""Every knob from outside: ``-o key.path=value`` typed by the schema before validation, the
``[solver]`` table, and the ``PERIFEM_*`` variables as defaults with one value convention."""
import json
from pathlib import Path

import numpy as np
import pytest

from perifem import compiled
from perifem.cli import main
from perifem.scene.load import SceneError, load_scene

VALIDATION = Path(__file__).parents[1] / "experiments" / "validation"
COLLISION = VALIDATION / "two_grain_collision.toml"


def test_overrides_are_typed_by_the_schema():
    s = load_scene(COLLISION, ["time.dt=1e-7", "time.max_steps=1e8", "grains[0].velocity=[1, 0]",
                               "materials.stiff.K=3e9", "output.dir=results/a b",
                               "time.steps=", "time.t_end=2e-4", "solver.kernel=numpy"])
    assert s.time.dt == 1e-7 and s.time.max_steps == 100_000_000 and isinstance(s.time.max_steps, int)
    assert s.grains[0].velocity == (1.0, 0.0) and s.grains[1].velocity == (-0.5, 0.0)
    assert s.materials["stiff"].K == 3e9 and s.output.dir == "results/a b"
    assert s.time.steps is None and s.time.t_end == 2e-4 and s.solver.kernel == "numpy"
    assert s.overrides[0] == "time.dt=1e-7" and load_scene(COLLISION).overrides == ()


@pytest.mark.parametrize("override, message", [
    ("time.dtt=1", "-o 'time.dtt=1': unknown key 'time.dtt' (did you mean 'time.dt'? valid: adaptive, adaptive_safety, dt, force_dt, "),
    ("grains[2].size=1", "-o 'grains[2].size=1': give an index grains[i] below 2 (the scene has 2 [[grains]]"),
    ("time=1", "-o 'time=1': time is a section: give one of its keys (adaptive, adaptive_safety, dt, force_dt,"),
    ("time.dt", "-o 'time.dt': expected key.path=value"),
    ("time.dt=fast", "time.dt = 'fast' has the wrong type: expected a number (s)"),
    ("time.steps=0", "time.steps = 0"),
    ("solver.kernel=numbaa", "solver.kernel = 'numbaa' is not one of \"auto\" | \"numba\" | \"numpy\""),
    ("time.t_end=1", "time.t_end and time.steps are mutually exclusive"),
])
def test_bad_overrides_name_the_key_path(override, message):
    with pytest.raises(SceneError) as info:
        load_scene(COLLISION, [override])
    assert message in str(info.value)


def test_run_with_overrides_and_solver_kernels(tmp_path):
    """The numpy and numba loops give one trajectory bit for bit; the summary records the overrides."""
    finals = []
    for kernel in ("numpy", "numba"):
        out = tmp_path / kernel
        assert main(["run", str(COLLISION), "--out", str(out), "--quiet", "-o", "time.steps=300",
                     "-o", f"solver.kernel={kernel}", "-o", "output.xdmf=false"]) == 0
        s = json.loads((out / "summary.json").read_text())
        assert s["steps"] == 300 and s["provenance"]["overrides"] == ["time.steps=300", f"solver.kernel={kernel}",
                                                                       "output.xdmf=false"]
        finals.append(np.array(s["grain_velocity_final"]))
    assert finals[0][0, 0] < 0  # the collision is over
    assert np.array_equal(finals[0], finals[1])
    assert compiled.kernel_choice("PERIFEM_STEP_KERNEL") == "numba"  # the last run's [solver] kernel
    compiled.configure()


def test_solver_limits_grain_history_and_runaway(tmp_path):
    out = tmp_path / "few"
    assert main(["run", str(VALIDATION / "pd_two_disks.toml"), "--out", str(out), "--quiet", "--max-steps", "20",
                 "-o", "solver.grain_history_limit=1"]) == 0
    assert not (out / "grains.csv").exists()
    assert main(["run", str(VALIDATION / "pd_two_disks.toml"), "--out", str(tmp_path / "all"), "--quiet",
                 "--max-steps", "20"]) == 0
    assert (tmp_path / "all" / "grains.csv").exists()
    # the disks move 0.5 m/s x 14 ns = 7 nm in the first step; the grains span ~4 mm: 1e-6 of it is a runaway
    with pytest.raises(FloatingPointError, match=r"non-finite or runaway positions at step 1 "):
        main(["run", str(VALIDATION / "pd_two_disks.toml"), "--out", str(tmp_path / "run"), "--quiet",
              "--max-steps", "200", "-o", "solver.runaway_factor=1e-6"])
    assert main(["run", str(VALIDATION / "pd_two_disks.toml"), "--out", str(tmp_path / "run"), "--quiet",
                 "--max-steps", "2", "-o", "solver.runaway_factor=1e-5"]) == 0


def test_environment_sets_defaults_only(monkeypatch):
    monkeypatch.setenv("PERIFEM_STEP_KERNEL", "numpy")
    monkeypatch.setenv("PERIFEM_PD_FUSED", "false")
    compiled.configure()
    assert compiled.kernel_choice("PERIFEM_STEP_KERNEL") == "numpy" and not compiled.pd_fused()
    compiled.configure(kernel="numba", pd_fused=True)  # a scene's [solver] wins
    assert compiled.kernel_choice("PERIFEM_STEP_KERNEL") == "numba" and compiled.pd_fused()
    compiled.configure()
    monkeypatch.setenv("PERIFEM_PD_FUSED", "0")  # one convention: true | false
    with pytest.raises(ValueError, match="PERIFEM_PD_FUSED = '0' is not 'true' or 'false'"):
        compiled.pd_fused()
    monkeypatch.setenv("PERIFEM_STEP_KERNEL", "fast")
    with pytest.raises(ValueError, match="PERIFEM_STEP_KERNEL = 'fast' is not one of auto, numba, numpy"):
        compiled.kernel_choice("PERIFEM_STEP_KERNEL")
