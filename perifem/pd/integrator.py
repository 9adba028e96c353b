r"""Explicit velocity-Verlet stepping of a PMB body, time-step limits and a blow-up guard.

Time-step limits
----------------
* Silling & Askari (2005): :math:`\Delta t < \sqrt{2\rho / \sum_j c J \beta V_j / |\xi_{ij}|}`,
  minimised over nodes: a Gershgorin bound on the linearized stiffness, hence sufficient.
* Sharp: :math:`2/\sqrt{\lambda_{max}}` of :math:`M^{-1/2} K M^{-1/2}` with the linearized stiffness
  :math:`K u = B^T(k\mu/r_0\,(e_0\cdot Bu)\,e_0)`, from power iteration (Rayleigh quotient).

The default step is ``safety`` times the Silling-Askari limit; a user step above the sharp limit is
refused (``ValueError`` naming the limit) unless ``force=True`` (the sharp limit is only computed
for a user step above the Silling-Askari limit, below which stability is guaranteed).

Blow-up guard: every ``check_every`` steps the total energy is computed; a non-finite value, or
one above ``runaway_factor`` times the largest energy seen at earlier checks (floored by the
kinetic energy of the whole body moving at the fastest prescribed speed), raises
:class:`BlowUpError` carrying the last good :class:`State` (also kept as ``last_good``).
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from mpi4py import MPI

from perifem.pd.history import EnergyHistory
from perifem.pd.operator import BondOperator


@dataclass
class State:
    """A snapshot of the run: positions y and velocities v (flat, n * dim; m, m/s), bond mask."""

    step: int
    time: float
    y: np.ndarray
    v: np.ndarray
    mu: np.ndarray


class BlowUpError(RuntimeError):
    """The run diverged (NaN/Inf or runaway energy); ``state`` is the last good :class:`State`."""

    def __init__(self, message: str, state: State) -> None:
        super().__init__(message)
        self.state = state


def silling_askari_time_step(op: BondOperator) -> float:
    """Silling & Askari stable time step (s), the minimum over all nodes (collective)."""
    ssum = op.stiffness_sum()
    local = float(ssum.max()) if op.n else 0.0
    smax = op.comm.allreduce(local, op=MPI.MAX)
    return math.sqrt(2.0 * op.material.rho / smax) if smax > 0 else math.inf


def sharp_time_step(op: BondOperator, iterations: int = 500, rtol: float = 1e-5) -> tuple[float, float]:
    """Sharp stable time step 2/sqrt(lambda_max) (s) and lambda_max (1/s^2), by power iteration.

    The start vector depends only on global dof indices, so the result is rank-count
    independent up to round-off. Iterates until the Rayleigh quotient changes by less than
    ``rtol`` (relative) over 10 iterations, or ``iterations``.
    """
    comm, dim = op.comm, op.dim
    gdof = np.arange(op.cloud.offset * dim, (op.cloud.offset + op.n) * dim, dtype=float)
    inv_sqrt_m = np.repeat(1.0 / np.sqrt(op.material.rho * op.cloud.volume), dim)
    z = np.sin(0.7548776662 * (gdof + 1.0) ** 1.5) + 0.5 * np.cos(3.3 * gdof)

    def dot(a: np.ndarray, b: np.ndarray) -> float:
        return comm.allreduce(float(a @ b), op=MPI.SUM)

    z /= math.sqrt(dot(z, z))
    lam, lam_old = 0.0, -1.0
    for it in range(iterations):
        w = inv_sqrt_m * op.stiffness_apply(inv_sqrt_m * z)
        lam = dot(z, w)
        norm = math.sqrt(dot(w, w))
        if norm == 0.0:
            return math.inf, 0.0
        z = w / norm
        if it % 10 == 9:
            if abs(lam - lam_old) <= rtol * abs(lam):
                break
            lam_old = lam
    return 2.0 / math.sqrt(lam), lam


class VelocityVerlet:
    """Velocity-Verlet integrator of one PMB operator (all nodes free unless prescribed).

    Parameters
    ----------
    op : BondOperator
    dt : float, optional
        Time step (s); default ``safety`` times the Silling-Askari limit. A value above the sharp
        limit raises ``ValueError`` unless ``force``.
    safety : float
        Safety factor on the Silling-Askari limit for the default step.
    force : bool
        Accept a ``dt`` above the sharp limit (to study instabilities).
    damping : float
        Velocity damping rate gamma (1/s): v decays as exp(-gamma t) (quasi-static loading).
    check_every : int
        Steps between blow-up checks (each computes the total energy).
    runaway_factor : float
        Energy growth between checks that counts as a blow-up.
    quiet : bool
        No progress lines on rank 0.
    history : EnergyHistory, optional
        Filled every ``history_every`` steps by :meth:`run`.
    history_every : int
        Steps between history rows.

    Attributes
    ----------
    y, v : ndarray, shape (n * dim,)
        Positions (m) and velocities (m/s) of the owned nodes, interlaced.
    dt_silling_askari, dt_sharp : float
        Limits (s); ``dt_sharp`` (power iteration) is computed only for a user ``dt`` above the
        sufficient Silling-Askari limit (else ``None``).
    last_good : State
        The state at the last passed blow-up check.
    """

    def __init__(self, op: BondOperator, dt: float | None = None, safety: float = 0.8,
                 force: bool = False, damping: float = 0.0, check_every: int = 10,
                 runaway_factor: float = 100.0, quiet: bool = False,
                 history: EnergyHistory | None = None, history_every: int = 10) -> None:
        if not 0 < safety <= 1:
            raise ValueError(f"VelocityVerlet: safety = {safety} must be in (0, 1]")
        self.op, self.comm = op, op.comm
        self.dt_silling_askari = silling_askari_time_step(op)
        self.dt_sharp: float | None = None
        if dt is None:
            dt = safety * self.dt_silling_askari
        elif not dt > 0:
            raise ValueError(f"VelocityVerlet: dt = {dt} must be > 0")
        elif dt > self.dt_silling_askari:  # beyond the sufficient bound: ask the sharp one
            self.dt_sharp = sharp_time_step(op)[0]
            if dt > self.dt_sharp and not force:
                raise ValueError(
                    f"dt = {dt:.6g} s exceeds the sharp stability limit {self.dt_sharp:.6g} s "
                    f"(2/sqrt(lambda_max); Silling-Askari limit {self.dt_silling_askari:.6g} s); "
                    "use a smaller dt or force=True")
        self.dt = float(dt)
        self.damping = float(damping)
        self.check_every, self.runaway_factor = int(check_every), float(runaway_factor)
        self.quiet = quiet
        self.history, self.history_every = history, int(history_every)
        dim = op.dim
        self.mass = np.repeat(op.material.rho * op.cloud.volume, dim)
        self._inv_m = 1.0 / self.mass
        self.total_mass = self.comm.allreduce(float(op.material.rho * op.cloud.volume.sum()), op=MPI.SUM)
        self.y = op.cloud.x.reshape(-1).copy()
        self.v = np.zeros_like(self.y)
        self.a = np.zeros_like(self.y)
        self.step_count, self.time = 0, 0.0
        self._prescribed: list[tuple[np.ndarray, Callable[[float], np.ndarray | float]]] = []
        self._e_max = 0.0
        self._rebase = True
        self.last_good = self.state()
        self._accelerations()

    # --- set-up ------------------------------------------------------------------------------
    def set_velocity(self, v: np.ndarray) -> None:
        """Set the velocities (m/s), shape (n, dim) or flat."""
        self.v[:] = np.asarray(v, dtype=float).reshape(-1)
        self._rebase = True
        self.last_good = self.state()

    def set_positions(self, y: np.ndarray) -> None:
        """Set the positions (m), shape (n, dim) or flat; forces are recomputed (bonds may break)."""
        self.y[:] = np.asarray(y, dtype=float).reshape(-1)
        self._accelerations()
        self._rebase = True
        self.last_good = self.state()

    def prescribe(self, dofs: np.ndarray, velocity: Callable[[float], np.ndarray | float]) -> None:
        """Prescribe ``velocity(t)`` (m/s, scalar or one value per dof) on local flat ``dofs``
        (node * dim + component)."""
        self._prescribed.append((np.asarray(dofs, dtype=np.int64), velocity))

    # --- stepping ----------------------------------------------------------------------------
    def _accelerations(self) -> None:
        np.multiply(self.op.forces(self.y), self._inv_m, out=self.a)

    def _apply_prescribed(self, t: float) -> None:
        for dofs, vel in self._prescribed:
            self.v[dofs] = vel(t)

    def step(self) -> None:
        """One velocity-Verlet step (with symmetric exponential velocity damping if set)."""
        dt, half = self.dt, 0.5 * self.dt
        decay = math.exp(-self.damping * half) if self.damping else 1.0
        if decay != 1.0:
            self.v *= decay
        self.v += half * self.a
        self._apply_prescribed(self.time + half)
        self.y += dt * self.v
        self.time += dt
        self.step_count += 1
        self._accelerations()
        self.v += half * self.a
        if decay != 1.0:
            self.v *= decay
        self._apply_prescribed(self.time)

    # --- diagnostics (collective) ------------------------------------------------------------
    def kinetic_energy(self) -> float:
        """Total kinetic energy (J) over all ranks."""
        return self.comm.allreduce(0.5 * float(self.mass @ (self.v * self.v)), op=MPI.SUM)

    def elastic_energy(self) -> float:
        """Total elastic energy (J) over all ranks."""
        return self.op.elastic_energy(self.y)

    def state(self) -> State:
        """A copy of the current state."""
        return State(self.step_count, self.time, self.y.copy(), self.v.copy(), self.op.mu.copy())

    def restore(self, state: State) -> None:
        """Return to a saved state (positions, velocities, bond mask, step and time)."""
        self.op.set_mask(state.mu)
        self.step_count, self.time = state.step, state.time
        self.y[:], self.v[:] = state.y, state.v
        self._accelerations()
        self._rebase = True

    def _floor_energy(self) -> float:
        vmax = 0.0
        for _, vel in self._prescribed:
            val = np.abs(np.asarray(vel(self.time), dtype=float))
            vmax = max(vmax, float(val.max()) if val.size else 0.0)
        vmax = self.comm.allreduce(vmax, op=MPI.MAX)
        return 0.5 * self.total_mass * vmax * vmax

    def check(self) -> tuple[float, float]:
        """Blow-up check; returns (kinetic, elastic) energies or raises :class:`BlowUpError`.

        After the state was set from outside (construction, ``set_*``, ``restore``) the first
        check only takes the energy as the new reference.
        """
        ke, ee = self.kinetic_energy(), self.elastic_energy()
        total = ke + ee
        if self._rebase and math.isfinite(total):
            self._rebase, self._e_max = False, total
        limit = self.runaway_factor * max(self._e_max, self._floor_energy(), 1e-300)
        if not math.isfinite(total) or total > limit:
            reference = limit / self.runaway_factor
            what = "non-finite energy" if not math.isfinite(total) else (
                f"runaway energy {total:.3e} J > {self.runaway_factor:g} x {reference:.3e} J")
            hint = ""
            if self.dt_sharp is not None and self.dt > self.dt_sharp:
                hint = f"; dt = {self.dt:.4g} s exceeds the sharp limit {self.dt_sharp:.4g} s"
            raise BlowUpError(f"blow-up at step {self.step_count} (t = {self.time:.6g} s): {what}{hint}; "
                              f"last good state: step {self.last_good.step}", self.last_good)
        self._e_max = max(self._e_max, total)
        self.last_good = self.state()
        return ke, ee

    def run(self, n_steps: int, progress_every: int | None = None,
            callback: Callable[["VelocityVerlet"], None] | None = None) -> State:
        """Advance ``n_steps`` steps with blow-up checks, history rows and progress lines.

        Parameters
        ----------
        n_steps : int
        progress_every : int, optional
            Steps between progress lines on rank 0 (default n_steps // 10); ignored when quiet.
        callback : callable, optional
            Called as ``callback(self)`` after every blow-up check (collective).

        Returns
        -------
        State
            The final state.
        """
        progress_every = progress_every or max(1, n_steps // 10)
        t_start = time.perf_counter()
        energies0 = self.check()
        if self.history is not None and not self.history.rows:
            self._record(*energies0)
        for k in range(1, n_steps + 1):
            self.step()
            energies = None
            if k % self.check_every == 0 or k == n_steps:
                energies = self.check()
                if callback is not None:
                    callback(self)
            if self.history is not None and (k % self.history_every == 0 or k == n_steps):
                self._record(*(energies or (self.kinetic_energy(), self.elastic_energy())))
            if not self.quiet and (k % progress_every == 0 or k == n_steps):
                ke = energies[0] if energies else self.kinetic_energy()
                if self.comm.rank == 0:
                    elapsed = time.perf_counter() - t_start
                    eta = elapsed / k * (n_steps - k)
                    print(f"pd: step {self.step_count} t = {self.time:.6g} s KE = {ke:.6g} J "
                          f"ETA {eta:.1f} s", file=sys.stderr, flush=True)
        return self.state()

    def _record(self, ke: float, ee: float) -> None:
        self.history.record(self.step_count, self.time, ke, ee, self.op.n_broken)
