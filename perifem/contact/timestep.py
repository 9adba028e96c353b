r"""Contact time-step limits, impact admissibility and the penetration monitor.

Node pairs (peridynamic grains): a pair spring :math:`k = K_n V_i V_j` between masses
:math:`m = \rho V` has :math:`\omega^2 = k(1/m_i + 1/m_j) = K_n (V_j/\rho_i + V_i/\rho_j)`; a node
with *P* partners within :math:`R_c` (estimated before the run, when there are no contacts yet,
from the spacing of boundary nodes: :func:`max_partners`) has at most :math:`P` times that. A
dashpot of ratio :math:`\zeta` lowers the central-difference limit from :math:`2/\omega` to
:math:`(2/\omega)(\sqrt{1+\zeta^2} - \zeta)` (0.43 of it at zeta = 0.95).

Rigid grains: the springs of one contact act in parallel on the effective mass at the contact
point, :math:`1/m_{eff} = \sum_{bodies} (1/m + (r\times n)^2/I)`, so
:math:`\omega^2 = n_{springs}\, k / m_{eff}`; the node dashpots give the grain the damping ratio
:math:`\zeta\sqrt{n_{springs} m_{node}/m_{eff}}` only.

Impact admissibility: a pair approaching at speed *v* is stopped within
:math:`v/\omega_{stop}` with :math:`\omega_{stop} = \sqrt{k_{tot}/m}`; the nodes must not come
closer than about :math:`R_c/2`, i.e. :math:`v < \omega_{stop} R_c/2`, or they pass through each
other.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI
from scipy.spatial import cKDTree

__all__ = ["damped_limit", "max_partners", "node_contact_time_step", "rigid_contact_time_step",
           "admissible_speed", "PenetrationMonitor"]


def damped_limit(omega: float, zeta: float) -> float:
    """Stable step (s) of central differences for a spring-dashpot: (2/omega)(sqrt(1+zeta^2) - zeta)."""
    if omega <= 0:
        return math.inf
    return 2.0 / omega * (math.sqrt(1.0 + zeta * zeta) - zeta)


def max_partners(boundary_points: np.ndarray, Rc: float, surfaces: int = 2) -> int:
    """Estimate of the most contact partners of one node before any contact exists.

    A partner surface with the node spacing of this grain's boundary, pressed against a node,
    puts at most as many nodes within Rc as this boundary has within Rc of one of its own nodes
    (itself included); ``surfaces`` such surfaces can touch one node at once (a corner between
    two grains, or a grain and a wall).

    Parameters
    ----------
    boundary_points : ndarray (n, dim)
        Boundary nodes of one reference grain (m).
    Rc : float
        Contact radius (m).
    """
    tree = cKDTree(boundary_points)
    counts = tree.query_ball_point(boundary_points, Rc, return_length=True)
    return int(surfaces * int(np.max(counts)))


def node_contact_time_step(Kn: float, volume_a: float, rho_a: float, volume_b: float, rho_b: float,
                           zeta: float, partners: int) -> float:
    """Contact stable step (s) of node pairs: omega^2 = partners Kn (V_b/rho_a + V_a/rho_b).

    Give the largest nodal volumes of the two grain types (and ``rho_b = inf`` with
    ``volume_b = volume_a`` for a wall, the mirror node of infinite mass).
    """
    omega2 = partners * Kn * (volume_b / rho_a + (volume_a / rho_b if math.isfinite(rho_b) else 0.0))
    return damped_limit(math.sqrt(omega2), zeta)


def rigid_contact_time_step(k_pair: float, n_springs: int, bodies: list, lever: float, zeta: float = 0.0,
                            node_mass: float = 0.0) -> float:
    """Contact stable step (s) for rigid grains.

    The node-pair dashpots (ratio ``zeta`` on the node masses) act on the effective mass of the
    grains, whose damping ratio is only zeta sqrt(n_springs node_mass / m_eff).

    Parameters
    ----------
    k_pair : float
        Largest pair stiffness Kn V_i V_j (N/m).
    n_springs : int
        Most node pairs acting at once in one contact.
    bodies : list of RigidBody
        The one or two bodies in contact (a wall: just the grain).
    lever : float
        Largest |r x n|, distance from a centroid to a contact node (m).
    zeta, node_mass : float
        Node-pair damping ratio and the (largest) reduced node mass of a pair (kg).
    """
    inv_m = 0.0
    for b in bodies:
        inertia = b.inertia if np.ndim(b.inertia) == 0 else float(np.linalg.eigvalsh(b.inertia).min())
        inv_m += 1.0 / b.mass + lever**2 / inertia
    zeta_eff = zeta * math.sqrt(n_springs * node_mass * inv_m)
    return damped_limit(math.sqrt(n_springs * k_pair * inv_m), zeta_eff)


def admissible_speed(k_total: float, mass: float, Rc: float) -> float:
    """Largest approach speed (m/s) stopped within Rc/2: omega Rc/2, omega = sqrt(k_total/mass)."""
    return 0.5 * Rc * math.sqrt(k_total / mass)


@dataclass
class PenetrationMonitor:
    """Track the deepest penetration seen (from :class:`perifem.contact.ContactStats`).

    Attributes
    ----------
    limit : float
        Smallest admissible r / Rc (default 0.5): below it node pairs risk passing through.
    """

    limit: float = 0.5
    worst_ratio: float = 1.0
    worst_overlap: float = 0.0
    worst_step: int = -1
    violations: int = 0

    def update(self, stats, step: int) -> None:
        """Record one evaluation."""
        if stats.min_distance_ratio < self.worst_ratio:
            self.worst_ratio, self.worst_step = stats.min_distance_ratio, step
        self.worst_overlap = max(self.worst_overlap, stats.max_overlap)
        if stats.min_distance_ratio < self.limit:
            self.violations += 1

    def reduced(self, comm: MPI.Comm) -> "PenetrationMonitor":
        """The record over all ranks of ``comm`` (collective): the deepest ratio and overlap over
        ranks; ``violations`` is the most evaluations below the limit on one rank."""
        if comm.size == 1:
            return self
        ratio, rank = comm.allreduce((self.worst_ratio, comm.rank), op=MPI.MIN)
        return PenetrationMonitor(self.limit, ratio, comm.allreduce(self.worst_overlap, op=MPI.MAX),
                                  comm.bcast(self.worst_step, root=rank), comm.allreduce(self.violations, op=MPI.MAX))

    @property
    def ok(self) -> bool:
        """No evaluation went below ``limit``."""
        return self.violations == 0

    def report(self) -> str:
        """One line for the log."""
        state = "ok" if self.ok else f"{self.violations} evaluations below r/Rc = {self.limit:g}"
        return (f"deepest penetration: r/Rc = {self.worst_ratio:.3f} (overlap {self.worst_overlap:.3g} m) "
                f"at step {self.worst_step}; {state}")
