"""Interactive 3D views of the report (plotly): the grasp, the object poses, the spectrogram.

Each function returns a :class:`plotly.graph_objects.Figure`; :func:`figure_html` turns one into
a ``<div>`` with its script, without plotly.js itself: a report folder holds one shared copy,
written from :func:`plotly_js`. Arrays are passed as float32/int32 numpy arrays so that plotly
stores them as compact base64 typed arrays. Capsules are drawn as tube meshes
(:func:`grasptrace.report.data.capsule_mesh`), the palm as a quad, the object as a mesh.

Importing this module raises ImportError when plotly is not installed.
"""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go
import plotly.io as pio
import plotly.offline
from plotly.subplots import make_subplots

from grasptrace.report.data import BOX_TRIANGLES, GraspScene, ObjectScene, Spectrogram, capsule_mesh

__all__ = ["plotly_js", "figure_html", "grasp_figure", "object_figure", "spectrogram_figure"]

SKIN = "rgb(237,194,158)"
SKIN_GHOST = "rgb(140,140,153)"
OBJECT = "rgb(90,140,217)"
CONTACT = "rgb(214,39,40)"
POSE_COLORS = {"before": "#1f77b4", "predicted": "#ff7f0e", "refined": "#2ca02c"}
GRIPPER_COLORS = {"parallel_jaw": "rgb(214,39,40)", "three_finger": "rgb(148,103,189)"}
_CONFIG = {"displaylogo": False, "responsive": True}


def plotly_js() -> str:
    """The plotly.js library (minified) the report's views need."""
    return plotly.offline.get_plotlyjs()


def figure_html(fig: go.Figure, div_id: str) -> str:
    """A ``<div id=div_id>`` with the script that draws ``fig`` (plotly.js not included)."""
    return pio.to_html(
        fig,
        include_plotlyjs=False,
        full_html=False,
        div_id=div_id,
        config=_CONFIG,
        default_width="100%",
        default_height=f"{fig.layout.height or 520}px",
        validate=False,
    )


def _f32(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32)


def _mesh(vertices: np.ndarray, faces: np.ndarray, **kw) -> go.Mesh3d:
    v = _f32(vertices)
    # Face indices as uint16 when they fit: half the bytes of int32 in the page.
    f = np.ascontiguousarray(faces, dtype=np.uint16 if len(v) < 65536 else np.int32)
    return go.Mesh3d(x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2], **kw)


def _hand_traces(hand, name: str, color: str, opacity: float, group: str) -> list:
    valid = hand.valid[0]
    a = np.where(valid[1:, None], hand.a[0], np.nan)
    v, f = capsule_mesh(a, hand.b[0], hand.radius, n_around=10, n_cap=2)
    traces = [
        _mesh(
            v,
            f,
            color=color,
            opacity=opacity,
            name=name,
            legendgroup=group,
            showlegend=True,
            hoverinfo="name",
            flatshading=False,
            lighting={"ambient": 0.55, "diffuse": 0.8, "specular": 0.1},
        )
    ]
    palm = hand.palm[0]
    if valid[0] and np.isfinite(palm).all():
        traces.append(
            _mesh(
                palm,
                np.array([[0, 1, 2], [0, 2, 3]]),
                color=color,
                opacity=opacity,
                name=f"{name}: palm",
                legendgroup=group,
                showlegend=False,
                hoverinfo="name",
            )
        )
    return traces


def _scene_layout() -> dict:
    axis = {
        "showbackground": True,
        "backgroundcolor": "rgb(245,245,248)",
        "gridcolor": "rgb(215,215,220)",
        "zerolinecolor": "rgb(190,190,200)",
    }
    return {
        "aspectmode": "data",
        "xaxis": {**axis, "title": {"text": "x (m)"}},
        "yaxis": {**axis, "title": {"text": "y (m)"}},
        "zaxis": {**axis, "title": {"text": "z (m)"}},
        "camera": {"eye": {"x": 1.3, "y": -1.3, "z": 0.9}},
    }


