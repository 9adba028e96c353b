"""Side-by-side runs with PeriDEM: run its binary on a copy of a deck, read its output, and reduce
the node states of either code to the same observables.

PeriDEM is not part of perifem: :func:`run_peridem` runs a binary the user built (path to the
``PeriDEM`` executable or to its build folder). Its output (VTK XML unstructured grids, written
uncompressed by :func:`prepare_deck`) is read by :func:`read_vtu`. Both codes' states then go
through the same functions, so a difference is a difference of the physics, not of the
post-processing:

* :func:`particle_centres` - volume-weighted centre and mean velocity of each particle;
* :func:`bulk_observables` - kinetic energy of the particles (J/m in 2D), packing height (highest
  particle node, m), the largest bond stretch over PeriDEM's critical stretch (PeriDEM's
  ``Damage_Z``, recomputed from the positions: :func:`node_damage_ratio`) and its mean over the
  nodes, and the reaction on a wall body recomputed from
  the node positions with PeriDEM's node-to-node contact law (PeriDEM writes no wall reaction
  for a wall with all dofs fixed: it computes no force on such a body).
"""
from __future__ import annotations

import base64
import os
import re
import shutil
import struct
import subprocess
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial import cKDTree

from perifem.io.gmsh22 import regenerate

__all__ = ["NodeState", "critical_stretch", "prepare_deck", "peridem_binary", "run_peridem", "read_vtu",
           "peridem_states",
           "particle_centres", "node_damage_ratio", "bulk_observables", "bounces"]

_VTK_TYPES = {"Float64": "<f8", "Float32": "<f4", "Int64": "<i8", "Int32": "<i4", "UInt64": "<u8",
              "UInt32": "<u4", "UInt8": "<u1", "Int8": "<i1", "UInt16": "<u2", "Int16": "<i2"}
#: Point data PeriDEM writes for the comparison (``Output.Tags``).
TAGS = ("Displacement", "Velocity", "Force", "Damage_Z", "Nodal_Volume", "Particle_ID", "Zone_ID")


@dataclass
class NodeState:
    """Nodes of a scene at one output time, in SI units (either code).

    Attributes
    ----------
    time : float
    x_ref, x, v : ndarray (n, dim)
        Reference and current positions (m), velocities (m/s).
    volume : ndarray (n,)
        Nodal volumes (m^dim).
    particle : ndarray (n,), int
        Particle (grain or wall body) of each node.
    damage_z : ndarray (n,), optional
        PeriDEM's own ``Damage_Z`` (largest |bond stretch| / s0 of each node, in double
        precision; PeriDEM writes the positions in single precision).
    """

    time: float
    x_ref: np.ndarray
    x: np.ndarray
    v: np.ndarray
    volume: np.ndarray
    particle: np.ndarray
    damage_z: np.ndarray | None = None


def peridem_binary(path: str | Path) -> Path:
    """The PeriDEM executable: ``path`` itself, or ``path/bin/PeriDEM`` for a build folder."""
    p = Path(path)
    exe = p / "bin" / "PeriDEM" if p.is_dir() else p
    if not (exe.is_file() and os.access(exe, os.X_OK)):
        raise FileNotFoundError(f"PERIDEM={path}: no PeriDEM executable there (nor bin/PeriDEM below it)")
    return exe


