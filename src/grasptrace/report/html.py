"""The report's pages: the HTML of one analysis (:func:`write_report`) and an index over many
(:func:`write_index`), their tables and templates, and the ``report`` subcommand.

:func:`write_report` writes ``OUT/report.html`` and its figures into ``OUT/report_files/``:

1. the motion profiles (fingertip polygon area, hand speed, volume sweep rate) with the
   breakpoints and phases marked (the paper's Fig. 5 and 9);
2. the spectrogram of the fingertip polygon area, top and oblique views, with the significant
   peaks and the repetitive intervals (Fig. 12 and 13);
3. per subtask, the grasp: hand segments and object at the grasp frame before and after the
   Pass-2 re-orientation, with the contact web (Fig. 6 and 10), the taxonomy decision path and
   the virtual fingers;
4. per subtask, the object's pose before, predicted after and refined after over the range
   points (Fig. 4, 7, 8 and 11);
5. a summary table, the warnings and the provenance.

The data come from :mod:`grasptrace.report.data`; static figures are PNGs made by
:mod:`grasptrace.report.plots` (matplotlib); the 3D views are also interactive (plotly,
:mod:`grasptrace.report.scene3d`) with one shared ``plotly.min.js`` per folder. Without plotly
the report keeps its static figures and says so. Everything here only reads the results folder
and the recording and writes only inside the folder given. Templates are package data
(``grasptrace/data/report_page.html``, ``report_style.css``).

This module imports only numpy and the standard library at import time; matplotlib, plotly
and the analysis modules are imported when a report is made.
"""

from __future__ import annotations

import argparse
import html
import importlib
import json
import math
import os
import pathlib
import shutil
import string
import tempfile
from importlib import resources

import numpy as np

from grasptrace.errors import GrasptraceError
from grasptrace.progress import Progress
from grasptrace.report.data import ReportData, ReportError, _matrix, _read_task, load_report_data

__all__ = ["ASSETS_DIR", "write_report", "write_index", "add_cli"]

ASSETS_DIR = "report_files"
"""Sub-folder of the output folder holding the report's figures and ``plotly.min.js``."""

PHASES = ("pregrasp", "manipulation", "depart")

# --------------------------------------------------------------------------- HTML

CAPTIONS = {
    "profiles": "Fingertip polygon area, hand speed and volume sweep rate; phases shaded, grasp"
    " (red) and release (blue) breakpoints dashed (cf. the paper's Fig. 5 and 9).",
    "spectrogram": "Short-time Fourier transform of the fingertip area (window {window:g} s):"
    " top view and oblique view; significant peaks in red, repetitive intervals hatched,"
    " manipulation phases between dotted lines (cf. Fig. 12 and 13).",
    "grasp": "Hand segments and object at the grasp frame, as measured and after the Pass-2"
    " re-orientation, with the contact web (points and normals; cf. Fig. 6 and 10).",
    "object": "Range points (grey) with the object model at its pose before the task (blue),"
    " predicted after it (orange) and refined by 3DTM (green) (cf. Fig. 4, 7, 8 and 11).",
}


def _template(name: str) -> str:
    return resources.files("grasptrace").joinpath("data", name).read_text(encoding="utf-8")


def _e(value) -> str:
    return html.escape(str(value), quote=True)


def _num(x, scale: float = 1.0, digits: int = 2, unit: str = "") -> str:
    if x is None or not isinstance(x, int | float) or not math.isfinite(x):
        return "–"
    text = f"{x * scale:.{digits}f}"
    return f"{text} {unit}" if unit else text


def _table(headers, rows, numeric: frozenset[int] = frozenset()) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in headers)
    body = "".join(
        "<tr>"
        + "".join(
            f'<td class="num">{c}</td>' if j in numeric else f"<td>{c}</td>"
            for j, c in enumerate(row)
        )
        + "</tr>"
        for row in rows
    )
    return (
        f"<div class='scroll'><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody>"
        "</table></div>"
    )


def _figure_html(src: str, alt: str, caption: str) -> str:
    return (
        f'<figure><img src="{_e(src)}" alt="{_e(alt)}" loading="lazy">'
        f"<figcaption>{caption}</figcaption></figure>"
    )


