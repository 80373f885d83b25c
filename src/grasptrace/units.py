"""Length units: the one table of metres per unit, for the readers, the writer and importers.

Inside grasptrace everything is SI; units are converted at file boundaries only, with this table.
"""

from __future__ import annotations

__all__ = ["LENGTH_UNITS", "RECORDING_LENGTH_UNITS"]

# Metres per unit. "dm" appears in foreign formats (Qualisys TSV exports), "in" in trackers'.
LENGTH_UNITS: dict[str, float] = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "in": 0.0254}

# The units recording.md allows for positions, keypoints and meshes.
RECORDING_LENGTH_UNITS: tuple[str, ...] = ("m", "cm", "mm", "in")