def grasp_figure(scene: GraspScene, normal_length: float = 0.02) -> go.Figure:
    """The grasp at its frame: object, hand before and after re-orientation, contact web.

    Parameters
    ----------
    scene : GraspScene
    normal_length : float
        Length of the drawn contact normals, m.

    Returns
    -------
    go.Figure
        Traces: the object mesh, the measured hand (grey, translucent), the re-oriented hand
        (skin), the contact points (hover: segment) and normals. Legend entries toggle them.
    """
    traces = [
        _mesh(
            scene.object_vertices_W,
            scene.object_faces,
            color=OBJECT,
            opacity=0.45,
            name=f"object: {scene.object_name}",
            showlegend=True,
            hoverinfo="name",
        )
    ]
    if scene.hand_after is not None:
        traces += _hand_traces(scene.hand_before, "hand, measured", SKIN_GHOST, 0.35, "before")
        angle = "" if scene.angle_deg is None else f" ({scene.angle_deg:.1f}°)"
        traces += _hand_traces(scene.hand_after, f"hand, re-oriented{angle}", SKIN, 1.0, "after")
    else:
        traces += _hand_traces(scene.hand_before, "hand, measured", SKIN, 1.0, "before")
    p, n = scene.contact_positions_W, scene.contact_normals_W
    if len(p):
        traces.append(
            go.Scatter3d(
                x=_f32(p[:, 0]),
                y=_f32(p[:, 1]),
                z=_f32(p[:, 2]),
                mode="markers",
                marker={"size": 4, "color": CONTACT},
                name="contacts",
                text=list(scene.contact_segments),
                hovertemplate="%{text}<extra></extra>",
            )
        )
        ends = p + normal_length * n
        seg = np.full((len(p) * 3, 3), np.nan)
        seg[0::3], seg[1::3] = p, ends
        xyz = [[None if np.isnan(v) else round(float(v), 5) for v in seg[:, j]] for j in range(3)]
        traces.append(
            go.Scatter3d(
                x=xyz[0],
                y=xyz[1],
                z=xyz[2],
                mode="lines",
                name="contact normals",
                line={"color": CONTACT, "width": 4},
                hoverinfo="skip",
            )
        )
    fig = go.Figure(traces)
    fig.update_layout(
        template="none",
        height=520,
        margin={"l": 0, "r": 0, "t": 30, "b": 0},
        title={"text": f"grasp at t = {scene.time:.2f} s", "x": 0.02, "font": {"size": 14}},
        legend={"x": 0.0, "y": 0.95, "bgcolor": "rgba(255,255,255,0.7)"},
        scene=_scene_layout(),
    )
    return fig


