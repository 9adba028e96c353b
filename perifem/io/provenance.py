"""Provenance of results: the code's commit and the digest of the files a run read.

:func:`code_version` asks git about the working tree the ``perifem`` package is imported from
(``git describe --always``, the full commit and whether tracked code files differ from it);
outside a git checkout every entry is None. :func:`file_digest` is the SHA-256 of a file's bytes.
"""
from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

#: The repository root of the imported package (where git is asked).
ROOT = Path(__file__).resolve().parents[2]


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


#: The tracked paths whose changes make the code ``dirty``: what a run or a study executes, not the
#: results and pages it writes (a study that commits its results while its runs go on stays clean).
CODE = ("perifem", "experiments", ":(exclude)experiments/results", "pyproject.toml", "meshes")


def code_version() -> dict:
    """``{"describe", "commit", "dirty"}`` of the code (None outside a git checkout); ``dirty``:
    tracked files under :data:`CODE` differ from the commit (``describe`` then ends in ``-dirty``)."""
    commit = _git("rev-parse", "HEAD")
    if commit is None:
        return {"describe": None, "commit": None, "dirty": None}
    status = _git("status", "--porcelain", "--untracked-files=no", "--", *CODE)
    short = _git("describe", "--always")
    dirty = None if status is None else bool(status)
    return {"describe": None if short is None else short + ("-dirty" if dirty else ""), "commit": commit,
            "dirty": dirty}


def file_digest(path: str | Path) -> str:
    """SHA-256 (hex) of the file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
