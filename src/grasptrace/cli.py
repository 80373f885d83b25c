"""The ``grasptrace`` command line: a thin layer over the library.

Every subcommand is a function of parsed arguments returning an exit code: 0 success,
2 bad input (one clear message, no traceback), 1 an internal error.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
from collections.abc import Sequence

from grasptrace import __version__
from grasptrace.errors import GrasptraceError

__all__ = ["main", "entry"]


def _eprint(*args: object) -> None:
    print(*args, file=sys.stderr)


def _cmd_validate(args: argparse.Namespace) -> int:
    from grasptrace.io import load_recording
    from grasptrace.summary import recording_summary

    status = 0
    for path in args.recordings:
        try:
            rec = load_recording(path)
        except GrasptraceError as exc:
            _eprint(f"grasptrace validate: {path}: {exc}")
            status = 2
            continue
        print(recording_summary(rec))
    return status


def _cmd_simulate(args: argparse.Namespace) -> int:
    from grasptrace import simulate

    if args.list or args.scenario is None:
        width = max(len(k) for k in simulate.SCENARIOS)
        for name, text in simulate.SCENARIOS.items():
            print(f"{name:<{width}}  {text}")
        return 0
    if args.scenario not in simulate.SCENARIOS:
        _eprint(
            f"grasptrace simulate: unknown scenario {args.scenario!r}; "
            "`grasptrace simulate --list` lists them"
        )
        return 2
    if args.output is None:
        _eprint("grasptrace simulate: -o/--output DIR is required")
        return 2
    out = simulate.simulate(args.scenario, args.output, seed=args.seed, overwrite=args.force)
    print(f"wrote {out}")
    return 0


def _cmd_analyze(args: argparse.Namespace) -> int:
    from grasptrace.pipeline import analyze_to_folder

    result = analyze_to_folder(
        args.recording, args.output, force=args.force, quiet=args.quiet, config_path=args.config
    )
    print(result.summary)
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from grasptrace.demo import run_demo

    return run_demo(pathlib.Path(args.output), seed=args.seed, force=args.force, quiet=args.quiet)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="grasptrace",
        description=(
            "Watch a person demonstrate a manipulation task (data glove + tracker, or hand "
            "keypoints; range images; object meshes) and work out what they did: subtasks, "
            "grasps and object motion (Kang & Ikeuchi's three passes)."
        ),
    )
    parser.add_argument("--version", action="version", version=f"grasptrace {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "validate",
        help="check recording bundles and print a summary of each",
        description="Read each recording bundle and print its duration, rates, streams, gaps, "
        "objects and range images, or the precise errors (exit code 2).",
    )
    p.add_argument("recordings", nargs="+", metavar="REC", help="recording bundle folder(s)")
    p.set_defaults(func=_cmd_validate)

    p = sub.add_parser(
        "simulate",
        help="write a simulated recording bundle (with truth.json)",
        description="Simulate a demonstration and write it as a recording bundle with its "
        "ground truth. `--list` shows the scenarios.",
    )
    p.add_argument("scenario", nargs="?", help="scenario name (see --list)")
    p.add_argument("-o", "--output", metavar="DIR", help="bundle folder to create")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--force", action="store_true", help="replace an existing DIR")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser(
        "analyze",
        help="analyze a recording and write task.json, profiles.csv and the report",
        description="Run the three passes on a recording bundle and write the task "
        "description into OUT (created whole, or not at all).",
    )
    p.add_argument("recording", metavar="REC", help="recording bundle folder")
    p.add_argument("-o", "--output", metavar="OUT", required=True, help="output folder")
    p.add_argument("--force", action="store_true", help="replace an existing OUT")
    p.add_argument("--config", metavar="TOML", help="analysis parameters (TOML)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_analyze)

    p = sub.add_parser(
        "demo",
        help="simulate the paper's 1-tasks and analyze them",
        description="Simulate the paper's three 1-tasks (cylinder, stick, screwing) into a "
        "folder, analyze each, and print where the results are.",
    )
    p.add_argument("-o", "--output", default="demo-out", metavar="DIR",
                   help="folder for the demo (default ./demo-out)")  # fmt: skip
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--force", action="store_true", help="replace earlier demo results")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_demo)

    # Subcommands owned by their modules: each module's add_cli(subparsers) defines its parser
    # and sets func to a function of the parsed arguments returning an exit code.
    import importlib

    for name in ("grasptrace.importers", "grasptrace.report", "grasptrace.batch",
                 "grasptrace.export"):  # fmt: skip
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        add_cli = getattr(module, "add_cli", None)
        if add_cli is not None:
            add_cli(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on bad usage, 0 on --help
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args.func(args))
    except GrasptraceError as exc:
        _eprint(f"grasptrace {args.command}: {exc}")
        return 2
    except KeyboardInterrupt:
        _eprint(f"grasptrace {args.command}: interrupted")
        return 130
    except BrokenPipeError:
        # the reader of our output went away (`grasptrace validate ... | head`): not an error
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - silence the flush at exit
        except OSError:
            pass
        return 0
    except Exception as exc:  # a bug of ours: say so briefly, traceback only on request
        if os.environ.get("GRASPTRACE_DEBUG"):
            raise
        _eprint(
            f"grasptrace {args.command}: internal error: {type(exc).__name__}: {exc}\n"
            "(this is a bug in grasptrace; set GRASPTRACE_DEBUG=1 to see the traceback)"
        )
        return 1


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())