def object_figure(scene: ObjectScene) -> go.Figure:
    """The object's poses over the range points: before the task (left), after it (right).

    Returns
    -------
    go.Figure
        Two 3D scenes; traces: range points (grey, coloured by height), the model's points at
        the pose before, predicted after and refined after.
    """
    fig = make_subplots(
        rows=1,
        cols=2,
        specs=[[{"type": "scene"}, {"type": "scene"}]],
        subplot_titles=("before the task", "after the task"),
        horizontal_spacing=0.02,
    )
    cols = [
        (1, scene.range_before_W, [("before", scene.model_before_W)]),
        (
            2,
            scene.range_after_W,
            [("predicted", scene.model_predicted_W), ("refined", scene.model_after_W)],
        ),
    ]
    for col, rng, models in cols:
        if rng is not None:
            fig.add_trace(
                go.Scatter3d(
                    x=_f32(rng[:, 0]),
                    y=_f32(rng[:, 1]),
                    z=_f32(rng[:, 2]),
                    mode="markers",
                    name=f"range points ({'before' if col == 1 else 'after'})",
                    marker={
                        "size": 1.5,
                        "color": _f32(rng[:, 2]),
                        "colorscale": "Greys",
                        "cmin": -0.1,
                        "cmax": 0.15,
                    },
                    hoverinfo="skip",
                ),
                row=1,
                col=col,
            )
        for name, m in models:
            if m is None:
                continue
            fig.add_trace(
                go.Scatter3d(
                    x=_f32(m[:, 0]),
                    y=_f32(m[:, 1]),
                    z=_f32(m[:, 2]),
                    mode="markers",
                    name=f"model, {name}",
                    marker={"size": 2, "color": POSE_COLORS[name]},
                    hoverinfo="name",
                ),
                row=1,
                col=col,
            )
    for g in scene.grippers:
        # The robot's grasp on the object before the task (left) and its path (right).
        color = GRIPPER_COLORS.get(g.gripper, "rgb(80,80,80)")
        n = g.boxes_W.shape[0]
        tri = (BOX_TRIANGLES[None] + 8 * np.arange(n)[:, None, None]).reshape(-1, 3)
        v = g.boxes_W.reshape(-1, 3)
        fig.add_trace(
            _mesh(v, tri, color=color, opacity=0.55, name=f"{g.gripper} gripper",
                  showlegend=True, hoverinfo="name"),
            row=1, col=1,
        )  # fmt: skip
        if g.path_W is not None:
            fig.add_trace(
                go.Scatter3d(
                    x=_f32(g.path_W[:, 0]), y=_f32(g.path_W[:, 1]), z=_f32(g.path_W[:, 2]),
                    mode="lines", line={"color": color, "width": 4},
                    name=f"{g.gripper} path", hoverinfo="name",
                ),
                row=1, col=2,
            )  # fmt: skip
    fig.update_layout(
        template="none",
        height=480,
        margin={"l": 0, "r": 0, "t": 30, "b": 0},
        legend={"orientation": "h", "x": 0.0, "y": -0.02},
        scene=_scene_layout(),
        scene2=_scene_layout(),
    )
    return fig


def spectrogram_figure(spec: Spectrogram, max_columns: int = 400) -> go.Figure:
    """The spectrogram of the fingertip area as a surface (oblique view), with its peaks.

    Parameters
    ----------
    spec : Spectrogram
    max_columns : int
        Time columns kept (decimated evenly).

    Returns
    -------
    go.Figure
        A surface of magnitude (cm²) over time (s) and frequency (Hz) and the significant
        peaks as red markers.
    """
    step = max(1, int(np.ceil(spec.times.size / max_columns)))
    t = spec.times[::step]
    z = spec.magnitude[:, ::step] * 1e4
    traces = [
        go.Surface(
            x=_f32(t),
            y=_f32(spec.freqs),
            z=_f32(z),
            colorscale="Viridis",
            colorbar={"title": {"text": "cm²"}},
            name="magnitude",
            hovertemplate="t %{x:.2f} s<br>f %{y:.2f} Hz<br>%{z:.3f} cm²<extra></extra>",
        )
    ]
    if spec.peak_times.size:
        traces.append(
            go.Scatter3d(
                x=_f32(spec.peak_times),
                y=_f32(spec.peak_freqs),
                z=_f32(spec.peak_magnitudes * 1e4),
                mode="markers",
                marker={"size": 2, "color": CONTACT},
                name="significant peaks",
            )
        )
    fig = go.Figure(traces)
    fig.update_layout(
        template="none",
        height=480,
        margin={"l": 0, "r": 0, "t": 10, "b": 0},
        scene={
            "xaxis": {"title": {"text": "time (s)"}},
            "yaxis": {"title": {"text": "frequency (Hz)"}},
            "zaxis": {"title": {"text": "magnitude (cm²)"}},
            "aspectmode": "manual",
            "aspectratio": {"x": 2.0, "y": 1.0, "z": 0.6},
            "camera": {"eye": {"x": 1.2, "y": -1.8, "z": 1.1}},
        },
    )
    return fig
