"""Regenerate the reference task.json files that tests/test_task.py compares the analysis to.

Run it only when a change of the analysis' behaviour is intended, and say in the commit what
changed in the references and why (a refactor must leave them as they are):

    .venv/bin/python tools/regen_golden.py
"""

from __future__ import annotations

import json
import pathlib
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from golden import GOLDEN, GOLDEN_DIR, analyze_golden  # noqa: E402
from task_compare import RUN_KEYS  # noqa: E402


def main() -> int:
    GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for scenario, seed in GOLDEN:
            doc = analyze_golden(scenario, seed, pathlib.Path(tmp))
            path = GOLDEN_DIR / f"{scenario}-seed{seed}.task.json"
            # what depends on the run, not on the analysis, is not kept (nor compared)
            doc = {k: v for k, v in doc.items() if k not in RUN_KEYS}
            path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
            print(f"wrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
