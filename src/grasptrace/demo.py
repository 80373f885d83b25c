"""``grasptrace demo``: simulate the paper's three 1-tasks and analyze them."""

from __future__ import annotations

import pathlib
import shutil
import sys

__all__ = ["DEMO_SCENARIOS", "run_demo"]

DEMO_SCENARIOS = ("paper-cylinder", "paper-stick", "paper-screw")


def run_demo(out: pathlib.Path, *, seed: int = 1, force: bool = False, quiet: bool = False) -> int:
    """Simulate into ``out/recordings``, analyze into ``out/results``; print where they are."""
    from grasptrace import simulate
    from grasptrace.errors import OutputError
    from grasptrace.pipeline import analyze_to_folder

    out = pathlib.Path(out)
    if out.exists():
        if not force:
            raise OutputError(f"demo folder {out} exists; use --force to replace it")
        shutil.rmtree(out)
    for i, name in enumerate(DEMO_SCENARIOS):
        rec = out / "recordings" / name
        if not quiet:
            print(f"[{i + 1}/{len(DEMO_SCENARIOS)}] simulating {name} ...", file=sys.stderr)
        simulate.simulate(name, rec, seed=seed + i)
        res = analyze_to_folder(rec, out / "results" / name, quiet=quiet)
        print(res.summary)
        truth = res.analysis.recording.truth
        if truth and truth.get("subtasks"):
            for j, st in enumerate(truth["subtasks"]):
                print(
                    f"    truth {j}: {st.get('grasp')}, grasp {st.get('grasp_time', 0):.2f} s,"
                    f" release {st.get('release_time', 0):.2f} s"
                )
    print(f"\ndemo recordings: {out / 'recordings'}\ndemo results:    {out / 'results'}")
    return 0