def _view(static: str | None, interactive: str | None, alt: str, caption: str) -> str:
    """An interactive view with its static image folded away, or the static image alone."""
    if interactive is None:
        return _figure_html(static, alt, caption) if static else ""
    fold = ""
    if static:
        fold = (
            f'<details><summary>static image</summary><img src="{_e(static)}" alt="{_e(alt)}"'
            ' loading="lazy" style="max-width:100%"></details>'
        )
    return (
        f'<figure><div class="plot3d">{interactive}</div><figcaption>{caption}'
        f" (drag to turn, scroll to zoom; legend entries toggle the parts)</figcaption>"
        f"{fold}</figure>"
    )


def _moved_cm(obj: dict) -> float | None:
    a, b = _matrix(obj.get("T_world_object_before")), _matrix(obj.get("T_world_object_after"))
    if a is None or b is None:
        return None
    return float(np.linalg.norm(b[:3, 3] - a[:3, 3]))


def _rotation_deg(A: np.ndarray | None, B: np.ndarray | None) -> float | None:
    if A is None or B is None:
        return None
    R = A[:3, :3].T @ B[:3, :3]
    return math.degrees(math.acos(float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def _duration(iv) -> float | None:
    if not iv or None in iv:
        return None
    return float(iv[1]) - float(iv[0])


def _summary_table(task: dict) -> str:
    rows = []
    for st in task["subtasks"]:
        obj = st.get("object") or {}
        g = st.get("grasp") or {}
        reo = g.get("reorientation") or {}
        ph = st.get("phases") or {}
        after = (
            "refined (3DTM)"
            if obj.get("after_refined")
            else ("predicted" if obj.get("T_world_object_after") else "–")
        )
        loc = obj.get("localization") or {}
        rep = "; ".join(
            f"{r['start']:.1f}–{r['end']:.1f} s, {r['frequency_hz']:.2f} Hz,"
            f" {r['cycles']:.1f} cycles"
            for r in st.get("repetitive") or []
        )
        rows.append(
            [
                str(st.get("index"))
                + ("<br><small>from the scene</small>" if st.get("found_by") == "scene" else ""),
                _num(st.get("grasp_time")),
                _num(st.get("release_time")),
                " / ".join(_num(_duration(ph.get(k)), digits=1) for k in PHASES),
                _e(obj.get("name") or "–"),
                f"<code>{_e(g.get('id', '–'))}</code> ({_e(g.get('class') or 'no class')})"
                f"<br>{_e(g.get('name', ''))}",
                _num(g.get("grasp_cohesive_index"), digits=3),
                _num(reo.get("angle_deg"), digits=1),
                str(len(g.get("contacts") or [])),
                _num(_moved_cm(obj), 100, 1),
                _e(after),
                _num(loc.get("rms"), 1000, 2),
                _e((st.get("motion") or {}).get("dominant") or "–"),
                _e(rep or "none"),
            ]
        )
    return _table(
        [
            "#",
            "grasp (s)",
            "release (s)",
            "pregrasp / manip. / depart (s)",
            "object",
            "grasp",
            "cohesive index",
            "re-orient. (°)",
            "contacts",
            "moved (cm)",
            "pose after",
            "3DTM rms (mm)",
            "motion",
            "repetitive",
        ],
        rows,
        numeric=frozenset({1, 2, 6, 7, 8, 9, 11}),
    )


def _grasp_text(g: dict) -> str:
    parts = []
    path = g.get("decision_path") or []
    if path:
        parts.append("<h3>Taxonomy decision path</h3><ol class='path'>")
        parts += [f"<li>{_e(step)}</li>" for step in path]
        parts.append(
            f"</ol><p>Result: <code>{_e(g.get('id'))}</code> — {_e(g.get('name', ''))}"
            f" ({_e(g.get('class') or 'no class')})</p>"
        )
        if "confidence" in g:  # margin to the next rule (taxonomy.GraspLabel.confidence)
            parts.append(
                f"<p>Confidence {float(g['confidence']):.2f}"
                f" ({_e(g.get('confidence_rule') or 'no decision near a threshold')})</p>"
            )
    vfs = g.get("virtual_fingers") or []
    if vfs:
        parts.append("<h3>Virtual fingers</h3><ul class='vf'>")
        for k, vf in enumerate(vfs):
            parts.append(
                f"<li>VF{k + 1}: {_e(', '.join(vf.get('members', [])))}"
                f" (cohesive index {_num(vf.get('cohesive_index'), digits=3)})</li>"
            )
        parts.append(
            f"</ul><p>Grasp cohesive index: {_num(g.get('grasp_cohesive_index'), digits=3)}"
            f"; N0 = {_e(g.get('n0', '–'))}, N1 = {_e(g.get('n1', '–'))}</p>"
        )
    reo = g.get("reorientation")
    if reo:
        axis = ", ".join(f"{v:.3f}" for v in reo.get("axis") or [])
        parts.append(
            "<h3>Re-orientation (Pass 2)</h3>"
            + _table(
                [
                    "axis",
                    "angle (°)",
                    "cost before → after",
                    "penetration before → after (mm)",
                    "feasible (bound, mm)",
                    "feasible candidates",
                ],
                [
                    [
                        f"({axis})",
                        _num(reo.get("angle_deg"), digits=2),
                        f"{_num(reo.get('cost_before'), digits=4)} → "
                        f"{_num(reo.get('cost_after'), digits=4)}",
                        f"{_num(reo.get('penetration_before'), 1000)} → "
                        f"{_num(reo.get('penetration_after'), 1000)}",
                        ("yes" if reo.get("feasible") else "no")
                        + (
                            f" ({_num(reo.get('penetration_bound'), 1000)})"
                            if reo.get("penetration_bound") is not None
                            else ""
                        ),
                        _e(reo.get("n_feasible", "–")),
                    ]
                ],
                numeric=frozenset({1, 5}),
            )
        )
    contacts = g.get("contacts") or []
    if contacts:
        rows = [
            [
                _e(c.get("segment")),
                _num(c.get("distance"), 1000, 2),
                ", ".join(_num(v, 100, 1) for v in c.get("position") or []),
                ", ".join(_num(v, 1, 2) for v in c.get("normal") or []),
            ]
            for c in contacts
        ]
        parts.append(
            f"<details><summary>contact web: {len(contacts)} contacts</summary>"
            + _table(
                ["segment", "surface distance (mm)", "position (cm)", "normal"],
                rows,
                numeric=frozenset({1}),
            )
            + "</details>"
        )
    for w in g.get("warnings") or []:
        parts.append(f"<p class='note'>⚠ {_e(w)}</p>")
    return "".join(parts)


def _robot_text(grasps: list) -> str:
    """The robot grasps of a subtask (analysis.md §8): opening, force closure, ε, or why not."""
    if not grasps:
        return ""
    rows = []
    for g in grasps:
        if g.get("made"):
            rows.append([
                _e(g.get("gripper")), "yes", _num(g.get("opening_m"), 1000, 1, "mm"),
                "yes" if g.get("force_closure") else "no", _num(g.get("epsilon"), digits=3), "",
            ])  # fmt: skip
        else:
            rows.append([_e(g.get("gripper")), "no", "–", "–", "–", _e(g.get("reason", ""))])
    head = ["robot gripper", "made", "opening", "force closure", "ε (Ferrari–Canny)", "why not"]
    return "<h4>Robot grasps (analysis.md §8)</h4>" + _table(head, rows, numeric=frozenset({2, 4}))


def _object_text(obj: dict, robot_grasps: list | None = None) -> str:
    poses = [
        ("before the task", _matrix(obj.get("T_world_object_before")), obj.get("localization")),
        ("after, predicted (Pass 3)", _matrix(obj.get("T_world_object_after_predicted")), None),
        (
            "after, refined (3DTM)",
            _matrix(obj.get("T_world_object_after")) if obj.get("after_refined") else None,
            obj.get("after_localization"),
        ),
    ]
    T0 = poses[0][1]
    rows = []
    for label, T, loc in poses:
        if T is None:
            rows.append([_e(label), "–", "–", "–", "–"])
            continue
        loc = loc or {}
        how = _e(loc.get("method", "3DTM" if loc else "–"))
        if loc:
            how += f", rms {_num(loc.get('rms'), 1000, 2, 'mm')}"
            how += ", converged" if loc.get("converged") else ", not converged"
        rows.append(
            [
                _e(label),
                ", ".join(_num(v, 100, 1) for v in T[:3, 3]),
                _num(None if T0 is None else float(np.linalg.norm(T[:3, 3] - T0[:3, 3])), 100, 1),
                _num(_rotation_deg(T0, T), digits=1),
                how,
            ]
        )
    table = _table(
        ["pose", "position (cm)", "moved (cm)", "turned (°)", "localization"],
        rows,
        numeric=frozenset({2, 3}),
    )
    robot = _robot_text(robot_grasps or [])
    if robot:
        table += robot
    err = obj.get("track_error")
    if err:
        table += (
            f"<p class='note'>against the recorded object track: median position error"
            f" {_num(err.get('median_position_error_m'), 1000, 1, 'mm')}, max"
            f" {_num(err.get('max_position_error_m'), 1000, 1, 'mm')} over"
            f" {_e(err.get('frames'))} frames</p>"
        )
    return table


def _provenance(task: dict) -> str:
    from grasptrace import __version__

    prov = task.get("provenance") or {}
    tl = task.get("timeline") or {}
    rows = [
        ["recording", f"<code>{_e(task.get('recording', '–'))}</code>"],
        ["description", _e(task.get("description") or "–")],
        ["hand", _e(task.get("hand", "–"))],
        ["hand source", _e(tl.get("hand_source", "–"))],
        [
            "timeline",
            f"{_num(tl.get('start'))}–{_num(tl.get('end'))} s, {_e(tl.get('frames', '–'))}"
            f" frames at {_num(tl.get('rate_hz'), digits=1)} Hz",
        ],
        ["analysed with", f"grasptrace {_e(prov.get('grasptrace_version', '–'))}"],
        ["report made with", f"grasptrace {_e(__version__)}"],
        ["format", _e(task.get("format", "–"))],
    ]
    out = [_table(["", ""], rows)]
    files = prov.get("files") or []
    if files:
        out.append(
            f"<details><summary>input files ({len(files)}, SHA-256)</summary>"
            + _table(
                ["file", "sha256"],
                [[_e(f.get("file")), f"<code>{_e(f.get('sha256'))}</code>"] for f in files],
            )
            + "</details>"
        )
    params = task.get("parameters") or {}
    if params:
        blocks = []
        for section, table in params.items():
            rows = [
                [f"<code>{_e(k)}</code>", f"<code>{_e(json.dumps(v))}</code>"]
                for k, v in (table or {}).items()
            ]
            blocks.append(f"<h3>[{_e(section)}]</h3>" + _table(["parameter", "value"], rows))
        out.append(
            f"<details><summary>parameters ({len(params)} sections)</summary>"
            + "".join(blocks)
            + "</details>"
        )
    timings = task.get("timings_s") or {}
    if timings:
        out.append(
            "<details><summary>analysis timings</summary>"
            + _table(
                ["pass", "s"],
                [[_e(k), _num(v, digits=3)] for k, v in timings.items()],
                numeric=frozenset({1}),
            )
            + "</details>"
        )
    return "".join(out)


def _page(title: str, subtitle: str, body: str, head: str = "") -> str:
    from grasptrace import __version__

    return string.Template(_template("report_page.html")).substitute(
        title=_e(title),
        subtitle=subtitle,
        body=body,
        head=head,
        style=_template("report_style.css"),
        version=_e(__version__),
    )


def _report_html(data: ReportData, figures: dict, views: dict, notes: list[str]) -> str:
    task = data.task
    a = ASSETS_DIR
    subtitle = (
        f"<code>{_e(task.get('recording', ''))}</code> · {_e(task.get('hand', ''))} hand · "
        f"{len(task['subtasks'])} subtask(s) · "
        f"{_num((task.get('timeline') or {}).get('end'), digits=1)} s"
    )
    body = []
    all_notes = list(data.notes) + notes
    if all_notes:
        body.append(
            "<section id='notes'><h2>About this report</h2><ul>"
            + "".join(f"<li>{_e(n)}</li>" for n in all_notes)
            + "</ul></section>"
        )
    body.append(
        "<section id='summary'><h2>Summary</h2>"
        + _summary_table(task)
        + "<p class='note'>Results: <a href='task.json'>task.json</a>, "
        "<a href='profiles.csv'>profiles.csv</a>"
        + "".join(
            f", <a href='{_e(m['trajectory_file'])}'>{_e(m['trajectory_file'])}</a>"
            for st in task["subtasks"]
            if (m := st.get("motion")) and m.get("trajectory_file")
        )
        + "</p></section>"
    )
    body.append(
        "<section id='profiles'><h2>Motion profiles</h2>"
        + _figure_html(
            f"{a}/{figures['profiles']}",
            "motion profiles",
            CAPTIONS["profiles"],
        )
        + "</section>"
    )
    sec = [
        "<section id='spectrogram'><h2>Repetitive motion: spectrogram of the fingertip area</h2>"
    ]
    if data.spectrogram is not None:
        spec = data.spectrogram
        sec.append(
            _figure_html(
                f"{a}/{figures['spectrogram']}",
                "spectrogram",
                CAPTIONS["spectrogram"].format(window=spec.window_s),
            )
        )
        if views.get("spectrogram"):
            sec.append(_view(None, views["spectrogram"], "spectrogram", "Oblique view"))
        if spec.intervals:
            sec.append(
                _table(
                    ["start (s)", "end (s)", "frequency (Hz)", "cycles"],
                    [
                        [_num(s0), _num(s1), _num(f, digits=3), _num(c, digits=1)]
                        for s0, s1, f, c in spec.intervals
                    ],
                    numeric=frozenset({0, 1, 2, 3}),
                )
            )
        else:
            sec.append("<p class='note'>No repetitive interval was found.</p>")
    else:
        sec.append("<p class='note'>No spectrogram (see the notes above).</p>")
    body.append("".join(sec) + "</section>")
    grasps = {g.subtask: g for g in data.grasps}
    objects = {o.subtask: o for o in data.objects}
    for st in task["subtasks"]:
        i = st.get("index")
        g = st.get("grasp") or {}
        obj = st.get("object") or {}
        sec = [f"<section id='subtask-{_e(i)}'><h2>Subtask {_e(i)}: {_e(g.get('name', ''))}</h2>"]
        if i in grasps:
            sec.append("<h3>Grasp</h3>")
            sec.append(
                _view(
                    f"{a}/{figures.get(f'grasp_{i}')}" if f"grasp_{i}" in figures else None,
                    views.get(f"grasp_{i}"),
                    f"grasp of subtask {i}",
                    CAPTIONS["grasp"],
                )
            )
        sec.append(_grasp_text(g))
        if obj:
            sec.append(f"<h3>Object: {_e(obj.get('name'))}</h3>")
            if i in objects:
                sec.append(
                    _view(
                        f"{a}/{figures[f'object_{i}']}",
                        views.get(f"object_{i}"),
                        f"object poses of subtask {i}",
                        CAPTIONS["object"],
                    )
                )
            sec.append(_object_text(obj, st.get("robot_grasps")))
        m = st.get("motion")
        if m:
            sec.append(
                f"<p>Object motion: <b>{_e(m.get('dominant'))}</b> dominant; path of the"
                f" object's centre (smoothed like the profiles) due to the hand's motion (proximal)"
                f" {_num(m.get('proximal_path_m'), 100, 1, 'cm')}, due to the fingers' motion"
                f" in the hand (distal) {_num(m.get('distal_path_m'), 100, 1, 'cm')}; trajectory"
                f" <a href='{_e(m.get('trajectory_file'))}'>{_e(m.get('trajectory_file'))}</a></p>"
            )
        body.append("".join(sec) + "</section>")
    warnings = task.get("warnings") or []
    body.append(
        f"<section id='warnings'><h2>Warnings ({len(warnings)})</h2>"
        + (
            "<ul class='warn'>" + "".join(f"<li>{_e(w)}</li>" for w in warnings) + "</ul>"
            if warnings
            else "<p class='note'>None.</p>"
        )
        + "</section>"
    )
    body.append("<section id='provenance'><h2>Provenance</h2>" + _provenance(task) + "</section>")
    head = f'<script src="{a}/plotly.min.js" charset="utf-8"></script>' if views else ""
    title = f"grasptrace report: {task.get('description') or data.out_dir.name}"
    return _page(title, subtitle, "\n".join(body), head)


# --------------------------------------------------------------------------- writing


def _make_figures(data: ReportData, folder: pathlib.Path, say) -> dict[str, str]:
    """The static PNGs, written into ``folder``; returns key -> file name."""
    from grasptrace.report import plots

    out: dict[str, str] = {}

    def save(key: str, fig, dpi: int = 80) -> None:
        plots.save_png(fig, folder / f"{key}.png", dpi=dpi)
        out[key] = f"{key}.png"

    say("report: motion profiles")
    save(
        "profiles",
        plots.plot_profiles(data.t, data.area, data.speed, data.sweep_rate, data.task["subtasks"]),
        dpi=100,
    )
    if data.spectrogram is not None:
        say("report: spectrogram")
        manip = [
            st["phases"]["manipulation"]
            for st in data.task["subtasks"]
            if (st.get("phases") or {}).get("manipulation") is not None
        ]
        save("spectrogram", plots.plot_spectrogram(data.spectrogram, manip))
    for g in data.grasps:
        say(f"report: grasp of subtask {g.subtask}")
        save(f"grasp_{g.subtask}", plots.plot_grasp(g))
    for o in data.objects:
        say(f"report: object poses of subtask {o.subtask}")
        save(f"object_{o.subtask}", plots.plot_object(o))
    return out


def _is_plotly(name: str | None) -> bool:
    return name is not None and (name == "plotly" or name.startswith("plotly."))


def _import_scene3d():
    """:mod:`grasptrace.report.scene3d`, or None when plotly is not installed.

    Only a missing plotly (or plotly submodule) means "no interactive views": any other
    ImportError (a broken dependency inside plotly, a bad import in scene3d) is raised, so
    that it is not reported as "plotly is not installed".
    """
    try:
        return importlib.import_module("grasptrace.report.scene3d")
    except ImportError as exc:
        if not _is_plotly(exc.name):
            raise
        return None


def _make_views(data: ReportData, folder: pathlib.Path, say, notes: list[str]) -> dict[str, str]:
    """The interactive views (HTML fragments); writes plotly.min.js into ``folder``."""
    scene3d = _import_scene3d()
    if scene3d is None:
        notes.append(
            "plotly is not installed: the 3D views are static images only"
            " (pip install 'grasptrace[report]' for the interactive views)"
        )
        return {}
    views: dict[str, str] = {}
    say("report: interactive 3D views")
    for g in data.grasps:
        views[f"grasp_{g.subtask}"] = scene3d.figure_html(
            scene3d.grasp_figure(g), f"view-grasp-{g.subtask}"
        )
    for o in data.objects:
        views[f"object_{o.subtask}"] = scene3d.figure_html(
            scene3d.object_figure(o), f"view-object-{o.subtask}"
        )
    if data.spectrogram is not None:
        views["spectrogram"] = scene3d.figure_html(
            scene3d.spectrogram_figure(data.spectrogram), "view-spectrogram"
        )
    if views:
        (folder / "plotly.min.js").write_text(scene3d.plotly_js(), encoding="utf-8")
    return views


def write_report(
    out_dir: str | pathlib.Path, analysis=None, *, quiet: bool = False
) -> pathlib.Path:
    """Write ``out_dir/report.html`` and its figures (``out_dir/report_files/``).

    Parameters
    ----------
    out_dir : path-like
        An analysis output folder (task.json, profiles.csv, ...). Only this folder is written.
    analysis : grasptrace.pipeline.Analysis, optional
        The in-memory analysis (faster: the recording is not read again). Without it the
        report is built from task.json, profiles.csv and the recording task.json names.
    quiet : bool
        No progress lines (they are printed only on a terminal anyway).

    Returns
    -------
    pathlib.Path
        The report.html written.

    Raises
    ------
    ReportError
        If the folder is not an analysis output folder.
    """
    from grasptrace.output import write_text_atomic

    say = Progress(quiet)
    out_dir = pathlib.Path(out_dir)
    if not out_dir.is_dir():
        raise ReportError(f"{out_dir}: not a folder")
    say(f"report: reading {out_dir}")
    data = load_report_data(out_dir, analysis)
    notes: list[str] = []
    try:
        tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{ASSETS_DIR}.tmp-", dir=out_dir))
    except OSError as exc:
        raise ReportError(f"{out_dir}: cannot write the report: {exc.strerror}") from None
    try:
        figures = _make_figures(data, tmp, say)
        views = _make_views(data, tmp, say, notes)
        page = _report_html(data, figures, views, notes)
        final = out_dir / ASSETS_DIR
        if final.exists():
            old = pathlib.Path(tempfile.mkdtemp(prefix=f".{ASSETS_DIR}.old-", dir=out_dir))
            os.rename(final, old / ASSETS_DIR)
            os.rename(tmp, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    path = out_dir / "report.html"
    write_text_atomic(path, page)
    say(f"report: wrote {path}")
    return path


def _result_folders(root: pathlib.Path) -> list[pathlib.Path]:
    """Folders under root (root included) holding a task.json, hidden ones excluded."""
    found = []
    for p in sorted(root.rglob("task.json")):
        rel = p.parent.relative_to(root)
        if any(part.startswith(".") for part in rel.parts):
            continue
        found.append(p.parent)
    return found


def write_index(out_root: str | pathlib.Path, *, quiet: bool = False) -> pathlib.Path:
    """Write ``out_root/index.html`` linking the report of every result folder under it.

    Folders holding a task.json but no report.html get their report first. Each entry shows
    the key figures (motion profiles and the first grasp) as thumbnails.

    Returns
    -------
    pathlib.Path
        The index.html written.

    Raises
    ------
    ReportError
        If out_root is not a folder or holds no result folder.
    """
    from grasptrace.output import write_text_atomic

    say = Progress(quiet)
    root = pathlib.Path(out_root)
    if not root.is_dir():
        raise ReportError(f"{root}: not a folder")
    folders = _result_folders(root)
    if not folders:
        raise ReportError(f"{root}: no folder under it holds a task.json")
    cards = []
    for n, folder in enumerate(folders, 1):
        rel = folder.relative_to(root).as_posix() or "."
        try:
            if not (folder / "report.html").is_file():
                say(f"index: [{n}/{len(folders)}] making the report of {rel}")
                write_report(folder, quiet=True)
            task = _read_task(folder)
        except GrasptraceError as exc:
            cards.append(
                f"<div class='card'><h2>{_e(rel)}</h2><p class='note'>⚠ {_e(exc)}</p></div>"
            )
            continue
        link = f"{rel}/report.html"
        # Key figures: the motion profiles and the first subtask's grasp that has one.
        grasp_pngs = sorted(
            (folder / ASSETS_DIR).glob("grasp_*.png"), key=lambda p: int(p.stem.split("_")[1])
        )
        keys = [("profiles.png", "motion profiles")]
        keys += [(grasp_pngs[0].name, "grasp")] if grasp_pngs else []
        thumbs = "".join(
            f"<a href='{_e(link)}'><img src='{_e(rel)}/{ASSETS_DIR}/{name}' alt='{_e(alt)}'"
            " loading='lazy'></a>"
            for name, alt in keys
            if (folder / ASSETS_DIR / name).is_file()
        )
        grasps = ", ".join(
            f"<code>{_e((st.get('grasp') or {}).get('id', '–'))}</code>" for st in task["subtasks"]
        )
        n_warn = len(task.get("warnings") or [])
        cards.append(
            f"<div class='card'><h2><a href='{_e(link)}'>{_e(rel)}</a></h2>"
            f"<p>{_e(task.get('description') or '')}</p>"
            f"<p><span class='badge'>{len(task['subtasks'])} subtask(s)</span> "
            f"<span class='badge'>{n_warn} warning(s)</span> grasps: {grasps or '–'}</p>"
            f"{thumbs}</div>"
        )
    body = f"<div class='cards'>{''.join(cards)}</div>"
    path = root / "index.html"
    write_text_atomic(
        path,
        _page(f"grasptrace results: {root.name}", f"{len(folders)} analysed recording(s)", body),
    )
    say(f"index: wrote {path}")
    return path


# --------------------------------------------------------------------------- command line


def _cmd_report(args: argparse.Namespace) -> int:
    if args.index:
        path = write_index(args.folder, quiet=args.quiet)
    else:
        path = write_report(args.folder, quiet=args.quiet)
    print(f"wrote {path}")
    return 0


def add_cli(subparsers) -> None:
    """Add the ``report`` subcommand to the ``grasptrace`` command line."""
    p = subparsers.add_parser(
        "report",
        help="(re)build the HTML report of an analysis folder, or an index of many",
        description="Write OUT/report.html (figures in OUT/report_files/) from the task.json and "
        "CSVs that `grasptrace analyze` wrote, and the recording task.json names (for the 3D "
        "views). With --index, write OUT_ROOT/index.html linking the report of every folder "
        "under OUT_ROOT holding a task.json (making missing reports).",
    )
    p.add_argument(
        "folder", metavar="OUT", help="analysis output folder (or OUT_ROOT with --index)"
    )
    p.add_argument("--index", action="store_true", help="write an index page over OUT_ROOT")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_report)
