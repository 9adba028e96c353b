#!/usr/bin/env bash
# Idempotent set-up on Debian 12, as root: Debian packages (only when missing), a venv on the
# system Python that sees Debian's compiled stack, and `pip install -e .` (only when stale).
# pip never replaces Debian's numpy/scipy/petsc4py/mpi4py/h5py/matplotlib: the constraints file
# pins them to the versions Debian installed, read off the system Python on each run.
set -euo pipefail
cd "$(dirname "$0")/.."

DEB_PKGS="python3-dolfinx python3-petsc4py python3-mpi4py python3-gmsh python3-meshio python3-scipy python3-h5py
python3-matplotlib python3-pytest python3-pytest-mpi python3-venv python3-setuptools python3-wheel
python3-pip python3-numba python3-yaml python3-dev build-essential openmpi-bin python3-slepc4py python3-sphinx
python3-myst-parser"
missing=""
for p in $DEB_PKGS; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  echo "setup: installing Debian packages:$missing"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing
fi

VENV=.venv
if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV (system site packages)"
  /usr/bin/python3 -m venv --system-site-packages "$VENV"
fi

stamp="$VENV/.perifem-installed"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ tools/setup.sh -nt "$stamp" ]; then
  /usr/bin/python3 - > "$VENV/constraints.txt" <<'PY'
import importlib
for name in ("numpy", "scipy", "petsc4py", "mpi4py", "h5py", "matplotlib"):
    print(f"{name}=={importlib.import_module(name).__version__}")
PY
  echo "shapely==2.1.2" >> "$VENV/constraints.txt"
  echo "setup: pip install -e . (constraints: $(tr '\n' ' ' < "$VENV/constraints.txt"))"
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check --no-build-isolation \
      -c "$VENV/constraints.txt" -e .
  touch "$stamp"
fi
