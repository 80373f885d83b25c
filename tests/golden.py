"""Reference analyses: simulated recordings whose task.json is kept in tests/data/golden/.

``tools/regen_golden.py`` writes them; tests/test_task.py compares the analysis to them, so that
a change that was meant to keep the behaviour (a refactor) is seen to keep it.
"""

from __future__ import annotations

import pathlib

GOLDEN_DIR = pathlib.Path(__file__).resolve().parent / "data" / "golden"
# The demo's first recording (a power grasp, moved and placed) and an N-task of four subtasks
# (one object grasped again: its pose from the previous subtask).
GOLDEN = (("paper-cylinder", 1), ("ntask", 4))


def analyze_golden(scenario: str, seed: int, tmp: pathlib.Path) -> dict:
    """Simulate ``scenario`` with ``seed`` into ``tmp`` and return its task.json document."""
    from grasptrace.io import load_recording
    from grasptrace.pipeline import analyze
    from grasptrace.simulate import simulate
    from grasptrace.task import task_document

    rec = simulate(scenario, tmp / f"{scenario}-{seed}", seed=seed)
    return task_document(analyze(load_recording(rec)))
