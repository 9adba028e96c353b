"""Where the tests find PeriDEM's example decks, and what they do when the decks are missing.

The decks live beside the repository (``<repo>/../shared/peer-scenes/peridem``) or wherever the
environment variable ``PERIFEM_PERIDEM_DECKS`` points. Without them a test is skipped, except
under ``CI=true``, where a missing deck fails the test: CI must never pass by skipping.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = "PERIFEM_PERIDEM_DECKS"


def decks_dir() -> Path:
    """The folder of PeriDEM's decks (it may not exist)."""
    env = os.environ.get(ENV)
    return Path(env) if env else ROOT.parent / "shared" / "peer-scenes" / "peridem"


def require_deck(name: str = "") -> Path:
    """The deck folder ``name`` (or the decks folder), or skip, or fail under ``CI=true``."""
    path = decks_dir() / name
    if not path.is_dir():
        message = f"PeriDEM deck {path} not found (set {ENV} to the folder of PeriDEM's decks)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message)
        pytest.skip(message)
    return path
