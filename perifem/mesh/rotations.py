"""Unit quaternions (w, x, y, z) and rotation matrices: products and conversions.

One convention for every module that turns grains in 3D (placements, packings, the rigid
integrators): a unit quaternion q rotates a vector r to q r q*, i.e. to R(q) r with the matrix of
:func:`quaternion_to_matrix`.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["quaternion_multiply", "quaternion_to_matrix", "matrix_to_quaternion", "matrix_quaternions"]


def quaternion_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p q of (n, 4) quaternions (w, x, y, z)."""
    pw, pv = p[:, :1], p[:, 1:]
    qw, qv = q[:, :1], q[:, 1:]
    w = pw * qw - np.sum(pv * qv, axis=1, keepdims=True)
    v = pw * qv + qw * pv + np.cross(pv, qv)
    return np.hstack([w, v])


def quaternion_to_matrix(q: np.ndarray, normalise: bool = True) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of quaternions (n, 4) = (w, x, y, z).

    Parameters
    ----------
    q : array-like (n, 4)
    normalise : bool
        Divide each quaternion by its norm first (quaternions as given, e.g. read from a
        placement file). The integrators pass False for the unit quaternions they keep
        normalised: dividing again would change the last bits of their trajectories.
    """
    q = np.asarray(q, float)
    if normalise:
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (4,) of a rotation matrix (3, 3) (Shepperd's method)."""
    t = np.trace(R)
    k = int(np.argmax([t, R[0, 0], R[1, 1], R[2, 2]]))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i, j, m = (k - 1), k % 3, (k + 1) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[m, m])
        q = np.zeros(4)
        q[0] = (R[m, j] - R[j, m]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + m] = (R[m, i] + R[i, m]) / s
        return q / np.linalg.norm(q)
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def matrix_quaternions(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternions (n, 4) = (w, x, y, z), w >= 0, of rotation matrices (n, 3, 3) (for output
    files: one sign per rotation)."""
    xyzw = Rotation.from_matrix(np.asarray(rotation, float)).as_quat()
    q = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)
