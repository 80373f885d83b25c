"""The result of a Pass-2 re-orientation, whichever method found it (analysis.md §4).

The paper's candidate search (:mod:`grasptrace.search`) and the tracker-error estimate
(:mod:`grasptrace.correction`) both return a :class:`Reorientation`; it lives apart from both so
that neither imports the other for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Reorientation"]


@dataclass(frozen=True)
class Reorientation:
    """Result of the Pass-2 search.

    Attributes
    ----------
    R : (3, 3) float
        Chosen rotation (in W, about the pivot).
    axis : (3,) float
        Its unit axis in W; zeros for the identity.
    angle_deg : float
        Its angle, degrees.
    T_W_correction : (4, 4) float
        The rotation about the pivot: corrected points are ``T_W_correction @ p_W``.
    cost_before, cost_after : float
        Weighted distance sum (m) in the measured and the chosen pose.
    penetration_before, penetration_after : float
        Deepest object point inside any segment (m, >= 0) in the measured and the chosen pose.
    feasible : bool
        Whether the chosen pose satisfies the penetration bound.
    n_feasible : int
        Number of feasible candidates.
    warnings : tuple of str
    candidate_index : int
        Index of the chosen candidate in :func:`grasptrace.rotations.candidate_set` order.
    cost_segments : (16,) bool
        Segments in the cost (surface distance <= cost_radius in the measured pose).
    distance_before, distance_after : (16,) float
        Each segment's least surface distance to the object (m) in the measured and the chosen
        pose; +inf for an invalid segment.
    n_evaluated : int
        (candidate, segment) pairs whose least distance was evaluated exactly (the rest were
        decided by bounds or certificates); the brute-force reference reports all valid pairs.
    penetration_bound : float
        The feasibility bound used, m: ``max_penetration``, or higher where no rotation up to
        ``squeeze_angle_deg`` met it (see :class:`SearchConfig`).
    """

    R: np.ndarray
    axis: np.ndarray
    angle_deg: float
    T_W_correction: np.ndarray
    cost_before: float
    cost_after: float
    penetration_before: float
    penetration_after: float
    feasible: bool
    n_feasible: int
    warnings: tuple[str, ...]
    candidate_index: int
    cost_segments: np.ndarray
    distance_before: np.ndarray
    distance_after: np.ndarray
    n_evaluated: int
    penetration_bound: float = 0.001
