"""Rigid transforms as 4x4 homogeneous matrices, batch-first.

Naming: ``T_A_B`` is the pose of frame B in frame A, so ``p_A = T_A_B @ p_B`` and
``T_A_C = T_A_B @ T_B_C``. Batches are plural (``T_W_Hs``, shape (n, 4, 4)).
Rotations are delegated to :class:`scipy.spatial.transform.Rotation`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from grasptrace.errors import GrasptraceError

__all__ = [
    "check_transform",
    "make_transform",
    "invert_transform",
    "apply_transform",
    "rotate_vectors",
    "transform_from_pos_quat_wxyz",
    "pos_quat_wxyz_from_transform",
    "rotation_angle",
    "rot_x",
    "rot_y",
    "rot_z",
]


def check_transform(T, *, name: str = "T", batch: bool = False, atol: float = 1e-5) -> np.ndarray:
    """Validate rigid transforms at a boundary (pytransform3d's ``check_transform``).

    Parameters
    ----------
    T : array_like, (4, 4), or (k, 4, 4) with ``batch``
    name : str
        How the error names the value (a key, an argument).
    batch : bool
        Accept a (4, 4) or a non-empty (k, 4, 4) array and return (k, 4, 4).
    atol : float
        Tolerance of the orthonormality and of the last row.

    Returns
    -------
    (4, 4) or (k, 4, 4) float
        A float copy.

    Raises
    ------
    GrasptraceError
        Naming ``name``: not numbers, the wrong shape, non-finite entries, a last row other
        than [0, 0, 0, 1], or a 3×3 part that is not a rotation (orthonormal, det +1).
    """
    try:
        A = np.array(T, dtype=float)
    except (TypeError, ValueError):
        raise GrasptraceError(f"{name}: expected a 4x4 array of numbers") from None
    if batch and A.shape == (4, 4):
        A = A[None]
    if (batch and (A.ndim != 3 or A.shape[1:] != (4, 4) or A.shape[0] == 0)) or (
        not batch and A.shape != (4, 4)
    ):
        want = "a (4, 4) or (k, 4, 4) pose array" if batch else "a 4x4 matrix"
        raise GrasptraceError(f"{name}: expected {want}, found shape {A.shape}")
    B = A.reshape(-1, 4, 4)
    which = ""
    if not np.isfinite(B).all():
        bad = ~np.all(np.isfinite(B), axis=(1, 2))
        problem = "expected finite numbers"
    elif not np.allclose(B[:, 3], [0, 0, 0, 1], atol=atol):
        bad = ~np.all(np.isclose(B[:, 3], [0, 0, 0, 1], atol=atol), axis=1)
        problem = f"last row must be [0, 0, 0, 1], found {B[np.argmax(bad), 3].tolist()}"
    else:
        R = B[:, :3, :3]
        ortho = np.abs(np.einsum("kji,kjl->kil", R, R) - np.eye(3)).max(axis=(1, 2))
        bad = (ortho > atol) | (np.linalg.det(R) < 0)
        problem = "the 3x3 part is not a rotation (a rigid transform: orthonormal, det +1)"
    if bad.any():
        if batch:
            which = f" ({int(bad.sum())} of {len(B)}; first: index {int(np.argmax(bad))})"
        raise GrasptraceError(f"{name}: {problem}{which}")
    return A


def make_transform(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Build homogeneous transforms from rotations and translations.

    Parameters
    ----------
    R : (..., 3, 3) float
        Rotation matrices.
    p : (..., 3) float
        Translations, metres.

    Returns
    -------
    T : (..., 4, 4) float
    """
    R = np.asarray(R, dtype=float)
    p = np.asarray(p, dtype=float)
    shape = np.broadcast_shapes(R.shape[:-2], p.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Invert rigid transforms exactly (transpose of the rotation), shape (..., 4, 4)."""
    T = np.asarray(T, dtype=float)
    R_inv = np.swapaxes(T[..., :3, :3], -1, -2)
    p_inv = -np.einsum("...ij,...j->...i", R_inv, T[..., :3, 3])
    return make_transform(R_inv, p_inv)


def apply_transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply transforms to points: ``p_A = T_A_B @ p_B``.

    Parameters
    ----------
    T : (4, 4) or (n, 4, 4) float
    points : (..., 3) float
        With a batch of transforms the leading axis of ``points`` must be n:
        (n, 3) or (n, k, 3).

    Returns
    -------
    (same shape as points) float
    """
    T = np.asarray(T, dtype=float)
    points = np.asarray(points, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    if T.ndim == 2:
        return points @ R.T + t
    if points.ndim == 2:
        return np.einsum("nij,nj->ni", R, points) + t
    return np.einsum("nij,nkj->nki", R, points) + t[:, None, :]


def rotate_vectors(T: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Rotate direction vectors by the rotation part of ``T`` (no translation)."""
    T = np.asarray(T, dtype=float)
    v = np.asarray(vectors, dtype=float)
    R = T[..., :3, :3]
    if T.ndim == 2:
        return v @ R.T
    if v.ndim == 2:
        return np.einsum("nij,nj->ni", R, v)
    return np.einsum("nij,nkj->nki", R, v)


def transform_from_pos_quat_wxyz(p: np.ndarray, q_wxyz: np.ndarray) -> np.ndarray:
    """Transforms from positions (..., 3) and unit quaternions (..., 4) in w, x, y, z order."""
    q = np.asarray(q_wxyz, dtype=float)
    R = Rotation.from_quat(q[..., [1, 2, 3, 0]]).as_matrix()
    return make_transform(R, p)


def pos_quat_wxyz_from_transform(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (..., 3) and quaternions (..., 4, w first, w >= 0) of transforms (..., 4, 4)."""
    T = np.asarray(T, dtype=float)
    q = Rotation.from_matrix(T[..., :3, :3]).as_quat()[..., [3, 0, 1, 2]]
    q = np.where(q[..., :1] < 0, -q, q)
    return T[..., :3, 3].copy(), q


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) of rotation matrices (..., 3, 3), robust near 0 and pi."""
    R = np.asarray(R, dtype=float)
    return Rotation.from_matrix(R).magnitude()


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def rot_x(angle: np.ndarray) -> np.ndarray:
    """Right-handed rotation about +x by ``angle`` (rad); shape angle.shape + (3, 3)."""
    return _axis_rotation(0, angle)


def rot_y(angle: np.ndarray) -> np.ndarray:
    """Right-handed rotation about +y by ``angle`` (rad); ``rot_y(f) @ x = (cos f, 0, -sin f)``."""
    return _axis_rotation(1, angle)


def rot_z(angle: np.ndarray) -> np.ndarray:
    """Right-handed rotation about +z by ``angle`` (rad); shape angle.shape + (3, 3)."""
    return _axis_rotation(2, angle)
