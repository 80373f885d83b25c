"""The HTML report of an analysis: one self-contained folder that opens offline.

The package's rooms:

- :mod:`grasptrace.report.data`: what a report shows, gathered from a results folder
  (:func:`load_report_data`) and what the analysis keeps for it (:func:`write_report_inputs`,
  ``report_inputs.npz``); the scenes and mesh helpers; numpy only.
- :mod:`grasptrace.report.html`: the pages (:func:`write_report`, :func:`write_index`) and the
  ``report`` subcommand (:func:`add_cli`).
- :mod:`grasptrace.report.plots`: the static figures (matplotlib).
- :mod:`grasptrace.report.scene3d`: the interactive 3D views (plotly, optional).

plots and scene3d import from :mod:`grasptrace.report.data` only, never from this package's
``__init__`` or from html, so there is no import cycle. Importing the package imports only
numpy and the standard library (the command line imports it for every command).
"""

from grasptrace.report.data import (
    REPORT_INPUTS,
    GraspScene,
    ObjectScene,
    ReportData,
    ReportError,
    Spectrogram,
    capsule_mesh,
    decimate_mesh,
    load_report_data,
    read_profiles,
    report_inputs,
    write_report_inputs,
)
from grasptrace.report.html import ASSETS_DIR, add_cli, write_index, write_report

__all__ = [
    "ReportError",
    "ASSETS_DIR",
    "REPORT_INPUTS",
    "GraspScene",
    "ObjectScene",
    "Spectrogram",
    "ReportData",
    "load_report_data",
    "read_profiles",
    "report_inputs",
    "write_report_inputs",
    "write_report",
    "write_index",
    "capsule_mesh",
    "decimate_mesh",
    "add_cli",
]