def prepare_deck(deck_dir: str | Path, work: str | Path, steps: int | None = None, every: int | None = None) -> Path:
    """Copy PeriDEM's deck folder into ``work`` with output settings for the comparison.

    The physics is untouched. ``steps`` shortens the run to its first ``steps`` steps (same dt:
    ``Final_Time`` scaled with it); ``every`` sets ``Output_Interval``. Output goes uncompressed
    to ``work/out/`` with the point data :data:`TAGS`. A mesh file of ``Mesh`` that the folder
    lacks is meshed from its ``.geo`` (:func:`perifem.io.gmsh22.regenerate`). Returns the new
    ``input_0.yaml``.
    """
    deck_dir, work = Path(deck_dir), Path(work)
    work.mkdir(parents=True, exist_ok=True)
    for f in deck_dir.iterdir():
        if f.is_file():
            shutil.copy2(f, work / f.name)
    deck = yaml.safe_load((deck_dir / "input_0.yaml").read_text())
    model = deck["Model"]
    for zone in deck.get("Mesh", {}).values():
        mesh = work / str(zone["File"]).strip()
        if not mesh.is_file():
            regenerate(mesh.with_suffix(".geo"), mesh, int(model["Dimension"]))
    if steps is not None:
        if not 0 < steps <= int(model["Time_Steps"]):
            raise ValueError(f"steps = {steps} must lie in 1..Model.Time_Steps = {model['Time_Steps']}")
        model["Final_Time"] = float(model["Final_Time"]) * steps / int(model["Time_Steps"])
        model["Time_Steps"] = int(steps)
    out = deck.setdefault("Output", {})
    out.update({"Path": "./out/", "Tags": list(TAGS), "Compress_Type": "none", "Perform_Out": True,
                "Perform_FE_Out": False})
    if every is not None:
        out["Output_Interval"] = out["Test_Output_Interval"] = int(every)
    (work / "out").mkdir(exist_ok=True)
    path = work / "input_0.yaml"
    path.write_text(yaml.safe_dump(deck, sort_keys=False))
    return path


def run_peridem(binary: str | Path, input_yaml: str | Path, threads: int = 1, timeout: float | None = None) -> float:
    """Run PeriDEM on ``input_yaml`` (in its folder) with ``threads`` threads; wall-clock seconds.

    Raises
    ------
    RuntimeError
        PeriDEM failed (its exit status and the end of its output).
    """
    exe = peridem_binary(binary)
    input_yaml = Path(input_yaml)
    t = time.perf_counter()
    res = subprocess.run([str(exe.resolve()), "-i", input_yaml.name, "-nThreads", str(threads)], cwd=input_yaml.parent,
                         capture_output=True, text=True, timeout=timeout,
                         env={**os.environ, "OMP_NUM_THREADS": str(threads)})
    seconds = time.perf_counter() - t
    (input_yaml.parent / "peridem.log").write_text(res.stdout + res.stderr)
    if res.returncode != 0:
        raise RuntimeError(f"PeriDEM exited with {res.returncode}: {(res.stdout + res.stderr)[-2000:]}")
    return seconds


