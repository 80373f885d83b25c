"""Candidate rotations of the Pass-2 hand search (analysis.md section 4).

The paper's direct search rotates the hand about 80 axes, the face centres of a once-tessellated
icosahedron, by 1.15°, 2.30°, ... up to 60° (52 steps), plus the identity: 4,161 rotations.

Tessellation: every edge of the icosahedron is split at its midpoint and the midpoint is pushed
out to the unit sphere (the usual geodesic subdivision), so each of the 20 faces becomes 4; the
80 axes are the centroids of those faces, projected to the unit sphere. The icosahedron is
centrally symmetric and so is its subdivision: the axes come in 40 antipodal pairs, and a
rotation by θ about −u is the rotation by −θ about u, so the set holds ±θ about 40 lines.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from grasptrace.errors import ConfigError

__all__ = [
    "CandidateRotations",
    "icosahedron_face_axes",
    "candidate_set",
    "candidate_rotations",
    "axis_angle_matrices",
]


@dataclass(frozen=True)
class CandidateRotations:
    """The candidate rotations with their axes and angles.

    Attributes
    ----------
    R : (N, 3, 3) float
        Rotation matrices; ``R[0]`` is the identity, then axis-major: candidate
        ``1 + i * n_steps + (k - 1)`` is the rotation by ``k * step`` about ``axes[i]``.
    axis : (N, 3) float
        Unit rotation axis of each candidate; zeros for the identity.
    angle : (N,) float
        Rotation angle, rad (0 for the identity).
    axis_index : (N,) int
        Index into ``axes`` (-1 for the identity).
    step_index : (N,) int
        k, the number of steps (0 for the identity).
    axes : (n_axes, 3) float
        The distinct axes.
    step : float
        Angular step, rad.
    n_steps : int
        Steps per axis.
    """

    R: np.ndarray
    axis: np.ndarray
    angle: np.ndarray
    axis_index: np.ndarray
    step_index: np.ndarray
    axes: np.ndarray
    step: float
    n_steps: int

    def __len__(self) -> int:
        return self.R.shape[0]


def _icosahedron() -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    """Unit vertices (12, 3) and the 20 faces (vertex index triples) of an icosahedron."""
    phi = (1.0 + np.sqrt(5.0)) / 2.0
    v = []
    for s1, s2 in itertools.product((-1.0, 1.0), repeat=2):
        v += [(0.0, s1, s2 * phi), (s1, s2 * phi, 0.0), (s2 * phi, 0.0, s1)]
    verts = np.array(v)
    # Edges have length 2 before normalisation; the faces are the triangles of edges.
    d = np.linalg.norm(verts[:, None] - verts[None], axis=-1)
    edge = np.abs(d - 2.0) < 1e-9
    faces = [
        (i, j, k)
        for i, j, k in itertools.combinations(range(12), 3)
        if edge[i, j] and edge[j, k] and edge[i, k]
    ]
    return verts / np.linalg.norm(verts, axis=1, keepdims=True), faces


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@lru_cache(maxsize=1)
def _face_axes_cached() -> np.ndarray:
    verts, faces = _icosahedron()
    centres = []
    for i, j, k in faces:
        a, b, c = verts[i], verts[j], verts[k]
        ab, bc, ca = _unit(a + b), _unit(b + c), _unit(c + a)
        for tri in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)):
            centres.append(_unit(tri[0] + tri[1] + tri[2]))
    axes = np.array(centres)
    axes.setflags(write=False)
    return axes


def icosahedron_face_axes() -> np.ndarray:
    """The 80 unit axes through the face centres of a once-tessellated icosahedron.

    Returns
    -------
    axes : (80, 3) float
        Unit vectors, 40 antipodal pairs (order fixed: 4 sub-faces per original face).
    """
    return _face_axes_cached().copy()


def axis_angle_matrices(axes: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices (Rodrigues) about unit ``axes`` (..., 3) by ``angles`` (...) rad."""
    u = np.asarray(axes, dtype=float)
    t = np.asarray(angles, dtype=float)
    c, s = np.cos(t)[..., None, None], np.sin(t)[..., None, None]
    K = np.zeros(u.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -u[..., 2], u[..., 1]
    K[..., 1, 0], K[..., 1, 2] = u[..., 2], -u[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -u[..., 1], u[..., 0]
    uuT = u[..., :, None] * u[..., None, :]
    return c * np.eye(3) + s * K + (1.0 - c) * uuT


@lru_cache(maxsize=8)
def _candidate_set_cached(step_deg: float, max_deg: float) -> CandidateRotations:
    # The small tolerance keeps 52 * 1.15 = 59.8 and exact multiples such as 60 / 1.2 inclusive.
    n_steps = int(np.floor(max_deg / step_deg + 1e-9))
    axes = _face_axes_cached()
    step = np.deg2rad(step_deg)
    k = np.arange(1, n_steps + 1)
    axis_index = np.concatenate([[-1], np.repeat(np.arange(len(axes)), n_steps)])
    step_index = np.concatenate([[0], np.tile(k, len(axes))])
    angle = step_index * step
    axis = np.zeros((len(axis_index), 3))
    axis[1:] = axes[axis_index[1:]]
    R = np.empty((len(axis_index), 3, 3))
    R[0] = np.eye(3)
    R[1:] = axis_angle_matrices(axis[1:], angle[1:])
    for arr in (R, axis, angle, axis_index, step_index):
        arr.setflags(write=False)
    return CandidateRotations(R, axis, angle, axis_index, step_index, axes, step, n_steps)


def candidate_set(step_deg: float = 1.15, max_deg: float = 60.0) -> CandidateRotations:
    """The identity and every rotation by ``k * step_deg`` (k = 1 .. floor(max/step)) about
    each of the 80 icosahedral axes.

    Parameters
    ----------
    step_deg : float
        Angular step, degrees (paper: 1.15).
    max_deg : float
        Largest rotation, degrees (paper: 60; 52 * 1.15 = 59.8).

    Returns
    -------
    CandidateRotations
        Read-only arrays, shared between calls (cached).
    """
    if not (np.isfinite(step_deg) and step_deg > 0):
        raise ConfigError(f"step_deg must be a positive number of degrees, found {step_deg!r}")
    if not (np.isfinite(max_deg) and 0 < max_deg <= 180.0):
        raise ConfigError(f"max_deg must be in (0, 180] degrees, found {max_deg!r}")
    return _candidate_set_cached(float(step_deg), float(max_deg))


def candidate_rotations(step_deg: float = 1.15, max_deg: float = 60.0) -> np.ndarray:
    """Candidate rotation matrices (1 + 80 * 52 = 4161 for the defaults), identity first.

    Parameters
    ----------
    step_deg, max_deg : float
        See :func:`candidate_set`.

    Returns
    -------
    R : (N, 3, 3) float
        A fresh copy; see :class:`CandidateRotations` for the order.
    """
    return candidate_set(step_deg, max_deg).R.copy()
