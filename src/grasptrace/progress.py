"""Progress lines for long work: one reporter for the pipeline, the report and the tools.

Lines go to stderr with the time since the reporter started, and only on a terminal (a batch
run or a test capturing stderr gets none) and never when quiet.
"""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """A callable that prints ``[  12.3 s] message`` lines on a terminal.

    Parameters
    ----------
    quiet : bool
        Print nothing.
    stream : file, optional
        Where to print (default ``sys.stderr``); nothing is printed unless it is a terminal.
    """

    def __init__(self, quiet: bool = False, stream=None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = not quiet and bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()

    def __call__(self, message: str) -> None:
        if self.enabled:
            print(f"[{time.perf_counter() - self.t0:6.1f} s] {message}", file=self.stream)
