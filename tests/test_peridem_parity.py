"""perifem against PeriDEM on PeriDEM's decks, output time by output time.

With the environment variable ``PERIDEM`` (PeriDEM's executable or build folder) PeriDEM runs the
same deck prefix here; without it the figures recorded from PeriDEM's full runs
(``experiments/results/peridem_parity/peridem_<commit>_<scene>.csv``) are used. The prefixes are
short (the full comparisons are ``experiments/peridem_scenes.py``): twop_circ up to just after
its first bounce, compression_large_set its first 2,500 steps (the first impacts on the floor).
twop_circ_3D (stored in ``experiments/scenes/peridem``, so it needs no deck beside the repository)
runs the recorded 20,000 steps: the fall, the first bounce and the flight after it.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from peer_decks import require_deck
from perifem.studies import peridem_parity as pp

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results" / "peridem_parity"
COMMIT = "0c16b1e"  # PeriDEM commit of the recorded figures
TWOP_STEPS = 18000  # the first impact is at about 4.2 ms (14,000 steps), the rebound done by 4.5 ms


def _peridem_rows(deck: Path, steps: int, tmp_path: Path, reduce, plan: str | None = None) -> dict:
    binary = os.environ.get("PERIDEM")
    return pp.peridem_rows(plan or deck.name, deck, Path(binary) if binary else None, COMMIT, steps, tmp_path, reduce,
                           RESULTS)[0]


def _compression(tmp_path: Path, steps: int) -> dict:
    deck = require_deck("compression_large_set")
    conv = pp.convert(deck, tmp_path)
    states, _, _ = pp.perifem_states(conv, pp.PLAN["compression_large_set"].every, steps)
    p = pp.compression_rows(conv, states)
    q = _peridem_rows(deck, steps, tmp_path, lambda s: pp.compression_rows(conv, s))
    c = pp.compare_compression(p, q)
    assert c["outputs"] == steps // pp.PLAN["compression_large_set"].every + 1
    return c


def test_recorded_compression_run_is_complete():
    """The recorded PeriDEM run covers all 10,000 steps at every output interval."""
    rows = pp.read_csv(pp.recorded_csv(RESULTS, "compression_large_set", COMMIT))
    plan = pp.PLAN["compression_large_set"]
    np.testing.assert_allclose(rows["time"], np.arange(plan.steps // plan.every + 1) * plan.every * plan.dt,
                               rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_compression_free_fall_is_peridem_step_for_step(tmp_path):
    """Before the first impact (step 500) the grains' kinetic energy and the packing height are
    PeriDEM's to rounding (its positions are written in single precision, 2e-9 m here): the same
    time scheme (velocity Verlet's positions lag by dt/2 v = 1.6e-8 m)."""
    deck = require_deck("compression_large_set")
    conv = pp.convert(deck, tmp_path)
    states, _, _ = pp.perifem_states(conv, 500, 500)
    p = pp.compression_rows(conv, states)
    q = _peridem_rows(deck, 500, tmp_path, lambda s: pp.compression_rows(conv, s))
    np.testing.assert_allclose(p["kinetic"][1], q["kinetic"][1], rtol=1e-9)
    np.testing.assert_allclose(p["height"][1], q["height"][1], rtol=0, atol=5e-9)


@pytest.mark.slow
def test_twop_first_bounce_and_trajectory_match_peridem(tmp_path):
    deck = require_deck("twop_circ")
    conv = pp.convert(deck, tmp_path)
    states, _, _ = pp.perifem_states(conv, pp.PLAN["twop_circ"].every, TWOP_STEPS)
    p = pp.twop_rows(states)
    q = _peridem_rows(deck, TWOP_STEPS, tmp_path, pp.twop_rows)
    np.testing.assert_allclose(p["time"], q["time"][:len(p["time"])], rtol=0, atol=1e-12)
    c = pp.compare_twop(p, q)
    assert len(c["bounces"]["peridem"]) == 1 and len(c["bounces"]["perifem"]) == 1
    assert c["restitution_first"]["relative_difference"] < 0.02, c["restitution_first"]
    assert c["height_max_difference_mm"] < 0.05
    assert c["drift_mm"]["perifem"] < 0.01


@pytest.mark.slow
def test_compression_first_impacts_match_peridem(tmp_path):
    c = _compression(tmp_path, 2500)
    for k in pp.COMPRESSION_KEYS:
        assert c[k]["max_relative_difference"] < 0.02, (k, c[k])


# --- twop_circ_3D: PeriDEM's 3D deck stored with perifem (meshes made again from its .geo files) ---
DECK_3D = ROOT / "experiments" / "scenes" / "peridem" / "twop_circ_3D"
FALL_3D = 1000  # free fall: the first contact is at about 4.26 ms (14,200 steps)


def test_recorded_twop3d_run_is_complete():
    """The recorded PeriDEM run covers the planned 20,000 steps at every output interval."""
    rows = pp.read_csv(pp.recorded_csv(RESULTS, "twop_circ_3D", COMMIT))
    plan = pp.PLAN["twop_circ_3D"]
    np.testing.assert_allclose(rows["time"], np.arange(plan.steps // plan.every + 1) * plan.every * plan.dt,
                               rtol=1e-9, atol=1e-12)
    assert set(rows) == {"time", "x", "y", "z", "vy", "y_max"}


def test_recorded_twop3d_full_run_is_complete_and_agrees_with_the_prefix():
    """The recorded full-length PeriDEM run (200,000 steps, output every 1000) covers every output
    and, where it overlaps the recorded 20,000-step prefix (output every 100), is that run's figures
    to the digits written (the same deterministic PeriDEM run, whatever its restarts)."""
    full = pp.read_csv(pp.recorded_csv(RESULTS, "twop_circ_3D_full", COMMIT))
    plan = pp.PLAN["twop_circ_3D_full"]
    np.testing.assert_allclose(full["time"], np.arange(plan.steps // plan.every + 1) * plan.every * plan.dt,
                               rtol=1e-9, atol=1e-12)
    prefix = pp.read_csv(pp.recorded_csv(RESULTS, "twop_circ_3D", COMMIT))
    ratio = plan.every // pp.PLAN["twop_circ_3D"].every
    for k in prefix:
        np.testing.assert_allclose(full[k][:len(prefix[k][::ratio])], prefix[k][::ratio], rtol=1e-12, atol=0, err_msg=k)


def test_outputs_of_a_run_and_its_restart_read_as_one_run(monkeypatch, tmp_path):
    """PeriDEM's output folders of a run and its restart read as one run: a restart's repeated first
    output counted once, and outputs that are not the plan's (a gap, another interval) refused."""
    plan = pp.PLAN["twop_circ_3D_full"]
    dt = plan.every * plan.dt
    folders = {"run": np.arange(0, 123) * dt, "restart": np.arange(122, 201) * dt}

    def fake_states(folder, dim):
        one = np.zeros((1, dim))
        return [pp.NodeState(t, one, one, one, np.ones(1), np.zeros(1, np.int64)) for t in folders[Path(folder).name]]

    monkeypatch.setattr(pp, "peridem_states", fake_states)
    states = pp._outside_states([tmp_path / "run", tmp_path / "restart"], 3, plan, plan.steps)
    np.testing.assert_allclose([s.time for s in states], np.arange(201) * dt, rtol=1e-12)
    folders["restart"] = np.arange(124, 201) * dt  # output 123 missing
    with pytest.raises(ValueError, match="expected 201, every 1000 steps"):
        pp._outside_states([tmp_path / "run", tmp_path / "restart"], 3, plan, plan.steps)


def test_twop3d_free_fall_is_peridem_step_for_step(tmp_path):
    """Before contact the falling sphere is PeriDEM's to rounding: its centre height within 1e-10 m
    (PeriDEM writes positions in single precision, 2e-10 m at y = 3.6 mm per node), its velocity
    within 1e-13 m/s (written in double precision), from the first output after the start
    (PeriDEM writes step 0 before it applies the initial velocity)."""
    conv = pp.convert(DECK_3D, tmp_path)
    states, _, _ = pp.perifem_states(conv, pp.PLAN["twop_circ_3D"].every, FALL_3D)
    p = pp.twop_rows(states)
    q = _peridem_rows(DECK_3D, FALL_3D, tmp_path, pp.twop_rows)
    assert len(p["time"]) == len(q["time"]) == FALL_3D // 100 + 1
    np.testing.assert_allclose(p["y"][1:], q["y"][1:], rtol=0, atol=1e-10)
    np.testing.assert_allclose(p["vy"][1:], q["vy"][1:], rtol=0, atol=1e-13)
    assert p["vy"][-1] == pytest.approx(-8.944272e-02 - 10.0 * FALL_3D * 3e-7, rel=1e-12)  # v0 + g t


@pytest.mark.slow
def test_twop3d_first_bounce_matches_peridem(tmp_path):
    """The fall, the first bounce and the flight after it (20,000 steps): the targets of twop_circ
    (restitution within 2 %, centre height within 0.05 mm at every output, sideways (x, z) position
    within 0.01 mm of PeriDEM's) hold, and far tighter: restitution within 1e-6, centre height and
    sideways position within 1e-9 m at every output (measured: 3.4e-9, 1.1e-11 m, 2.8e-12 m)."""
    steps = pp.PLAN["twop_circ_3D"].steps
    conv = pp.convert(DECK_3D, tmp_path)
    states, _, _ = pp.perifem_states(conv, pp.PLAN["twop_circ_3D"].every, steps)
    p = pp.twop_rows(states)
    q = _peridem_rows(DECK_3D, steps, tmp_path, pp.twop_rows)
    c = pp.compare_twop(p, q)
    assert c["outputs"] == steps // 100 + 1
    assert len(c["bounces"]["peridem"]) == 1 and len(c["bounces"]["perifem"]) == 1
    assert all(pp.twop_targets(c, full=False).values()), c
    assert c["restitution_first"]["relative_difference"] < 1e-6, c["restitution_first"]
    assert c["height_max_difference_mm"] < 1e-6 and c["drift_max_difference_mm"] < 1e-6


# --- sphere_wall_impact: PeriDEM's other 3D deck, a stiff sphere on a soft beam held in two boxes ---
DECK_IMPACT = ROOT / "experiments" / "scenes" / "peridem" / "sphere_wall_impact"
IMPACT_STEPS = 20000  # contact from about 50 us (6,250 steps); from 148 us (18,500 steps) nodes inside
# the beam come within the contact radius of sphere nodes: 20,000 steps = 160 us


def test_recorded_impact_run_is_complete():
    """The recorded PeriDEM run covers the planned steps at every output interval."""
    rows = pp.read_csv(pp.recorded_csv(RESULTS, "sphere_wall_impact", COMMIT))
    plan = pp.PLAN["sphere_wall_impact"]
    np.testing.assert_allclose(rows["time"], np.arange(plan.steps // plan.every + 1) * plan.every * plan.dt,
                               rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_impact_on_the_held_beam_matches_peridem(tmp_path):
    """The approach and the first 110 us of the impact: sphere centre height, sideways position and
    the beam's lowest node (its dent and sag) within the targets (0.05, 0.01, 0.01 mm) and far
    tighter, within 1e-8 m of PeriDEM's at every output (its positions are written in single
    precision); the sphere's centre and sideways position within 1e-10 m also after 148 us, when
    interior beam nodes come into contact (surface-node contact parts from PeriDEM there by 2e-8 m:
    the scene's ``contact.surface = "all_nodes"`` is PeriDEM's all-node contact search)."""
    conv = pp.convert(DECK_IMPACT, tmp_path)
    states, _, _ = pp.perifem_states(conv, pp.PLAN["sphere_wall_impact"].every, IMPACT_STEPS)
    p = pp.impact_rows(states)
    q = _peridem_rows(DECK_IMPACT, IMPACT_STEPS, tmp_path, pp.impact_rows)
    c = pp.compare_impact(p, q)
    assert c["outputs"] == IMPACT_STEPS // 500 + 1
    assert all(pp.impact_targets(c).values()), c
    assert p["vy"][-1] > p["vy"][12] + 0.01  # the beam has slowed the sphere by then
    for k in ("height_max_difference_mm", "drift_max_difference_mm", "beam_y_min_max_difference_mm",
              "beam_y_max_difference_mm"):
        assert c[k] < 1e-5, (k, c[k])
    assert c["height_max_difference_mm"] < 1e-7 and c["drift_max_difference_mm"] < 1e-7, c
