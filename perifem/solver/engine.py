"""What the run loop (:func:`perifem.solver.run.run_model`) asks of a stepping engine.

Two engines implement :class:`Engine`: :class:`perifem.solver.stepper.CoupledStepper` (peridynamic
grains, with the rigid grains and kinematic bodies of a mixed scene moving over their nodes) and
:class:`perifem.solver.rigid_run.RigidEngine` (all-rigid scenes: bodies carrying their contact
nodes only). The loop steps either, and at output times reads the same measures from both; the
checkpoint (:mod:`perifem.solver.checkpoint`) saves and restores either.

:class:`ReactionSums` is the time average of the wall and kinematic-body reactions both engines
report: summed after every step, averaged and reset at each output.
"""
from __future__ import annotations

from typing import Callable, Protocol

import numpy as np
from mpi4py import MPI

from perifem.contact.timestep import PenetrationMonitor

__all__ = ["Engine", "ReactionSums", "body_sums"]


def body_sums(body: np.ndarray, force: np.ndarray, n_bodies: int) -> np.ndarray:
    """Sum of the nodal forces (N) ``force`` (n, dim) over the nodes of each body, (n_bodies, dim).

    ``body`` (n,) holds each node's body index (0..n_bodies-1).
    """
    dim = force.shape[1]
    return np.stack([np.bincount(body, weights=force[:, d], minlength=n_bodies) for d in range(dim)],
                    1).reshape(n_bodies, dim)


class ReactionSums:
    """Reactions (N) of the analytic walls and of the kinematic bodies summed over steps.

    Parameters
    ----------
    n_walls, n_bodies : int
        Rows: the walls first (their reactions are global every step unless ``local_walls``),
        then the bodies (this rank's part, reduced at :meth:`mean`).
    dim : int
    comm : MPI.Comm
    local_walls : bool
        The walls' reactions added are this rank's part too (reduced at :meth:`mean`).

    Attributes
    ----------
    total : ndarray (n_walls + n_bodies, dim)
        The sums since the last :meth:`mean` (saved in checkpoints, per rank).
    steps : int
        Steps summed.
    """

    def __init__(self, n_walls: int, n_bodies: int, dim: int, comm: MPI.Comm, local_walls: bool = False) -> None:
        self.n_walls, self.n_bodies, self.comm = n_walls, n_bodies, comm
        self._local_from = 0 if local_walls else n_walls  # the rows reduced at mean()
        self.total = np.zeros((n_walls + n_bodies, dim))
        self._walls, self._bodies = self.total[:n_walls], self.total[n_walls:]  # views: one add a step each
        self.steps = 0

    def add(self, walls: np.ndarray, bodies: np.ndarray | None) -> None:
        """Add one step: the walls' reactions (n_walls, dim; global, or this rank's with
        ``local_walls``) and this rank's body forces (n_bodies, dim; None when there are no bodies)."""
        if self.n_walls:
            np.add(self._walls, walls, out=self._walls)
        if self.n_bodies:
            np.add(self._bodies, bodies, out=self._bodies)
        self.steps += 1

    def mean(self, current: Callable[[], np.ndarray]) -> np.ndarray:
        """The reactions averaged over the steps since the last call, ``current()`` (global, the
        last evaluation's) if none; resets the sums (collective)."""
        if self.steps == 0:
            return current()
        total = self.total.copy()
        lo = self._local_from
        total[lo:] = self.comm.allreduce(total[lo:], op=MPI.SUM)
        self.total[:] = 0.0
        steps, self.steps = self.steps, 0
        return total / steps


class Engine(Protocol):
    """A stepping engine of a run (collective methods are marked so).

    Attributes
    ----------
    dt, time : float
        Time step and simulated time (s).
    step_count : int
    penetration : PenetrationMonitor
        This rank's record of the deepest node-pair penetration (:meth:`PenetrationMonitor.reduced`
        gives the global one).
    reactions : ReactionSums
    non_finite : str
        What :meth:`finite` checks, for the error message.
    """

    dt: float
    time: float
    step_count: int
    penetration: PenetrationMonitor
    reactions: ReactionSums
    non_finite: str

    def step(self) -> None:
        """One step; may raise ``FloatingPointError`` (on every rank) for a non-finite state."""

    def finite(self) -> bool:
        """Whether the state is finite and within bounds on every rank (collective)."""

    def node_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m) and velocities (m/s) of every owned mesh node, (n, dim) each."""

    def kinetic_energy(self) -> float:
        """Total kinetic energy (J; collective)."""

    def elastic_energy(self) -> float:
        """Total elastic energy of the model's springs (J; collective)."""

    def momentum(self) -> np.ndarray:
        """Total linear momentum (kg m/s; collective)."""

    def contact_count(self) -> int:
        """Active contact pairs at the last force evaluation (collective)."""

    def mean_reactions(self) -> np.ndarray:
        """Time-averaged reactions of the walls, then the kinematic bodies (N; collective)."""

    def grain_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre positions (m) and velocities (m/s) by global grain id, on every rank (collective)."""

    def max_grain_rigid_energy(self) -> float:
        """Largest per-grain rigid-body kinetic energy (J; collective)."""

    def damage(self) -> np.ndarray:
        """Nodal damage of every owned mesh node (n,)."""

    def broken_bonds(self) -> int:
        """Broken peridynamic bonds over all ranks."""
