"""The grasp taxonomy of the contact web (analysis.md §4, table of leaves).

A grasp is volar (the palm touches: power grasps) or non-volar (precision grasps) [paper, lit].
Each rule of the table is a small function returning whether it holds and a sentence with the
numbers that decided it; :func:`classify_grasp` runs them top to bottom and records that
decision path.

Decision order (analysis.md §4):

1. nothing touches → ``none``;
2. palm touches → ``volar``: smallest eigenvalue of Σ n nᵀ below
   ``cylindrical_eigenvalue_ratio``·trace → cylindrical (type 2 when the thumb touches, else
   type 1), otherwise spherical;
3. no palm, thumb touches: only distal segments touch → fingertip grasp with n = N0 digits,
   prismatic (always for n = 2) or circular (tripod for 3, disc for ≥ 4), whichever shape fits
   with the smaller error; otherwise lateral pinch, then prismatic pinch;
4. no palm, no thumb: ≥ ``hook_min_fingers`` fingers touching with non-distal segments → hook;
5. anything else → ``unknown``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grasptrace.contacts import ContactWeb, contact_on_side, digit_of, digits_touching, touches
from grasptrace.errors import ConfigError, GrasptraceError
from grasptrace.fingers import VirtualFingers
from grasptrace.hand import HandSegments

__all__ = [
    "LEAVES",
    "CircleFit",
    "GraspLabel",
    "TaxonomyConfig",
    "circle_fit_in_plane",
    "circular_error",
    "classify_grasp",
    "contact_spread",
    "normal_eigenvalue_ratio",
    "prismatic_error",
    "rule_cylindrical",
    "rule_hook",
    "rule_lateral_pinch",
    "rule_only_distal",
    "rule_palm_touches",
    "rule_prismatic_over_circular",
    "rule_thumb_touches",
]

#: Leaf id → (name, grasp class). Volar grasps are power grasps, non-volar precision [paper].
LEAVES: dict[str, tuple[str, str | None]] = {
    "volar.cylindrical.type1": ("cylindrical power grasp, thumb off the object", "power"),
    "volar.cylindrical.type2": ("'coal-hammer' cylindrical power grasp", "power"),
    "volar.spherical": ("spherical power grasp", "power"),
    "nonvolar.fingertip.prismatic.2": ("pinch (2-finger prismatic precision grasp)", "precision"),
    "nonvolar.fingertip.prismatic.3": ("3-finger prismatic precision grasp", "precision"),
    "nonvolar.fingertip.prismatic.4": ("4-finger prismatic precision grasp", "precision"),
    "nonvolar.fingertip.prismatic.5": ("5-finger prismatic precision grasp", "precision"),
    "nonvolar.fingertip.circular.tripod": ("tripod", "precision"),
    "nonvolar.fingertip.circular.disc": ("disc (circular precision grasp)", "precision"),
    "nonvolar.composite.prismatic_pinch": ("prismatic pinch (composite)", "precision"),
    "nonvolar.composite.lateral_pinch": ("lateral pinch", "precision"),
    "nonvolar.composite.hook": ("hook", "precision"),
    "none": ("no grasp", None),
    "unknown": ("touches, but no rule fits", None),
}

_DISTAL = frozenset(("thumb_dist", "index_dist", "middle_dist", "ring_dist", "little_dist"))
_THUMB = ("thumb_mc", "thumb_prox", "thumb_dist")
#: Below this the in-plane part of a normal has no direction (normal along the plane's normal).
_TINY = 1e-9
#: Kasa circle fits whose design matrix is worse conditioned than this are degenerate
#: (contacts on a line).
_MAX_CONDITION = 1e9


@dataclass(frozen=True)
class TaxonomyConfig:
    """Thresholds of the taxonomy rules (all [ours] where analysis.md says so).

    Attributes
    ----------
    cylindrical_eigenvalue_ratio : float
        Volar grasps are cylindrical when the smallest eigenvalue of Σ n nᵀ over the contact
        normals is below this fraction of its trace [ours], default 0.06.
    volar_min_digits : int
        Digits that must touch besides the palm for a volar grasp; a palm alone on the object
        is not a grasp [ours: analysis.md is silent], default 1.
    min_pinch_digits : int
        Digits that must touch for a fingertip grasp or a prismatic pinch (a pinch opposes the
        thumb to at least one finger) [ours], default 2.
    hook_min_fingers : int
        Non-thumb fingers touching with non-distal segments needed for a hook [ours],
        default 2.
    shape_tie_margin : float
        Where the prismatic and the circular errors of a fingertip grasp (n >= 3) differ by at
        most this, the shape is decided by a second criterion, the contacts' spread around
        the fitted circle (:func:`contact_spread`) [ours: 0.05. Both errors are in [0, 2];
        three fingertips on a cap's top face make both exactly 1.000, and a millimetre of
        localization then flipped the label; the spread tells a ring of contacts (circular)
        from two opposed sides (prismatic) whatever the normals]. 0 keeps the first criterion
        alone (ties to prismatic).
    """

    cylindrical_eigenvalue_ratio: float = 0.06
    volar_min_digits: int = 1
    min_pinch_digits: int = 2
    hook_min_fingers: int = 2
    shape_tie_margin: float = 0.05

    def __post_init__(self) -> None:
        if not 0.0 < self.cylindrical_eigenvalue_ratio < 1.0 / 3.0:
            raise ConfigError(
                "TaxonomyConfig.cylindrical_eigenvalue_ratio must be in (0, 1/3) (the smallest "
                "eigenvalue is at most a third of the trace), "
                f"got {self.cylindrical_eigenvalue_ratio}"
            )
        for name in ("volar_min_digits", "min_pinch_digits", "hook_min_fingers"):
            value = getattr(self, name)
            if not 0 <= value <= 5:
                raise ConfigError(f"TaxonomyConfig.{name} must be in 0..5, got {value}")
        if not (math.isfinite(self.shape_tie_margin) and 0.0 <= self.shape_tie_margin <= 2.0):
            raise ConfigError(
                f"TaxonomyConfig.shape_tie_margin must be in [0, 2], got {self.shape_tie_margin}"
            )


@dataclass(frozen=True)
class GraspLabel:
    """A leaf of the taxonomy with the path that led to it.

    Attributes
    ----------
    id : str
        Leaf id (a key of :data:`LEAVES`).
    name : str
        Human name of the leaf.
    grasp_class : str or None
        ``"power"`` (volar), ``"precision"`` (non-volar) or None (``none``, ``unknown``).
    path : tuple of str
        Each rule tried and its outcome, with the numbers that decided it.
    warnings : tuple of str
    confidence : float
        The margin to the next rule, in [0, 1]: the smallest of the decisions' margins along
        the path, each relative to its own threshold and clipped at 1 [ours]. A segment at
        surface distance d with tolerance tol counts ``|d - tol| / tol`` (every valid segment
        can change the label by touching or not), the volar eigenvalue ratio
        ``|ratio - limit| / limit``, the fingertip shape ``|prismatic - circular error|`` (or,
        within ``shape_tie_margin``, the second criterion's relative margin). 1 when no
        decision was near a threshold; near 0, a small change of the hand or the object moves
        the grasp to another leaf.
    confidence_rule : str
        Which decision gave the confidence (empty when 1 without a decision).
    """

    id: str
    name: str
    grasp_class: str | None
    path: tuple[str, ...]
    warnings: tuple[str, ...] = ()
    confidence: float = 1.0
    confidence_rule: str = ""

    def to_json(self) -> dict:
        """``{"id", "class", "name", "decision_path", "confidence", "confidence_rule"}`` of the
        task.json grasp block (§7)."""
        return {
            "id": self.id,
            "class": self.grasp_class,
            "name": self.name,
            "decision_path": list(self.path),
            "confidence": float(self.confidence),
            "confidence_rule": self.confidence_rule,
        }


def _label(
    leaf: str, path: list[str], warnings: list[str], margins: list[tuple[float, str]] | None = None
) -> GraspLabel:
    name, grasp_class = LEAVES[leaf]
    value, rule = min(margins or [(1.0, "")], key=lambda m: m[0])
    return GraspLabel(
        leaf, name, grasp_class, tuple(path), tuple(warnings), float(min(max(value, 0.0), 1.0)),
        rule,
    )  # fmt: skip


def _contact_margin(web: ContactWeb) -> list[tuple[float, str]]:
    """The segment nearest the contact tolerance, as a (relative margin, sentence) pair."""
    if web.distances is None:
        return []
    d = np.asarray(web.distances, dtype=float)
    ok = np.isfinite(d)
    if not ok.any() or not web.tolerance > 0:
        return []
    rel = np.where(ok, np.abs(d - web.tolerance) / web.tolerance, np.inf)
    i = int(np.argmin(rel))
    from grasptrace.hand import SEGMENT_NAMES

    return [(
        float(min(rel[i], 1.0)),
        f"{SEGMENT_NAMES[i]} at {d[i] * 1000:.1f} mm from the object, contact tolerance "
        f"{web.tolerance * 1000:.1f} mm",
    )]  # fmt: skip


def rule_palm_touches(web: ContactWeb) -> tuple[bool, str]:
    """Volar or not: does the palm touch?"""
    c = web.contact("palm")
    if c is None:
        return False, "palm touches: no"
    return True, f"palm touches: yes (surface distance {c.distance * 1000:.1f} mm)"


def rule_thumb_touches(web: ContactWeb) -> tuple[bool, str]:
    """Does any thumb segment touch (the reading fixed in analysis.md)?"""
    segs = [s for s in _THUMB if touches(web, s)]
    if not segs:
        return False, "thumb touches: no"
    return True, f"thumb touches: yes ({', '.join(segs)})"


def normal_eigenvalue_ratio(web: ContactWeb) -> float:
    """Smallest eigenvalue of Σ n nᵀ over the contact normals, over its trace.

    0 when every normal is perpendicular to one axis (a cylinder), 1/3 for normals spread
    evenly in 3D.

    Raises
    ------
    GrasptraceError
        If the web has no contacts.
    """
    if not web.contacts:
        raise GrasptraceError("the normal scatter of an empty contact web is undefined")
    n = np.array([c.normal for c in web.contacts], dtype=float)
    scatter = n.T @ n
    eig = np.linalg.eigvalsh(scatter)
    return float(max(eig[0], 0.0) / np.trace(scatter))


def rule_cylindrical(web: ContactWeb, config: TaxonomyConfig) -> tuple[bool, str]:
    """Volar grasp: are the normals nearly perpendicular to one axis?"""
    ratio = normal_eigenvalue_ratio(web)
    limit = config.cylindrical_eigenvalue_ratio
    if ratio < limit:
        return True, (
            f"smallest eigenvalue of Σnnᵀ = {ratio:.3f}·trace < {limit:g}: cylindrical "
            f"({len(web.contacts)} normals)"
        )
    return False, (
        f"smallest eigenvalue of Σnnᵀ = {ratio:.3f}·trace >= {limit:g}: spherical "
        f"({len(web.contacts)} normals)"
    )


def rule_only_distal(web: ContactWeb) -> tuple[bool, str]:
    """Non-volar: do only distal segments touch (a fingertip grasp)?"""
    other = [s for s in web.touching_segments if s != "palm" and s not in _DISTAL]
    if not other:
        return True, "only distal segments touch: yes"
    return (
        False,
        f"only distal segments touch: no (non-distal segments touching: {', '.join(other)})",
    )


def rule_lateral_pinch(web: ContactWeb, segments: HandSegments) -> tuple[bool, str]:
    """Thumb tip against the side of the index's middle or proximal segment.

    Needs the touching digits to be exactly thumb and index, ``thumb_dist`` touching and
    ``index_mid`` or ``index_prox`` touching on its side (analysis.md readings).
    """
    digits = digits_touching(web)
    if set(digits) != {"thumb", "index"}:
        return False, (
            f"lateral pinch: no (touching digits {', '.join(digits) or 'none'}; "
            "needs exactly thumb and index)"
        )
    if not touches(web, "thumb_dist"):
        return False, "lateral pinch: no (thumb_dist does not touch)"
    sides = []
    for s in ("index_mid", "index_prox"):
        if touches(web, s):
            on_side = contact_on_side(web, s, segments)
            sides.append(f"{s} {'on its side' if on_side else 'on pad or back'}")
            if on_side:
                return True, f"lateral pinch: yes (thumb_dist touches; {'; '.join(sides)})"
    detail = "; ".join(sides) if sides else "neither index_mid nor index_prox touches"
    return False, f"lateral pinch: no ({detail})"


def rule_hook(web: ContactWeb, config: TaxonomyConfig) -> tuple[bool, str]:
    """No palm, no thumb: do enough fingers touch with non-distal segments?"""
    fingers = sorted(
        {
            digit_of(s)
            for s in web.touching_segments
            if s != "palm" and s not in _DISTAL and digit_of(s) != "thumb"
        },
        key=("index", "middle", "ring", "little").index,
    )
    need = config.hook_min_fingers
    ok = len(fingers) >= need
    listed = ", ".join(fingers) or "none"
    return ok, (
        f"fingers touching with non-distal segments: {len(fingers)} ({listed}) "
        f"{'>=' if ok else '<'} {need}: {'hook' if ok else 'no hook'}"
    )


# ---------------------------------------------------------------------------------------------
# Prismatic vs circular.


def _directions(web: ContactWeb, vf: VirtualFingers) -> dict[str, np.ndarray]:
    digits = digits_touching(web)
    units = (("palm",) if touches(web, "palm") else ()) + digits
    if tuple(vf.units) != units:
        raise GrasptraceError(
            "the virtual fingers were not computed from this contact web: their units are "
            f"{', '.join(vf.units) or 'none'}, the web's are {', '.join(units) or 'none'}"
        )
    return {u: np.asarray(vf.unit_directions[i], dtype=float) for i, u in enumerate(units)}


def prismatic_error(thumb_direction: np.ndarray, finger_directions: np.ndarray) -> float:
    """Misfit of a prismatic (opposed-fingers) grasp [ours].

    ``(1 − cohesive index of the non-thumb fingers) + (1 + d_T·m_F)/2``: 0 when the fingers all
    push one way and the thumb pushes exactly against them.

    Parameters
    ----------
    thumb_direction : (3,) ndarray
        The thumb's unit force direction d_T.
    finger_directions : (k, 3) ndarray
        Unit force directions of the touching non-thumb fingers, k >= 1.

    Returns
    -------
    float
        In [0, 2].
    """
    f = np.asarray(finger_directions, dtype=float).reshape(-1, 3)
    if f.shape[0] == 0:
        raise GrasptraceError("the prismatic error needs at least one non-thumb finger")
    mean = f.mean(axis=0)
    cohesion = float(np.linalg.norm(mean))
    # Fingers pushing in cancelling directions have no mean direction: d_T·m_F counts as 0.
    opposition = float(np.asarray(thumb_direction) @ mean) / cohesion if cohesion > _TINY else 0.0
    return (1.0 - min(cohesion, 1.0)) + (1.0 + opposition) / 2.0


@dataclass(frozen=True)
class CircleFit:
    """A circle fitted to points in their best-fit plane.

    Attributes
    ----------
    center : (3,) ndarray
        Centre, m (None-free: only built when the fit is not degenerate).
    radius : float
        m.
    plane_normal : (3,) ndarray
        Unit normal of the best-fit plane.
    rms : float
        RMS distance of the points to the circle (in 3D: the in-plane radial miss combined with
        the height over the plane), m.
    """

    center: np.ndarray
    radius: float
    plane_normal: np.ndarray
    rms: float


def circle_fit_in_plane(points: np.ndarray) -> CircleFit | None:
    """Least-squares circle through points in their best-fit plane.

    The plane is the total-least-squares plane (SVD); the circle is the algebraic (Kåsa) fit
    of the in-plane coordinates, a closed form (exact for points on a circle).

    Parameters
    ----------
    points : (k, 3) ndarray
        k >= 3 points, m.

    Returns
    -------
    CircleFit or None
        None when the points lie on a line (no finite circle).
    """
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 3:
        raise GrasptraceError(f"a circle fit needs (k >= 3, 3) points, got shape {p.shape}")
    centroid = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - centroid)
    e1, e2, normal = vt[0], vt[1], vt[2]
    q = (p - centroid) @ np.stack([e1, e2]).T
    design = np.column_stack([2.0 * q, np.ones(len(q))])
    sv = np.linalg.svd(design, compute_uv=False)
    if sv[-1] <= sv[0] / _MAX_CONDITION:
        return None
    sol = np.linalg.lstsq(design, (q**2).sum(axis=1), rcond=None)[0]
    c2 = sol[:2]
    r2 = sol[2] + c2 @ c2
    if not r2 > 0:
        return None
    radius = float(np.sqrt(r2))
    # Distance in 3D from each point to the circle: in-plane radial miss and out-of-plane height.
    height = (p - centroid) @ normal
    residual = np.hypot(np.linalg.norm(q - c2, axis=1) - radius, height)
    return CircleFit(
        center=centroid + c2[0] * e1 + c2[1] * e2,
        radius=radius,
        plane_normal=normal,
        rms=float(np.sqrt(np.mean(residual**2))),
    )


def circular_error(positions: np.ndarray, normals: np.ndarray) -> tuple[float, CircleFit | None]:
    """Misfit of a circular grasp [ours].

    RMS distance of the contacts to their best-fit circle (in their best-fit plane) over its
    radius, plus the mean of (1 − |cos|) of the angle between each normal's in-plane part and
    the radial direction of its contact.

    Parameters
    ----------
    positions : (k, 3) ndarray
        Contact positions, m, k >= 3.
    normals : (k, 3) ndarray
        Unit contact normals.

    Returns
    -------
    error : float
        ``inf`` when the contacts lie on a line (no circle fits them).
    fit : CircleFit or None
    """
    fit = circle_fit_in_plane(positions)
    if fit is None:
        return math.inf, None
    p = np.asarray(positions, dtype=float)
    n = np.asarray(normals, dtype=float)
    n_in = n - np.outer(n @ fit.plane_normal, fit.plane_normal)
    radial = p - fit.center
    radial = radial - np.outer(radial @ fit.plane_normal, fit.plane_normal)
    n_len = np.linalg.norm(n_in, axis=1)
    r_len = np.linalg.norm(radial, axis=1)
    ok = (n_len > _TINY) & (r_len > _TINY)
    # A normal along the plane's normal (or a contact at the centre) has no radial alignment.
    cos = np.zeros(len(p))
    cos[ok] = np.einsum("ij,ij->i", n_in[ok], radial[ok]) / (n_len[ok] * r_len[ok])
    return float(fit.rms / fit.radius + np.mean(1.0 - np.abs(cos))), fit


def contact_spread(positions: np.ndarray, fit: CircleFit) -> tuple[bool, float, float, float]:
    """The second criterion of prismatic vs circular: how evenly the contacts ring the circle.

    The contacts' directions from the fitted circle's centre, in its plane: k contacts spread
    evenly around it (circular grasps: tripod, disc) leave a largest angular gap of 360°/k;
    fingers side by side opposite the thumb (prismatic) leave one near 180°. The grasp is
    circular when the largest gap is below the midpoint ``(360°/k + 180°) / 2`` [ours].

    Parameters
    ----------
    positions : (k, 3) float
        Contact positions, m, k >= 3.
    fit : CircleFit
        Their circle.

    Returns
    -------
    circular : bool
    gap_deg : float
        Largest angular gap between neighbouring contacts, degrees.
    split_deg : float
        The midpoint it is compared with, degrees.
    margin : float
        ``|gap - split| / (split - 360/k)``, clipped to [0, 1].
    """
    p = np.asarray(positions, dtype=float) - fit.center
    e1 = np.cross(fit.plane_normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.1:
        e1 = np.cross(fit.plane_normal, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(fit.plane_normal, e1)
    ang = np.sort(np.degrees(np.arctan2(p @ e2, p @ e1)))
    gaps = np.diff(np.concatenate([ang, [ang[0] + 360.0]]))
    gap = float(gaps.max())
    k = len(ang)
    even = 360.0 / k
    split = 0.5 * (even + 180.0)
    margin = min(abs(gap - split) / (split - even), 1.0)
    return gap < split, gap, split, float(margin)


def rule_prismatic_over_circular(
    web: ContactWeb, vf: VirtualFingers, *, tie_margin: float = 0.0
) -> tuple[bool, str, float, float]:
    """Fingertip grasp: does the prismatic shape fit at least as well as the circular one?

    Always prismatic for two digits. Where the two errors differ by at most ``tie_margin``
    the contacts' spread around the circle decides (:func:`contact_spread`); exact ties
    with ``tie_margin = 0`` go to prismatic.

    Returns
    -------
    prismatic : bool
    sentence : str
    prismatic_err : float
    circular_err : float
        ``inf`` when not computed (n = 2) or degenerate (collinear contacts).
    """
    dirs = _directions(web, vf)
    digits = digits_touching(web)
    fingers = [d for d in digits if d != "thumb"]
    if "thumb" not in digits or not fingers:
        raise GrasptraceError(
            "prismatic vs circular needs the thumb and at least one other digit touching, "
            f"found {', '.join(digits) or 'no digit'}"
        )
    p_err = prismatic_error(dirs["thumb"], np.array([dirs[f] for f in fingers]))
    if len(digits) == 2:
        return True, f"n = 2 digits: prismatic (prismatic error {p_err:.3f})", p_err, math.inf
    pos = np.array([c.position for c in web.contacts if c.segment != "palm"])
    nrm = np.array([c.normal for c in web.contacts if c.segment != "palm"])
    c_err, fit = circular_error(pos, nrm)
    if fit is None:
        c_text = "circular error = inf (contacts collinear)"
    else:
        c_text = f"circular error {c_err:.3f} (radius {fit.radius * 1000:.1f} mm)"
    if fit is not None and tie_margin > 0 and abs(p_err - c_err) <= tie_margin:
        circular, gap, split, _ = contact_spread(pos, fit)
        verdict = "circular" if circular else "prismatic"
        return (
            not circular,
            f"prismatic error {p_err:.3f} and {c_text} within the tie margin {tie_margin:g}:"
            f" decided by the contacts' spread around the circle: largest angular gap"
            f" {gap:.0f}° {'<' if circular else '>='} {split:.0f}° (even spread of"
            f" {len(pos)}: {360 / len(pos):.0f}°, two opposed sides: 180°): {verdict}",
            p_err,
            c_err,
        )
    prismatic = p_err <= c_err
    verdict = "prismatic" if prismatic else "circular"
    return (
        prismatic,
        f"prismatic error {p_err:.3f} {'<=' if prismatic else '>'} {c_text}: {verdict}",
        p_err,
        c_err,
    )


def _shape_margin(web: ContactWeb, p_err: float, c_err: float, cfg: TaxonomyConfig):
    """(relative margin, sentence) of the fingertip shape decision."""
    if not math.isfinite(c_err):
        return (1.0, "fingertip shape: prismatic (no circle)")
    diff = abs(p_err - c_err)
    if cfg.shape_tie_margin > 0 and diff <= cfg.shape_tie_margin:
        pos = np.array([c.position for c in web.contacts if c.segment != "palm"])
        fit = circle_fit_in_plane(pos)
        if fit is not None:
            _, gap, split, margin = contact_spread(pos, fit)
            return (
                margin,
                f"fingertip shape by spread: largest gap {gap:.0f}° against {split:.0f}°",
            )
    return (min(diff, 1.0), f"fingertip shape: prismatic {p_err:.3f} against circular {c_err:.3f}")


# ---------------------------------------------------------------------------------------------


def classify_grasp(
    web: ContactWeb,
    vf: VirtualFingers,
    segments: HandSegments,
    config: TaxonomyConfig | None = None,
) -> GraspLabel:
    """Classify a grasp into a leaf of the taxonomy (analysis.md §4).

    Parameters
    ----------
    web : ContactWeb
        The contact web at the grasp frame.
    vf : VirtualFingers
        The virtual fingers of `web` (their force directions are used).
    segments : HandSegments
        The hand `web` was built from (n == 1): the lateral pinch needs the bones' pad and
        lateral directions.
    config : TaxonomyConfig, optional

    Returns
    -------
    GraspLabel
        With the decision path: each rule tried and its outcome.
    """
    cfg = config or TaxonomyConfig()
    path: list[str] = []
    warnings: list[str] = []
    if not web.contacts:
        path.append(f"segments touching (tolerance {web.tolerance * 1000:.1f} mm): none")
        return _label("none", path, warnings, _contact_margin(web))
    path.append(
        f"segments touching (tolerance {web.tolerance * 1000:.1f} mm): "
        f"{len(web.contacts)} ({', '.join(web.touching_segments)}); N0 = {web.n0}, N1 = {web.n1}"
    )
    if vf.groups:
        groups = " | ".join(", ".join(g.members) for g in vf.groups)
        path.append(
            f"virtual fingers: {groups}; grasp cohesive index {vf.grasp_cohesive_index:.3f}"
        )
    _directions(web, vf)  # fail early on a mismatched web / virtual fingers pair
    margins = _contact_margin(web)

    palm, text = rule_palm_touches(web)
    path.append(text)
    thumb, thumb_text = rule_thumb_touches(web)

    if palm:
        ok = web.n0 >= cfg.volar_min_digits
        path.append(
            f"digits touching besides the palm: {web.n0} {'>=' if ok else '<'} "
            f"{cfg.volar_min_digits}"
        )
        if not ok:
            warnings.append("the palm touches the object but too few digits do to hold it")
            return _label("unknown", path, warnings, margins)
        cylindrical, text = rule_cylindrical(web, cfg)
        path.append(text)
        limit = cfg.cylindrical_eigenvalue_ratio
        ratio = normal_eigenvalue_ratio(web)
        margins.append((
            min(abs(ratio - limit) / limit, 1.0),
            f"volar shape: eigenvalue ratio {ratio:.3f} against {limit:g}",
        ))  # fmt: skip
        if not cylindrical:
            return _label("volar.spherical", path, warnings, margins)
        path.append(thumb_text)
        return _label(
            "volar.cylindrical.type2" if thumb else "volar.cylindrical.type1", path, warnings,
            margins,
        )  # fmt: skip

    path.append(thumb_text)
    if not thumb:
        hook, text = rule_hook(web, cfg)
        path.append(text)
        return _label("nonvolar.composite.hook" if hook else "unknown", path, warnings, margins)

    enough = web.n0 >= cfg.min_pinch_digits
    path.append(f"digits touching: {web.n0} {'>=' if enough else '<'} {cfg.min_pinch_digits}")
    if not enough:
        return _label("unknown", path, warnings, margins)

    distal, text = rule_only_distal(web)
    path.append(text)
    if distal:
        prismatic, text, p_err, c_err = rule_prismatic_over_circular(
            web, vf, tie_margin=cfg.shape_tie_margin
        )
        path.append(text)
        margins.append(_shape_margin(web, p_err, c_err, cfg))
        if prismatic:
            return _label(f"nonvolar.fingertip.prismatic.{web.n0}", path, warnings, margins)
        leaf = "tripod" if web.n0 == 3 else "disc"
        path.append(f"circular with N0 = {web.n0}: {leaf}")
        return _label(f"nonvolar.fingertip.circular.{leaf}", path, warnings, margins)

    lateral, text = rule_lateral_pinch(web, segments)
    path.append(text)
    if lateral:
        return _label("nonvolar.composite.lateral_pinch", path, warnings, margins)
    path.append("thumb and non-distal segments touch: prismatic pinch")
    return _label("nonvolar.composite.prismatic_pinch", path, warnings, margins)
