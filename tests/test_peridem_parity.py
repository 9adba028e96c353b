"""perifem against PeriDEM on PeriDEM's decks, output time by output time.

With the environment variable ``PERIDEM`` (PeriDEM's executable or build folder) PeriDEM runs the
same deck prefix here; without it the figures recorded from PeriDEM's full runs
(``experiments/results/peridem_parity/peridem_<commit>_<scene>.csv``) are used. The prefixes are
short (the full comparisons are ``experiments/peridem_scenes.py``): twop_circ up to just after
its first bounce, compression_large_set its first 1,000 steps.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from peer_decks import require_deck

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))
import peridem_scenes as ps  # noqa: E402

TWOP_STEPS = 18000  # the first impact is at about 4.2 ms (14,000 steps), the rebound done by 4.5 ms
COMPRESSION_STEPS = 1000


def _peridem_rows(name: str, steps: int, tmp_path: Path, reduce) -> dict:
    binary = os.environ.get("PERIDEM")
    return ps.peridem_rows(name, Path(binary) if binary else None, ps.COMMIT, steps, tmp_path, reduce)[0]


@pytest.mark.slow
def test_twop_first_bounce_and_trajectory_match_peridem(tmp_path, monkeypatch):
    monkeypatch.setenv("PERIFEM_PERIDEM_DECKS", str(require_deck("twop_circ").parent))
    conv = ps.convert("twop_circ", tmp_path)
    states, _, _ = ps.perifem_states(conv, ps.PLAN["twop_circ"][0], TWOP_STEPS)
    p = ps.twop_rows(states)
    q = _peridem_rows("twop_circ", TWOP_STEPS, tmp_path, ps.twop_rows)
    np.testing.assert_allclose(p["time"], q["time"][:len(p["time"])], rtol=0, atol=1e-12)
    c = ps.compare_twop(p, q)
    assert len(c["bounces"]["peridem"]) == 1 and len(c["bounces"]["perifem"]) == 1
    assert c["restitution_first"]["relative_difference"] < 0.02, c["restitution_first"]
    assert c["height_max_difference_mm"] < 0.05
    assert c["drift_mm"]["perifem"] < 0.01


@pytest.mark.slow
def test_compression_prefix_matches_peridem(tmp_path, monkeypatch):
    monkeypatch.setenv("PERIFEM_PERIDEM_DECKS", str(require_deck("compression_large_set").parent))
    conv = ps.convert("compression_large_set", tmp_path)
    states, _, _ = ps.perifem_states(conv, ps.PLAN["compression_large_set"][0], COMPRESSION_STEPS)
    p = ps.compression_rows(conv, states)
    q = _peridem_rows("compression_large_set", COMPRESSION_STEPS, tmp_path, lambda s: ps.compression_rows(conv, s))
    c = ps.compare_compression(p, q)
    assert c["outputs"] == COMPRESSION_STEPS // ps.PLAN["compression_large_set"][0] + 1
    for k in ("kinetic", "height", "damage_z", "plate_fy"):
        assert c[k]["max_relative_difference"] < 0.02, (k, c[k])
