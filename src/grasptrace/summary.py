"""Human-readable summaries of recordings (for ``grasptrace validate``)."""

from __future__ import annotations

from grasptrace.io import Recording

__all__ = ["recording_summary"]


def recording_summary(rec: Recording) -> str:
    """A few lines describing a loaded recording: duration, streams, gaps, objects, range."""
    lines = [f"{rec.path}: OK ({rec.hand} hand)"]
    if rec.description:
        lines.append(f"  description: {rec.description}")
    lines.append(
        f"  timeline: {rec.n} frames at {rec.rate_hz:.2f} Hz, {rec.t[0]:.3f}–{rec.t[-1]:.3f} s"
        f" ({rec.duration:.2f} s); {int((~rec.frame_valid).sum())} frames in gaps"
    )
    for s in rec.streams:
        miss = f", {s.missing_rows} rows with missing fields" if s.missing_rows else ""
        lines.append(
            f"  stream {s.name}: {s.file}, {s.rows} rows at {s.rate_hz:.1f} Hz,"
            f" {s.start:.3f}–{s.end:.3f} s{miss}"
        )
    if rec.gaps:
        lines.append(f"  gaps (> 0.25 s, not bridged): {len(rec.gaps)}")
        for g in rec.gaps[:10]:
            lines.append(f"    {g.stream}: {g.start:.3f}–{g.end:.3f} s ({g.duration:.2f} s)")
        if len(rec.gaps) > 10:
            lines.append(f"    ... and {len(rec.gaps) - 10} more")
    else:
        lines.append("  gaps: none")
    for o in rec.objects:
        ext = o.mesh.extents
        track = f", pose track of {o.track_t.size} rows" if o.track_t is not None else ""
        lines.append(
            f"  object {o.name}: {o.file}, {len(o.mesh.faces)} faces, extents"
            f" {ext[0] * 1000:.0f}×{ext[1] * 1000:.0f}×{ext[2] * 1000:.0f} mm"
            f"{'' if o.mesh.is_watertight else ', not watertight'}{track}"
        )
    if not rec.objects:
        lines.append("  objects: none")
    for r in rec.range_images:
        shape = f"{r.shape[1]}×{r.shape[0]} pixels, " if r.shape else ""
        lines.append(f"  range {r.role}: {r.file} ({r.kind}), {shape}{len(r.points_W)} points")
    if not rec.range_images:
        lines.append("  range images: none")
    for w in rec.warnings:
        if not w.startswith("gap of"):
            lines.append(f"  warning: {w}")
    return "\n".join(lines)
