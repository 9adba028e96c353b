r"""Restitution coefficient -> damping ratio, calibrated on a two-grain collision.

Tsuji's :math:`\zeta = -\ln e/\sqrt{\pi^2 + \ln^2 e}` is exact for one linear spring-dashpot.
Node-to-node contact is neither linear (the number of pairs within Rc grows with the overlap) nor
a single spring, and the clip :math:`F_n \ge 0` removes the attractive end of the dashpot force,
so the measured restitution of two grains differs. :func:`calibrate_zeta` starts from Tsuji's
value and solves :math:`e(\zeta) = e_{target}` by a safeguarded secant on the simulated head-on
collision of two identical rigid grains (:func:`two_grain_collision`, the same nodes, law and
damping as in a bulk run; restitution along the line of centres);
:func:`restitution_table` tabulates :math:`e(\zeta)` beside Tsuji's
:math:`e = \exp(-\pi\zeta/\sqrt{1-\zeta^2})`.

The calibration depends weakly on the impact speed and on the mesh of the grain: calibrate with
the grain type and the typical impact speed of the scene.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from mpi4py import MPI

from perifem.contact.law import ContactNodes, LawTable, PairLaw, tsuji_zeta
from perifem.contact import ContactModel
from perifem.contact.timestep import max_partners
from perifem.rigid.integrator import RigidSystem

__all__ = ["Collision", "rigid_contact_nodes", "two_grain_collision", "restitution_table", "calibrate_zeta",
           "tsuji_restitution"]


#: A calibration collision still in contact after this many estimated contact durations has sunk in.
STUCK_FACTOR = 50


def tsuji_restitution(zeta: float) -> float:
    """Restitution of a linear spring-dashpot of damping ratio zeta < 1: exp(-pi zeta / sqrt(1 - zeta^2))."""
    return math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta)) if zeta < 1 else 0.0


def rigid_contact_nodes(system, comm: MPI.Comm = MPI.COMM_SELF, grain_offset: int = 0,
                        gid_offset: int = 0) -> ContactNodes:
    """Contact nodes of a :class:`perifem.rigid.RigidSystem` built by ``from_templates`` (all boundary).

    ``grain_offset``/``gid_offset`` shift grain and node ids to their global values when the
    grains of a scene are split over ranks.
    """
    n = len(system.node_body)
    return ContactNodes(comm, system.node_volume, system.node_mass, system.node_body + grain_offset,
                        system.node_type, np.arange(n) + gid_offset, np.ones(n, dtype=bool))


@dataclass
class Collision:
    """Outcome of a head-on collision of two identical grains.

    Attributes
    ----------
    restitution : float
        -(relative normal velocity after) / (before).
    energy_ratio : float
        Kinetic energy after / before.
    momentum_error : float
        |change of total momentum| / (m * speed).
    min_distance_ratio : float
        Deepest penetration, smallest r/Rc.
    steps, contact_steps : int
        Steps run, steps with active pairs.
    dt : float
        Time step (s).
    """

    restitution: float
    energy_ratio: float
    momentum_error: float
    min_distance_ratio: float
    steps: int
    contact_steps: int
    dt: float


def two_grain_collision(template, law: PairLaw, speed: float, steps_per_contact: int = 60,
                        max_steps: int = 200000, angle: float = 0.0) -> Collision:
    """Head-on collision of two copies of a rigid grain template at relative speed ``speed`` (m/s).

    Grain 0 moves along +x at speed/2, grain 1 (turned by pi + ``angle`` about z) along -x (2D or
    3D templates); they start with their extreme nodes 1.05 Rc apart. The step resolves the estimated contact duration
    pi sqrt(m_eff / (P k)) (P from :func:`max_partners`) by ``steps_per_contact`` steps. A collision
    that has not ended after ``max_steps``, is still in contact :data:`STUCK_FACTOR` times the
    estimated duration after the first touch, or whose grains passed through each other (a contact
    too soft) raises ``ValueError``.
    """
    body, dim = template.body, template.body.dim
    reach = float((template.points[:, 0] - body.centroid[0]).max())
    turn = math.pi + angle
    c, s = math.cos(turn), math.sin(turn)
    rotation = np.eye(dim)
    rotation[:2, :2] = [[c, -s], [s, c]]  # about z (the plane's normal in 2D)
    turned = (template.points - body.centroid) @ rotation.T
    sep = reach - float(turned[:, 0].min()) + 1.05 * law.Rc
    pos, vel = np.zeros((2, dim)), np.zeros((2, dim))
    pos[1, 0], vel[:, 0] = sep, (0.5 * speed, -0.5 * speed)
    orientation = [0.0, turn] if dim == 2 else [[1.0, 0.0, 0.0, 0.0], [math.cos(turn / 2), 0.0, 0.0, math.sin(turn / 2)]]
    k = law.Kn * float(template.volume.max()) ** 2
    partners = max_partners(template.points, law.Rc, surfaces=1)
    duration = math.pi * math.sqrt(0.5 * body.mass / (partners * k))
    dt = duration / steps_per_contact
    system = RigidSystem.from_templates([template], [0, 0], pos, orientation, velocity=vel, dt=dt)
    model = ContactModel(rigid_contact_nodes(system), LawTable.uniform(law))
    record = {"active": 0, "min": 1.0}

    def force(x, v, t):
        f = np.zeros_like(x)
        st = model.forces(x, v, f)
        record["active"] = st.n_active
        record["min"] = min(record["min"], st.min_distance_ratio)
        return f

    system.set_force_fn(force)
    p0, e0 = system.momentum(), system.kinetic_energy()
    started, contact_steps, since_contact = False, 0, 0
    for _ in range(max_steps):
        system.step()
        since_contact += started
        if record["active"]:
            started = True
            contact_steps += 1
            if since_contact > STUCK_FACTOR * steps_per_contact:
                raise ValueError(f"two-grain collision at {speed:.4g} m/s: still in contact {STUCK_FACTOR} "
                                 f"times its estimated duration after the first touch {duration:.4g} s (the grains sink into each other: "
                                 f"contact too soft, Kn = {law.Kn:.4g}, Rc = {law.Rc:.4g} m): raise contact.Kn")
        elif started and system.v[0, 0] < system.v[1, 0]:
            break
        if system.x[0, 0] >= system.x[1, 0]:
            raise ValueError(f"two-grain collision at {speed:.4g} m/s: the grains passed through each other "
                             f"(contact too soft, Kn = {law.Kn:.4g}, Rc = {law.Rc:.4g} m): raise contact.Kn")
    else:
        raise ValueError(f"two-grain collision at {speed:.4g} m/s did not end in {max_steps} steps of {dt:.4g} s "
                         f"({'in contact' if started else 'no contact yet'}; Kn = {law.Kn:.4g}, Rc = {law.Rc:.4g} m, "
                         f"estimated contact duration {duration:.4g} s): change contact.Kn")
    v_after = system.v[0, 0] - system.v[1, 0]
    return Collision(restitution=-v_after / speed, energy_ratio=system.kinetic_energy() / e0,
                     momentum_error=float(np.linalg.norm(system.momentum() - p0)) / (body.mass * speed),
                     min_distance_ratio=record["min"], steps=system.steps, contact_steps=contact_steps, dt=dt)


def restitution_table(template, law: PairLaw, speed: float, zetas, **kwargs) -> list[dict]:
    """Measured e(zeta) beside Tsuji's linear-oscillator value, one row per damping ratio."""
    rows = []
    for z in zetas:  # one simulation per tabulated value
        col = two_grain_collision(template, replace(law, zeta=float(z)), speed, **kwargs)
        rows.append({"zeta": float(z), "restitution": col.restitution, "tsuji": tsuji_restitution(float(z)),
                     "contact_steps": col.contact_steps})
    return rows


