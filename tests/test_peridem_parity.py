"""perifem against PeriDEM on PeriDEM's decks, output time by output time.

With the environment variable ``PERIDEM`` (PeriDEM's executable or build folder) PeriDEM runs the
same deck prefix here; without it the figures recorded from PeriDEM's full runs
(``experiments/results/peridem_parity/peridem_<commit>_<scene>.csv``) are used. The prefixes are
short (the full comparisons are ``experiments/peridem_scenes.py``): twop_circ up to just after
its first bounce, compression_large_set its first 2,500 steps (the first impacts on the floor).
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


def _peridem_rows(deck: Path, steps: int, tmp_path: Path, reduce) -> dict:
    binary = os.environ.get("PERIDEM")
    return pp.peridem_rows(deck, Path(binary) if binary else None, COMMIT, steps, tmp_path, reduce, RESULTS)[0]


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
    for k in ("kinetic", "height", "damage_z", "plate_fy"):
        assert c[k]["max_relative_difference"] < 0.02, (k, c[k])
