r"""Critical time step of rigid grains from the contact springs acting on them now.

Otsubo, O'Sullivan and Shire (2017) show that the critical step of central differences in a
granular packing depends on the grain mass, the largest contact stiffness and the largest
coordination number: it is set by the stiffest grain's own contacts, not by the worst pair of
meshes. This module bounds the largest frequency of the rigid-body system from the springs it has.

Derivation (SI units throughout; in 2D every mass, stiffness and force is per unit thickness).
Body *b* has generalized coordinates :math:`q_b = (x, \theta)` (2D, 3 dofs) or
:math:`(x, \phi)` (3D, 6 dofs, small rotations about its principal axes) and the mass matrix
:math:`M_b = \mathrm{diag}(m, m, I)` or :math:`\mathrm{diag}(m, m, m, I_1, I_2, I_3)` (kg, kg m^2).
A point of the body at lever :math:`r` (m) from the centroid moves by :math:`G(r) q_b`,
:math:`G(r) = [\,\mathbb 1 \;\; -[r]_\times]` (2D: rows :math:`(1, 0, -r_y)`, :math:`(0, 1, r_x)`).
A contact spring *c* between a point of body *a* and one of body *b* (or a wall) stores
:math:`\tfrac12 u^T S u` with :math:`u = G(r_a) q_a - G(r_b) q_b`; its normal stiffness *k*
(N/m) and tangential :math:`\kappa k` give :math:`S \preceq k' \mathbb 1`,
:math:`k' = k\max(1, \kappa)` (:math:`\kappa = 0` without friction). For any :math:`s > 0`,
:math:`u^T S u \le (1+s)\,u_a^T S u_a + (1 + 1/s)\,u_b^T S u_b`. With
:math:`s = w_b / w_a`, :math:`w = \lambda_{max}(G M^{-1} G^T) \le 1/m + |r|^2/I_{min}` (1/kg, the
inverse effective mass of the body at that point; 0 for a fixed body or a wall), the stiffness
matrix of the whole system is bounded by the block-diagonal one

.. math::  A_b = \sum_{c \ni b} k'_c\,\frac{w_a + w_b}{w_b}\, G(r_c)^T G(r_c),

so (the Rayleigh quotient of a block-diagonal matrix is at most that of its largest block)

.. math::  \omega_{max}^2 \le \max_b \lambda_{max}\big(M_b^{-1/2} A_b M_b^{-1/2}\big)
   \quad [\mathrm{rad^2/s^2}].

For one contact between two bodies it gives :math:`\omega^2 = k'/m_{eff}`,
:math:`1/m_{eff} = w_a + w_b` (the contact stiffness over the effective mass of the two grains at
the contact point; exact for parallel levers), and for a grain on a wall the exact largest
eigenvalue of its springs; a grain with several contacts gets the largest eigenvalue of its own
contacts together, the coordination of Otsubo et al. The dashpots
(coefficient :math:`c = 2\zeta\sqrt{k\,m_{node}}` and :math:`\sqrt\kappa` of it tangentially,
N s/m) give in the same way :math:`\gamma \ge 2\zeta_{mode}\,\omega_{mode}` (1/s) for every mode.
The central-difference limit of a damped oscillator,
:math:`\Delta t_c = (2/\omega)(\sqrt{1+\zeta^2}-\zeta) = 2/(\sqrt{\omega^2 + \gamma^2/4} + \gamma/2)`,
decreases in both :math:`\omega` and :math:`\gamma`, so the two bounds give a step below the
critical one of every mode (for springs that do not switch on or off within the step: the
safety factor covers that).

Per-pair normals (the tighter bound). A contact pair's spring is not isotropic: the normal spring
*k* acts along the pair's unit normal *n*, the tangential one :math:`\kappa k` across it,
:math:`S = k\,n n^T + \kappa k\,(\mathbb 1 - n n^T)` (the geometric term of a compressed central
spring, :math:`-k\,\delta/r\,(\mathbb 1 - n n^T)`, is negative semidefinite and left out: the
stiffness stays bounded from above). Write :math:`S = S_n + S_t` with
:math:`S_n = (1-\kappa)^+ k\,n n^T` and :math:`S_t = \kappa k\,\mathbb 1` (equal to *S* for
:math:`\kappa \le 1`, above it otherwise); the splitting inequality holds for each part with its
own *s*. The normal part, with the row :math:`J = n^T G(r)` (2D
:math:`(n_x, n_y, r_x n_y - r_y n_x)`, 3D :math:`(n, r\times n)`), gives the end the block
:math:`(1-\kappa)^+ k\,\frac{w_{n,a} + w_{n,b}}{w_{n,a}}\,J^T J` with the inverse effective masses
along the normal, :math:`w_n = J M^{-1} J^T = 1/m + (r\times n)^T I^{-1} (r\times n)` (exact, not
bounded); the tangential part the isotropic block above with :math:`\kappa k` and the bounds *w*.
A frictionless pair (:math:`\kappa = 0`) is a rank-1 spring, and the bound of one pair is then
exact for any levers; a grain with several contacts sums rank-1 terms along their own normals
instead of isotropic ones. The dashpot tensor is :math:`c\,n n^T + \sqrt\kappa\, c\,(\mathbb 1 -
n n^T)`, split in the same way with :math:`\sqrt\kappa`. Normals and levers are those of the
state the bound is made in.
"""
from __future__ import annotations

