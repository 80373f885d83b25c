"""Coulomb friction cones at contacts, and whether contacts can bear an object's weight.

A contact pushes into the object along its inward normal ``-n`` and, by Coulomb friction of
coefficient ``mu``, along any direction within the cone of half-angle ``atan(mu)`` about it.
The cones are linearised as pyramids of ``edges`` sides: unit inward normal plus ``mu`` times
``edges`` tangent directions spread evenly about it. Used by the robot grasps' quality
(:mod:`grasptrace.robot`), by Pass 2's test of a lifted object (:mod:`grasptrace.grasp`) and by
the simulator's people, who lift only what their contacts can hold.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

__all__ = ["bears_weight", "cone_edges"]


def cone_edges(normals, *, friction: float, edges: int = 8) -> np.ndarray:
    """Edge directions of the contacts' linearised friction cones.

    Parameters
    ----------
    normals : (k, 3) float
        Outward normals of the object at the contacts (any length > 0).
    friction : float
        Coulomb coefficient (>= 0).
    edges : int
        Sides of each pyramid (>= 3).

    Returns
    -------
    (k, edges, 3) float
        ``-n + friction (cos a t1 + sin a t2)`` for ``a = 2 pi j / edges``, with ``n`` the unit
        normal and ``t1, t2`` unit tangents: the force directions with a unit normal part.
    """
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    a = 2 * np.pi * np.arange(edges) / edges
    return -n[:, None, :] + friction * (
        np.cos(a)[None, :, None] * t1[:, None, :] + np.sin(a)[None, :, None] * t2[:, None, :]
    )


def bears_weight(normals, up, *, friction: float, edges: int = 8) -> bool:
    """Whether contacts can hold an object up against its weight (force balance only).

    True when some non-negative combination of forces in the contacts' friction cones points
    along ``up``: the necessary condition for holding a lifted object still (torques are not
    asked about). One contact pushing from the side or from above cannot; two opposed contacts
    can, by friction; a finger hooked under a handle can.

    Parameters
    ----------
    normals : (k, 3) float
        Outward object normals at the contacts; k = 0 bears nothing.
    up : (3,) float
        The upward direction (against gravity), any length > 0.
    friction, edges
        As for :func:`cone_edges`.

    Returns
    -------
    bool
    """
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    if len(n) == 0:
        return False
    u = np.asarray(up, dtype=float)
    u = u / np.linalg.norm(u)
    G = cone_edges(n, friction=friction, edges=edges).reshape(-1, 3)
    _, residual = nnls(G.T, u)  # least |G^T x - up| over x >= 0: zero iff up is in the cone
    return bool(residual < 1e-6)
