"""Pull-out resistance of one grain from its force-displacement record.

A grain pulled at constant speed v along a unit direction u (a kinematic body: it keeps its
velocity whatever the forces) feels the contact force F(t) of its neighbours and walls. The
resistance is R(t) = -F(t) . u (what the puller must supply, the grain's weight aside), at the
pull distance s = v t. Reported: the peak resistance max R, the distance where it occurs, and the
work W = integral of R ds (trapezoidal rule over the recorded samples; negative resistance, a
push along u, counts negatively).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PullOut:
    """Pull-out resistance of one grain.

    Attributes
    ----------
    peak : float
        Largest resistance (N; N per unit thickness in 2D).
    peak_distance : float
        Pull distance at the peak (m).
    work : float
        Work done against the resistance over the record (J; J per unit thickness in 2D).
    distance : float
        Pull distance covered by the record (m).
    """

    peak: float
    peak_distance: float
    work: float
    distance: float


def pullout_resistance(time: np.ndarray, force: np.ndarray, velocity) -> PullOut:
    """Peak and work of the resistance from a record of the force on the pulled grain.

    Parameters
    ----------
    time : ndarray, shape (m,)
        Times (s) of the samples, increasing, from the start of the pull (t = 0 at s = 0).
    force : ndarray, shape (m, dim)
        Force (N) exerted on the pulled grain by the others and the walls at those times (e.g. a
        time average over each output interval, as ``walls.csv`` records for kinematic bodies).
    velocity : (dim,) array-like
        The grain's constant velocity (m/s), non-zero.

    Returns
    -------
    PullOut
    """
    t = np.asarray(time, float)
    f = np.asarray(force, float)
    v = np.asarray(velocity, float)
    speed = float(np.linalg.norm(v))
    if not speed > 0:
        raise ValueError(f"velocity {velocity!r} must be non-zero")
    if f.ndim != 2 or f.shape != (len(t), len(v)) or len(t) < 1:
        raise ValueError(f"force has shape {f.shape}; expected ({len(t)}, {len(v)}), one row per time")
    if np.any(np.diff(t) <= 0):
        raise ValueError("time must increase")
    s = speed * t
    r = -f @ (v / speed)
    k = int(np.argmax(r))
    work = float(np.sum(0.5 * (r[1:] + r[:-1]) * np.diff(s))) if len(t) > 1 else 0.0
    return PullOut(float(r[k]), float(s[k]), work, float(s[-1] - s[0]))