import numpy as np

__all__ = ["ContactEnds", "critical_step", "inverse_effective_mass", "normal_inverse_mass"]


def inverse_effective_mass(mass: np.ndarray, inertia: np.ndarray, lever: np.ndarray,
                           fixed: np.ndarray | None = None) -> np.ndarray:
    """Bound w = 1/m + |r|^2/I_min (1/kg) of the inverse effective mass at points of bodies.

    Parameters
    ----------
    mass : ndarray (n,)
        Mass of each point's body (kg).
    inertia : ndarray (n,) or (n, 3)
        Its polar moment (2D) or principal moments (3D) (kg m^2).
    lever : ndarray (n, dim)
        Point offsets from the body centroid (m).
    fixed : ndarray (n,), bool, optional
        Points of bodies held at rest (w = 0).
    """
    i_min = inertia if np.ndim(inertia) == 1 else np.min(inertia, axis=1)
    w = 1.0 / mass + np.einsum("nd,nd->n", lever, lever) / i_min
    return np.where(fixed, 0.0, w) if fixed is not None else w


def _normal_row(lever: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """J = n^T G(r) (e, 3) in 2D, (e, 6) in 3D: the normal displacement per body dof."""
    if lever.shape[1] == 2:
        return np.column_stack([normal, lever[:, 0] * normal[:, 1] - lever[:, 1] * normal[:, 0]])
    return np.hstack([normal, np.cross(lever, normal)])


def normal_inverse_mass(mass: np.ndarray, inertia: np.ndarray, lever: np.ndarray, normal: np.ndarray,
                        fixed: np.ndarray | None = None) -> np.ndarray:
    """Inverse effective mass along a direction, w_n = 1/m + (r x n)^T I^-1 (r x n) (1/kg; exact):
    the arguments of :func:`inverse_effective_mass` and the unit directions ``normal`` (n, dim),
    with ``lever`` in the body's principal frame (2D: any body frame)."""
    turn = _normal_row(lever, normal)[:, lever.shape[1]:]
    w = 1.0 / mass + np.einsum("nd,nd->n", turn, turn / np.reshape(inertia, (len(mass), -1)))
    return np.where(fixed, 0.0, w) if fixed is not None else w


class ContactEnds:
    """The springs of one side of each contact: the body they act on and where.

    Parameters
    ----------
    body : ndarray (e,), int
        Body (local index) of each end.
    lever : ndarray (e, dim)
        Lever arm of the end in the body's principal frame (2D: any body frame) (m).
    stiffness, damping : ndarray (e,)
        Without ``normal``: bounds k' (N/m) and c' (N s/m) of the spring and dashpot tensors of the
        end's contact. With ``normal``: the normal spring k and dashpot c.
    w_self, w_other : ndarray (e,)
        Inverse effective masses (1/kg) of the end's body and of the other side at the contact
        (0 for a wall or a fixed body): bounds (:func:`inverse_effective_mass`) without
        ``normal``, along the normal (:func:`normal_inverse_mass`) with it.
    normal : ndarray (e, dim), optional
        Unit normal of the contact in the end's body frame (the frame of ``lever``): the spring
        is k n n^T + kappa k (1 - n n^T) (module docstring), ``w_self`` and ``w_other`` are along
        the normal.
    tangential : ndarray (e,), optional
        kappa, tangential over normal stiffness (0 without friction); with ``normal`` only.
    w_tangential : tuple of two ndarray (e,), optional
        The bounds (:func:`inverse_effective_mass`) of the end's body and of the other side, the
        split of the tangential part; needed where ``tangential`` > 0.
    """

    def __init__(self, body: np.ndarray, lever: np.ndarray, stiffness: np.ndarray, damping: np.ndarray,
                 w_self: np.ndarray, w_other: np.ndarray, normal: np.ndarray | None = None,
                 tangential: np.ndarray | None = None,
                 w_tangential: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        free = w_self > 0  # ends on fixed bodies carry no dof
        self.body, self.lever = np.asarray(body)[free], np.asarray(lever, float)[free]
        k, c = np.asarray(stiffness, float)[free], np.asarray(damping, float)[free]
        share = (w_self[free] + w_other[free]) / w_self[free]
        if normal is None:  # isotropic: the whole of k', c' on G^T G
            self.k_iso, self.c_iso = k * share, c * share
            self.row, self.k_row, self.c_row = None, np.zeros(len(k)), np.zeros(len(k))
            return
        kappa = np.zeros(len(k)) if tangential is None else np.asarray(tangential, float)[free]
        root = np.sqrt(kappa)
        if w_tangential is None:
            if np.any(kappa > 0):
                raise ValueError("ContactEnds: w_tangential is needed for ends with tangential > 0")
            share_t = np.zeros(len(k))
        else:
            ws, wo = (np.asarray(w, float)[free] for w in w_tangential)
            share_t = np.where(kappa > 0, (ws + wo) / np.where(ws > 0, ws, 1.0), 0.0)
        self.k_iso, self.c_iso = kappa * k * share_t, root * c * share_t
        self.row = _normal_row(self.lever, np.asarray(normal, float)[free])
        self.k_row = np.maximum(1.0 - kappa, 0.0) * k * share
        self.c_row = np.maximum(1.0 - root, 0.0) * c * share

    @staticmethod
    def concatenate(parts: list["ContactEnds"]) -> "ContactEnds":
        """All ends of ``parts`` in one set."""
        out = ContactEnds.__new__(ContactEnds)
        for f in ("body", "lever", "k_iso", "c_iso", "k_row", "c_row"):
            setattr(out, f, np.concatenate([getattr(p, f) for p in parts]))
        rows = [p.row if p.row is not None else np.zeros((len(p.body), 3 * p.lever.shape[1] - 3))
                for p in parts]
        out.row = np.concatenate(rows) if any(p.row is not None for p in parts) else None
        return out


def _body_sums(body: np.ndarray, cols: np.ndarray, nb: int) -> np.ndarray:
    """Per-body sums (nb, m) of the rows of ``cols`` (e, m)."""
    m = cols.shape[1]
    idx = body[:, None] * m + np.arange(m)[None, :]
    return np.bincount(idx.ravel(), weights=cols.ravel(), minlength=nb * m).reshape(nb, m)


def _largest_eigenvalues(mass: np.ndarray, inertia: np.ndarray, ends: ContactEnds) -> np.ndarray:
    """Per body (rows) and for the spring and the dashpot weights (columns): lambda_max(M^-1/2 A M^-1/2),
    A = sum over the body's ends of weight G^T G plus the normal weight J^T J (1/s^2 for the springs,
    1/s for the dashpots)."""
    nb, dim = len(mass), ends.lever.shape[1]
    r = ends.lever
    iu = np.triu_indices(dim)
    feats = [r[:, d] for d in range(dim)] + [r[:, d] * r[:, e] for d, e in zip(*iu)]  # r, r r^T (upper)
    cols = [w * f for w in (ends.k_iso, ends.c_iso) for f in [1.0, *feats]]
    sums = _body_sums(ends.body, np.column_stack(cols), nb)
    sums = sums.reshape(2 * nb, len(cols) // 2)  # rows: (body, springs), (body, dashpots)
    k0, k1 = sums[:, 0], sums[:, 1:1 + dim]
    k2 = np.zeros((2 * nb, dim, dim))
    k2[:, iu[0], iu[1]] = sums[:, 1 + dim:]
    k2[:, iu[1], iu[0]] = sums[:, 1 + dim:]
    n = len(k0)
    if dim == 2:
        A = np.zeros((n, 3, 3))
        A[:, 0, 0] = A[:, 1, 1] = k0
        A[:, 0, 2] = A[:, 2, 0] = -k1[:, 1]
        A[:, 1, 2] = A[:, 2, 1] = k1[:, 0]
        A[:, 2, 2] = k2[:, 0, 0] + k2[:, 1, 1]
        scale = 1.0 / np.sqrt(np.column_stack([mass, mass, inertia]))
    else:
        cross = np.zeros((n, 3, 3))  # [k1]_x
        cross[:, 0, 1], cross[:, 0, 2], cross[:, 1, 2] = -k1[:, 2], k1[:, 1], -k1[:, 0]
        cross -= np.transpose(cross, (0, 2, 1))
        A = np.zeros((n, 6, 6))
        A[:, :3, :3] = k0[:, None, None] * np.eye(3)
        A[:, :3, 3:] = -cross
        A[:, 3:, :3] = cross
        A[:, 3:, 3:] = np.trace(k2, axis1=1, axis2=2)[:, None, None] * np.eye(3) - k2
        scale = 1.0 / np.sqrt(np.column_stack([mass, mass, mass, inertia]))
    if ends.row is not None:  # the normal parts: sum of weight J^T J (upper triangle)
        J = ends.row
        ju = np.triu_indices(J.shape[1])
        outer = J[:, ju[0]] * J[:, ju[1]]
        rows = _body_sums(ends.body, np.hstack([ends.k_row[:, None] * outer, ends.c_row[:, None] * outer]), nb)
        rows = rows.reshape(2 * nb, -1)
        A[:, ju[0], ju[1]] += rows
        off = ju[0] != ju[1]
        A[:, ju[1][off], ju[0][off]] += rows[:, off]
    scale = np.repeat(scale, 2, axis=0)
    A *= scale[:, :, None] * scale[:, None, :]
    return np.linalg.eigvalsh(A)[:, -1].reshape(nb, 2)


def critical_step(mass: np.ndarray, inertia: np.ndarray, ends: ContactEnds) -> tuple[np.ndarray, np.ndarray]:
    """Per body: the damped central-difference limit (s; inf without springs) and the bound of
    omega (rad/s), from the springs and dashpots of ``ends`` (module docstring).

    Parameters
    ----------
    mass : ndarray (N,)
        Body masses (kg).
    inertia : ndarray (N,) or (N, 3)
        Polar (2D) or principal (3D) moments of inertia (kg m^2).
    ends : ContactEnds
    """
    nb = len(mass)
    if len(ends.body) == 0:
        return np.full(nb, np.inf), np.zeros(nb)
    omega2, gamma = np.maximum(_largest_eigenvalues(mass, inertia, ends), 0.0).T
    denom = np.sqrt(omega2 + 0.25 * gamma**2) + 0.5 * gamma
    return np.where(denom > 0, 2.0 / np.where(denom > 0, denom, 1.0), np.inf), np.sqrt(omega2)