def _decode(raw: bytes, pos: int, encoded: bool, header: str) -> tuple[np.ndarray, int]:
    """One uncompressed appended array starting at ``pos``: its bytes and the end position."""
    hsize = 8 if header == "UInt64" else 4
    fmt = "<Q" if hsize == 8 else "<I"
    if not encoded:
        n = struct.unpack(fmt, raw[pos:pos + hsize])[0]
        return raw[pos + hsize:pos + hsize + n], pos + hsize + n
    # uncompressed base64: the header and the data are one encoded block
    n = struct.unpack(fmt, base64.b64decode(raw[pos:pos + 4 * ((hsize + 2) // 3) + 4])[:hsize])[0]
    blen = 4 * ((hsize + n + 2) // 3)
    return base64.b64decode(raw[pos:pos + blen])[hsize:hsize + n], pos + blen


def read_vtu(path: str | Path) -> dict:
    """Point arrays, ``Points`` and the ``TIME`` field of an uncompressed VTK XML unstructured grid.

    Reads ascii, inline binary and appended (raw or base64) data. Raises ``ValueError`` for a
    compressed file (write it with ``Compress_Type: none``; :func:`prepare_deck` does).
    """
    text = Path(path).read_bytes()
    head, _, tail = text.partition(b"<AppendedData")
    root = ET.fromstring(head.rstrip() + b"\n</VTKFile>" if tail else text)
    if root.get("compressor"):
        raise ValueError(f"{path}: compressed ({root.get('compressor')}); write with Compress_Type: none")
    header = root.get("header_type", "UInt32")
    raw, encoded = b"", False
    if tail:
        m = re.match(rb'[^>]*encoding="(\w+)"[^>]*>\s*_', tail)
        if m is None:
            raise ValueError(f"{path}: unreadable AppendedData")
        encoded = m.group(1) == b"base64"
        raw = tail[m.end():]
    out: dict = {}
    for arr in root.iter("DataArray"):
        name = arr.get("Name") or "Points"
        dtype = np.dtype(_VTK_TYPES[arr.get("type")])
        fmt = arr.get("format", "ascii")
        if fmt == "ascii":
            data = np.array((arr.text or "").split(), dtype=dtype)
        elif fmt == "appended":
            data = np.frombuffer(_decode(raw, int(arr.get("offset")), encoded, header)[0], dtype=dtype)
        else:
            data = np.frombuffer(_decode((arr.text or "").strip().encode(), 0, True, header)[0], dtype=dtype)
        ncomp = int(arr.get("NumberOfComponents", "1"))
        out[name] = data.reshape(-1, ncomp) if ncomp > 1 else data
    return out


def peridem_states(out_dir: str | Path, dim: int) -> list[NodeState]:
    """PeriDEM's outputs ``output_<k>.vtu`` in ``out_dir``, in order, as :class:`NodeState` s."""
    files = sorted(Path(out_dir).glob("output_*.vtu"), key=lambda f: int(re.findall(r"\d+", f.stem)[-1]))
    if not files:
        raise FileNotFoundError(f"{out_dir}: no PeriDEM output_*.vtu")
    states = []
    for f in files:
        d = read_vtu(f)
        u = d["Displacement"][:, :dim]
        x = d["Points"][:, :dim].astype(float)  # the current positions (single precision)
        states.append(NodeState(float(np.ravel(d["TIME"])[0]), x - u, x, d["Velocity"][:, :dim],
                                d["Nodal_Volume"].astype(float), d["Particle_ID"].astype(np.int64),
                                d["Damage_Z"].astype(float)))
    return states


def particle_centres(state: NodeState) -> tuple[np.ndarray, np.ndarray]:
    """Volume-weighted centre (m) and mean velocity (m/s) of every particle, (n_particles, dim) each."""
    n = int(state.particle.max()) + 1
    w = np.bincount(state.particle, weights=state.volume, minlength=n)
    w = np.where(w > 0, w, 1.0)
    dim = state.x.shape[1]
    def mean(f: np.ndarray) -> np.ndarray:
        sums = [np.bincount(state.particle, weights=state.volume * f[:, d], minlength=n) for d in range(dim)]
        return np.stack(sums, 1) / w[:, None]

    return mean(state.x), mean(state.v)


def critical_stretch(K: float, G: float, Gc: float, horizon: float) -> float:
    r"""PeriDEM's critical stretch of ``PDState``: :math:`s_0 = \sqrt{G_c/d}`, with
    :math:`d = (3G + (3/4)^4 (K - 5G/3))\,\delta` (``material::PdState``, its
    ``computeMaterialProperties`` gives :math:`G_c = s_0^2 d`), in 2D and 3D alike."""
    return float(np.sqrt(Gc / ((3.0 * G + 0.75**4 * (K - 5.0 * G / 3.0)) * horizon)))


def node_damage_ratio(state: NodeState, grains: np.ndarray, horizon: float, s0: float) -> tuple[np.ndarray, np.ndarray]:
    """PeriDEM's ``Damage_Z`` of every node of particles ``grains``: max |s| / s0 over its
    reference bonds (|xi| <= horizon) within its particle, and the nodes' volumes (m^dim).

    With ``state.damage_z`` (PeriDEM's own, computed in double precision) that is returned;
    otherwise it is recomputed from the reference and current positions.
    """
    pick = np.isin(state.particle, grains)
    if state.damage_z is not None:
        return state.damage_z[pick], state.volume[pick]
    xr, x, p = state.x_ref[pick], state.x[pick], state.particle[pick]
    z = np.zeros(len(xr))
    i, j = cKDTree(xr).query_pairs(horizon, output_type="ndarray").T
    same = p[i] == p[j]
    i, j = i[same], j[same]
    r0 = np.linalg.norm(xr[j] - xr[i], axis=1)
    ratio = np.abs(np.linalg.norm(x[j] - x[i], axis=1) / r0 - 1.0) / s0
    np.maximum.at(z, i, ratio)
    np.maximum.at(z, j, ratio)
    return z, state.volume[pick]


def bulk_observables(state: NodeState, rho: np.ndarray, walls: np.ndarray, plate: int, kn: np.ndarray, rc: float,
                     horizon: float, s0: float) -> dict:
    """Kinetic energy, packing height, damage ratio and the reaction on body ``plate``.

    Parameters
    ----------
    rho : ndarray (n_particles,)
        Density of each particle (kg/m^dim).
    walls : ndarray of int
        Particles that are wall bodies (left out of the energy, height and damage).
    plate : int
        The wall whose reaction is wanted.
    kn : ndarray (n_particles,)
        PeriDEM's contact stiffness of each particle against ``plate``.
    rc : float
        Contact radius (m) between the particles and ``plate``.
    horizon, s0 : float
        Horizon (m) and critical stretch of the particles.

    Returns
    -------
    dict
        ``kinetic`` (J, per unit thickness in 2D), ``height`` (m, highest particle node),
        ``damage_z`` (largest |bond stretch| / s0 over bonds shorter than the horizon:
        the largest :func:`node_damage_ratio`), ``damage_mean`` (its volume-weighted mean over
        the particles' nodes: a bulk measure of the strain the impacts leave, where ``damage_z``
        is the one node pair at the peak) and ``plate_fy`` (N: the force the particles exert on
        the plate, second coordinate; Kn (Rc - r) V_i V_j along the node pair).
    """
    grain = ~np.isin(state.particle, walls)
    m = rho[state.particle] * state.volume
    kinetic = 0.5 * float(np.einsum("n,nd,nd->", m[grain], state.v[grain], state.v[grain]))
    height = float(state.x[grain, 1].max())
    on_plate = np.flatnonzero(state.particle == plate)
    free = np.flatnonzero(grain)
    near = cKDTree(state.x[free]).sparse_distance_matrix(cKDTree(state.x[on_plate]), rc, output_type="ndarray")
    a, b, r = free[near["i"]], on_plate[near["j"]], near["v"]
    dy = state.x[b, 1] - state.x[a, 1]
    pair = kn[state.particle[a]] * (rc - r) * state.volume[a] * state.volume[b]
    fy = float((pair * dy / np.maximum(r, 1e-300)).sum())
    z, vol = node_damage_ratio(state, np.setdiff1d(np.unique(state.particle), walls), horizon, s0)
    return {"time": state.time, "kinetic": kinetic, "height": height, "damage_z": float(z.max()) if len(z) else 0.0,
            "damage_mean": float(z @ vol / vol.sum()) if len(z) else 0.0, "plate_fy": fy}


def bounces(t: np.ndarray, v: np.ndarray) -> list[dict]:
    """Rebounds of a falling particle from its sampled vertical velocity ``v`` (m/s) at times ``t``.

    A rebound is ``v`` turning from down to up; its ``speed_in`` is the largest downward speed
    since the previous rebound, ``speed_out`` the largest upward speed before ``v`` turns down
    again (the speeds where contact begins and ends: in flight only gravity acts), and
    ``restitution`` their ratio. Rebounds approached at less than a tenth of the first approach
    speed are left out (the wobble of a particle at rest).
    """
    up = np.flatnonzero((v[:-1] < 0) & (v[1:] >= 0)) + 1
    down = np.flatnonzero((v[:-1] >= 0) & (v[1:] < 0)) + 1
    out, start = [], 0
    for i in up:  # a handful of rebounds
        later = down[down > i]
        end = int(later[0]) if len(later) else len(v)
        s_in, s_out = float(-v[start:i].min()), float(v[i:end].max())
        out.append({"time": float(t[i]), "speed_in": s_in, "speed_out": s_out, "restitution": s_out / s_in})
        start = end
    return [b for b in out if b["speed_in"] > 0.1 * out[0]["speed_in"]]
