"""Energy history of a run (kinetic, elastic, total, broken bonds) written as CSV on rank 0."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from mpi4py import MPI

COLUMNS = ("step", "time", "kinetic", "elastic", "total", "broken_bonds")


class EnergyHistory:
    """Rows of global energies (J; J per unit thickness in 2D), identical on every rank."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, float, float, float, float, int]] = []

    def record(self, step: int, time: float, kinetic: float, elastic: float, broken: int) -> None:
        """Append one row (values already reduced over ranks)."""
        self.rows.append((int(step), float(time), float(kinetic), float(elastic),
                          float(kinetic + elastic), int(broken)))

    def column(self, name: str) -> np.ndarray:
        """One column as an array (``name`` in :data:`COLUMNS`)."""
        k = COLUMNS.index(name)
        return np.array([row[k] for row in self.rows])

    def relative_drift(self) -> float:
        """Slope of a least-squares line through total energy, times the time span, over the mean
        absolute total energy: the trend, not the (omega dt)^2 oscillation."""
        t, e = self.column("time"), self.column("total")
        if len(t) < 2:
            return 0.0
        slope = np.polyfit(t - t[0], e, 1)[0]
        return float(abs(slope) * (t[-1] - t[0]) / np.mean(np.abs(e)))

    def write_csv(self, path: str | Path, comm: MPI.Comm = MPI.COMM_WORLD) -> None:
        """Write the rows with a header line (rank 0 only)."""
        if comm.rank != 0:
            return
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(COLUMNS)
            for row in self.rows:
                writer.writerow([row[0], repr(row[1]), repr(row[2]), repr(row[3]), repr(row[4]), row[5]])
