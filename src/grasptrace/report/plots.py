"""Static figures of the report (matplotlib, Agg): the only module that imports matplotlib.

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot (no global
state, no display needed); :func:`save_png` writes it. Values are SI inside and shown in the
paper's units: areas in cm², speeds in cm/s, volume sweep rates in cm³/s.
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from PIL import Image

from grasptrace.report.data import BOX_FACES, GraspScene, ObjectScene, Spectrogram, capsule_mesh

__all__ = [
    "PHASE_COLORS",
    "plot_profiles",
    "plot_spectrogram",
    "plot_grasp",
    "plot_object",
    "save_png",
]

PHASE_COLORS = {"pregrasp": "#d6e6f5", "manipulation": "#fde3c8", "depart": "#dcefd6"}
GRASP_COLOR = "#c0392b"
RELEASE_COLOR = "#1f5fa8"
SKIN = np.array([0.93, 0.76, 0.62, 1.0])
SKIN_GHOST = np.array([0.55, 0.55, 0.60, 0.35])
OBJECT_RGBA = np.array([0.35, 0.55, 0.85, 0.45])
TOP_VIEW_COLUMNS = 1500  # time columns drawn in the spectrogram's top view, at most
POSE_COLORS = {"before": "#1f77b4", "predicted": "#ff7f0e", "refined": "#2ca02c"}
GRIPPER_COLORS = {"parallel_jaw": "#d62728", "three_finger": "#9467bd"}


def _figure(width: float, height: float, constrained: bool = True) -> Figure:
    # Constrained layout is slow with 3D axes (their tight boxes): those are placed by hand.
    fig = Figure(figsize=(width, height), layout="constrained" if constrained else None)
    FigureCanvasAgg(fig)
    return fig


def _few_ticks(ax, n: int = 4) -> None:
    for axis in (ax.xaxis, ax.yaxis, getattr(ax, "zaxis", None)):
        if axis is not None:
            axis.set_major_locator(MaxNLocator(n))


def save_png(fig: Figure, path: str | pathlib.Path, dpi: int = 80) -> pathlib.Path:
    """Write a figure as a palette PNG (``dpi`` dots per inch) and return the path.

    The figure is rendered by Agg and reduced to at most 256 colours (no dithering), which
    makes the files 3 to 5 times smaller than full-colour PNGs at no visible cost.
    """
    path = pathlib.Path(path)
    fig.set_dpi(dpi)
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    rgb = np.asarray(canvas.buffer_rgba())[..., :3]
    image = Image.fromarray(np.ascontiguousarray(rgb)).quantize(
        colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE
    )
    image.save(path, format="PNG")
    return path


def _shade_phases(ax, subtasks: Sequence[dict]) -> None:
    for st in subtasks:
        for name in PHASE_COLORS:
            iv = (st.get("phases") or {}).get(name)
            if iv is not None and None not in iv:
                ax.axvspan(iv[0], iv[1], color=PHASE_COLORS[name], lw=0, zorder=0)


def _breakpoints(ax, subtasks: Sequence[dict]) -> None:
    for st in subtasks:
        for key, color in (("grasp_time", GRASP_COLOR), ("release_time", RELEASE_COLOR)):
            if st.get(key) is not None:
                line = ax.axvline(st[key], color=color, ls="--", lw=1.2, zorder=3)
                line.set_gid(f"breakpoint-{key}")


def plot_profiles(
    t: np.ndarray,
    area: np.ndarray,
    speed: np.ndarray | None,
    sweep_rate: np.ndarray | None,
    subtasks: Sequence[dict],
) -> Figure:
    """Motion profiles on a shared time axis with the breakpoints and phases (Fig. 5 and 9).

    Parameters
    ----------
    t : (n,) float
        s.
    area : (n,) float
        Fingertip polygon area, m².
    speed : (n,) float or None
        Hand speed, m/s (None: not known, e.g. wrist-local keypoints).
    sweep_rate : (n,) float or None
        Volume sweep rate, m³/s.
    subtasks : sequence of dict
        task.json subtasks (``phases``, ``grasp_time``, ``release_time``).

    Returns
    -------
    Figure
        Three axes (area in cm², speed in cm/s, sweep rate in cm³/s), phases shaded, grasp
        (red) and release (blue) breakpoints as dashed lines with gid ``breakpoint-...``.
    """
    fig = _figure(8.0, 5.6, constrained=False)
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.08, top=0.93, hspace=0.12)
    axes = fig.subplots(3, 1, sharex=True)
    series = (
        (area, 1e4, "fingertip area (cm²)", "#6a3d9a"),
        (speed, 1e2, "hand speed (cm/s)", "#33a02c"),
        (sweep_rate, 1e6, "sweep rate (cm³/s)", "#b15928"),
    )
    for ax, (y, scale, label, color) in zip(axes, series, strict=True):
        _shade_phases(ax, subtasks)
        if y is None:
            ax.text(
                0.5,
                0.5,
                "not available (no hand motion in the world)",
                transform=ax.transAxes,
                ha="center",
                va="center",
                color="0.4",
            )
        else:
            ax.plot(t, np.asarray(y) * scale, color=color, lw=1.2, gid="profile")
        _breakpoints(ax, subtasks)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.set_xlim(float(t[0]), float(t[-1]))
    axes[-1].set_xlabel("time (s)")
    handles = [Patch(color=c, label=n) for n, c in PHASE_COLORS.items()]
    handles += [
        Line2D([], [], color=GRASP_COLOR, ls="--", label="grasp"),
        Line2D([], [], color=RELEASE_COLOR, ls="--", label="release"),
    ]
    fig.legend(handles=handles, loc="upper center", ncol=len(handles), fontsize=8, frameon=False)
    return fig


def _chunks(times: np.ndarray) -> list[slice]:
    """Contiguous runs of a timeline with gaps (steps > 1.5 × the median step)."""
    if times.size < 2:
        return [slice(0, times.size)]
    d = np.diff(times)
    cut = np.flatnonzero(d > 1.5 * np.median(d)) + 1
    edges = np.concatenate(([0], cut, [times.size]))
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def plot_spectrogram(
    spec: Spectrogram, manipulation: Sequence[Sequence[float]] = (), max_columns: int = 300
) -> Figure:
    """Spectrogram of the fingertip area, top and oblique views (Fig. 12 and 13).

    Parameters
    ----------
    spec : Spectrogram
    manipulation : sequence of (t0, t1)
        Manipulation phases (the analysed spans), s: outlined on the top view.
    max_columns : int
        Time columns drawn in the oblique view (decimated for speed).

    Returns
    -------
    Figure
        Axes 0: top view (time, frequency; colour = magnitude in cm²), the significant peaks
        as dots (gid ``peaks``) and the repetitive intervals shaded (gid ``repetitive``).
        Axes 1 (3D): the magnitude surface with the peaks.
    """
    fig = _figure(10.0, 4.2)
    ax = fig.add_subplot(1, 2, 1)
    mag = spec.magnitude * 1e4
    vmax = float(np.percentile(mag, 99.5)) if mag.size else 1.0
    mesh = None
    step = max(1, int(np.ceil(spec.times.size / TOP_VIEW_COLUMNS)))  # long recordings
    for s in _chunks(spec.times):
        mesh = ax.pcolormesh(
            spec.times[s][::step],
            spec.freqs,
            mag[:, s][:, ::step],
            shading="nearest",
            cmap="viridis",
            vmin=0.0,
            vmax=vmax,
            rasterized=True,
        )
    for a, b in manipulation:
        ax.axvline(a, color="w", lw=0.8, ls=":")
        ax.axvline(b, color="w", lw=0.8, ls=":")
    for k, (a, b, f, _) in enumerate(spec.intervals):
        ax.axvspan(
            a,
            b,
            facecolor="none",
            edgecolor="#ff4040",
            hatch="//",
            lw=1.2,
            gid="repetitive",
            label="repetitive" if k == 0 else None,
        )
        ax.text(
            0.5 * (a + b),
            spec.freqs[-1] * 0.95,
            f"{f:.2f} Hz",
            color="w",
            ha="center",
            va="top",
            fontsize=8,
        )
    ax.scatter(
        spec.peak_times,
        spec.peak_freqs,
        s=4,
        color="#ff4040",
        gid="peaks",
        label="significant peaks",
        zorder=3,
    )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("frequency (Hz)")
    ax.set_title("top view", fontsize=10)
    ax.set_ylim(float(spec.freqs[0]), float(spec.freqs[-1]))
    if mesh is not None:
        fig.colorbar(mesh, ax=ax, label="magnitude (cm²)", shrink=0.9)
    ax.legend(loc="upper left", fontsize=7, framealpha=0.6)

    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    for s in _chunks(spec.times):
        cols = np.arange(s.start, s.stop)
        cols = cols[:: max(1, int(np.ceil(cols.size * len(_chunks(spec.times)) / max_columns)))]
        T, F = np.meshgrid(spec.times[cols], spec.freqs)
        ax3.plot_surface(
            T,
            F,
            mag[:, cols],
            cmap="viridis",
            vmin=0.0,
            vmax=vmax,
            lw=0,
            antialiased=False,
            rcount=F.shape[0],
            ccount=cols.size,
        )
    ax3.scatter(
        spec.peak_times,
        spec.peak_freqs,
        spec.peak_magnitudes * 1e4,
        s=3,
        color="#ff4040",
        depthshade=False,
    )
    ax3.set_xlabel("time (s)")
    ax3.set_ylabel("frequency (Hz)")
    ax3.set_zlabel("magnitude (cm²)")
    ax3.set_title("oblique view", fontsize=10)
    ax3.view_init(elev=35, azim=-60)
    ax3.set_box_aspect(None, zoom=0.85)  # room for the z label
    return fig


def _equal_3d(ax, points: np.ndarray) -> None:
    p = points[np.isfinite(points).all(axis=1)]
    lo, hi = p.min(axis=0), p.max(axis=0)
    c, h = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) * 1.05
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_zlim(c[2] - h, c[2] + h)
    ax.set_box_aspect((1, 1, 1))


def _hand_triangles(hand) -> tuple[np.ndarray, np.ndarray]:
    """(t, 3, 3) triangles of the capsules and the palm quad (two triangles) of one frame."""
    valid = hand.valid[0]
    a = np.where(valid[1:, None], hand.a[0], np.nan)
    v, f = capsule_mesh(a, hand.b[0], hand.radius, n_around=10, n_cap=2)
    tris = [v[f]]
    palm = hand.palm[0]
    if valid[0] and np.isfinite(palm).all():
        tris.append(palm[[[0, 1, 2], [0, 2, 3]]])
    return np.concatenate(tris), palm


def plot_grasp(scene: GraspScene, normal_length: float = 0.02) -> Figure:
    """The hand and the object at the grasp frame, before and after re-orientation (Fig. 6, 10).

    Parameters
    ----------
    scene : GraspScene
    normal_length : float
        Length of the drawn contact normals, m.

    Returns
    -------
    Figure
        One 3D axes per hand pose (measured; re-oriented when there is one); the contact web
        (points, gid ``contacts``, and normals) is drawn with the re-oriented hand, where it
        was found.
    """
    panels = [("measured", scene.hand_before)]
    if scene.hand_after is not None:
        angle = "" if scene.angle_deg is None else f" ({scene.angle_deg:.1f}°)"
        panels.append((f"re-oriented{angle}", scene.hand_after))
    fig = _figure(4.6 * len(panels), 4.6, constrained=False)
    fig.subplots_adjust(left=0.0, right=0.95, bottom=0.04, top=0.94, wspace=0.05)
    obj = scene.object_vertices_W[scene.object_faces]
    for j, (title, hand) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), j + 1, projection="3d")
        ax.computed_zorder = False  # the contact web stays in front of the surfaces
        tris, palm = _hand_triangles(hand)
        skin = SKIN if j == len(panels) - 1 else SKIN_GHOST
        colors = np.concatenate(
            [np.tile(OBJECT_RGBA, (len(obj), 1)), np.tile(skin, (len(tris), 1))]
        )
        coll = Poly3DCollection(
            np.concatenate([obj, tris]), facecolors=colors, linewidths=0.0, shade=True
        )
        ax.add_collection3d(coll)
        pts = [scene.object_vertices_W, tris.reshape(-1, 3)]
        if j == len(panels) - 1 and len(scene.contact_positions_W):
            p, n = scene.contact_positions_W, scene.contact_normals_W
            ax.scatter(
                *p.T, s=14, color="#d62728", depthshade=False, gid="contacts", label="contacts"
            )
            ax.quiver(
                *p.T, *(n * normal_length).T, color="#d62728", lw=1.0, arrow_length_ratio=0.25
            )
            pts.append(p)
        _equal_3d(ax, np.concatenate(pts))
        ax.set_title(f"{title}, t = {scene.time:.2f} s", fontsize=10)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
        ax.set_zlabel("z (m)", fontsize=8)
        ax.tick_params(labelsize=6)
        _few_ticks(ax)
        ax.grid(False)  # (the grid lines cost a third of the drawing time)
        ax.view_init(elev=25, azim=-60)
    return fig


def plot_object(scene: ObjectScene) -> Figure:
    """The object's poses over the range points, top and oblique views (Fig. 4, 7, 8, 11).

    Returns
    -------
    Figure
        Row "before": the 'before' range points and the model at its pose before the task;
        row "after": the 'after' range points with the predicted and the refined poses. Each
        row has a top view (x, y) and an oblique 3D view. Model points carry gids
        ``model-before``, ``model-predicted`` and ``model-refined``.
    """
    rows = [
        ("before", scene.range_before_W, [("before", scene.model_before_W)]),
        (
            "after",
            scene.range_after_W,
            [("predicted", scene.model_predicted_W), ("refined", scene.model_after_W)],
        ),
    ]
    rows = [r for r in rows if r[1] is not None or any(m is not None for _, m in r[2])]
    fig = _figure(9.0, 4.0 * max(len(rows), 1), constrained=False)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.06, top=0.95, wspace=0.15, hspace=0.25)
    for i, (label, rng, models) in enumerate(rows):
        top = fig.add_subplot(len(rows), 2, 2 * i + 1)
        obl = fig.add_subplot(len(rows), 2, 2 * i + 2, projection="3d")
        pts = []
        if rng is not None:
            top.scatter(
                rng[:, 0],
                rng[:, 1],
                s=1,
                c=rng[:, 2],
                cmap="Greys",
                vmin=-0.05,
                vmax=0.15,
                rasterized=True,
                gid="range",
            )
            obl.scatter(*rng.T, s=0.5, color="0.6", depthshade=False)
            pts.append(rng)
        for name, m in models:
            if m is None:
                continue
            color = POSE_COLORS[name]
            top.scatter(m[:, 0], m[:, 1], s=2, color=color, label=name, gid=f"model-{name}")
            obl.scatter(*m.T, s=2, color=color, depthshade=False)
            pts.append(m)
        for g in scene.grippers if label == "before" else ():
            # The robot's grasp on the object before the task: its pads and palm as boxes.
            color = GRIPPER_COLORS.get(g.gripper, "0.3")
            faces = g.boxes_W[:, BOX_FACES]  # (k, 6, 4, 3)
            boxes = Poly3DCollection(
                faces.reshape(-1, 4, 3), facecolor=color, edgecolor=color, alpha=0.35,
                linewidths=0.3,
            )  # fmt: skip
            obl.add_collection3d(boxes)
            outline = g.boxes_W[:, [0, 2, 6, 4, 0]]  # each box's bottom face, seen from above
            for box in outline:
                top.plot(box[:, 0], box[:, 1], color=color, lw=0.8)
            top.plot([], [], color=color, label=f"{g.gripper} gripper", gid=f"gripper-{g.gripper}")
            pts.append(g.boxes_W.reshape(-1, 3))
        top.set_aspect("equal", adjustable="datalim")
        top.set_xlabel("x (m)")
        top.set_ylabel("y (m)")
        shown = [m for _, m in models if m is not None]
        note = "" if shown else " (no pose known)"
        top.set_title(f"{label} the task: top view{note}", fontsize=10)
        if shown:
            top.legend(loc="upper right", fontsize=7, markerscale=4)
        if pts:
            _equal_3d(obl, np.concatenate(pts))
        obl.set_title(f"{label} the task: oblique view", fontsize=10)
        obl.tick_params(labelsize=6)
        _few_ticks(obl)
        obl.grid(False)
        obl.view_init(elev=35, azim=-60)
    return fig