def calibrate_zeta(target: float, template, law: PairLaw, speed: float, rtol: float = 2e-3,
                   max_iter: int = 20, **kwargs) -> tuple[float, float]:
    """Damping ratio giving the measured restitution ``target`` in a two-grain collision.

    Secant iteration on e(zeta) from Tsuji's value, kept inside a bracket (e decreases with zeta)
    and falling back to bisection.

    Returns
    -------
    zeta, restitution : float
        The calibrated ratio and the restitution measured with it.

    Raises
    ------
    ValueError
        When the undamped collision already rebounds with less than the target (the contact
        chatters or lets the grains through: no damping ratio reaches it), or when the
        iteration does not reach the target within ``rtol`` in ``max_iter`` steps; the message
        names the contact stiffness and the restitutions measured.
    """
    if not 0.0 < target <= 1.0:
        raise ValueError(f"calibrate_zeta: target restitution {target} must be in (0, 1]")

    def e_of(z: float) -> float:
        return two_grain_collision(template, replace(law, zeta=z), speed, **kwargs).restitution

    lo, hi = 0.0, None  # e(lo) >= target >= e(hi)
    z0 = tsuji_zeta(target)
    e_prev, z_prev = e_of(0.0), 0.0
    if abs(e_prev - target) <= rtol * target:
        return 0.0, e_prev
    if e_prev < target:
        raise ValueError(f"restitution {target:g} cannot be calibrated: the undamped two-grain collision already "
                         f"gives e = {e_prev:.4g} (Kn = {law.Kn:.4g}, Rc = {law.Rc:.4g} m, impact speed "
                         f"{speed:.4g} m/s): the contact is too stiff or too soft for these grains; change contact.Kn")
    z, e = z0, e_of(z0)
    for _ in range(max_iter):
        if abs(e - target) <= rtol * target:
            return z, e
        if e > target:
            lo = z
        else:
            hi = z
        slope = (e - e_prev) / (z - z_prev) if z != z_prev else 0.0
        z_new = z - (e - target) / slope if slope < 0 else math.nan
        upper = hi if hi is not None else 4.0 * max(z, 0.05)
        if not (lo < z_new < upper):
            z_new = 0.5 * (lo + upper) if hi is not None else min(2.0 * max(z, 0.05), upper)
        z_prev, e_prev = z, e
        z, e = z_new, e_of(z_new)
    if abs(e - target) <= rtol * target:
        return z, e
    raise ValueError(f"restitution {target:g} not calibrated in {max_iter} iterations: zeta = {z:.4g} gives "
                     f"e = {e:.4g} (Kn = {law.Kn:.4g}, Rc = {law.Rc:.4g} m, impact speed {speed:.4g} m/s); "
                     "e(zeta) is not monotone at this contact stiffness: change contact.Kn")
