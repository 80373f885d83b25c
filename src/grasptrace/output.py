"""Writing results so that nothing is half-done: a folder appears whole, or not at all."""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import shutil
import tempfile
from collections.abc import Iterator
from typing import Any

from grasptrace.errors import OutputError

__all__ = ["atomic_output_dir", "write_json", "write_text_atomic"]


@contextlib.contextmanager
def atomic_output_dir(
    target: str | pathlib.Path, *, force: bool = False, protect: tuple[pathlib.Path, ...] = ()
) -> Iterator[pathlib.Path]:
    """Build an output folder in a temporary folder beside ``target``, then rename it in.

    A run that fails or is killed leaves either no ``target`` or the previous complete one
    (plus, at worst, a hidden ``.<name>.tmp-*`` folder beside it).

    Parameters
    ----------
    target : path-like
        The folder to create.
    force : bool
        Replace an existing ``target``; without it an existing one is an error, untouched.
    protect : tuple of Path
        Folders the output must not lie in (the recording): refused with an error.

    Yields
    ------
    pathlib.Path
        The temporary folder to write into.
    """
    target = pathlib.Path(target).absolute()
    for p in protect:
        p = pathlib.Path(p).resolve()
        t = target.resolve()
        if t == p or p in t.parents:
            raise OutputError(f"output folder {target} lies inside the recording {p}: refused")
    if target.exists() and not force:
        raise OutputError(f"output folder {target} exists; use --force to replace it")
    if target.exists() and not target.is_dir():
        raise OutputError(f"output path {target} exists and is not a folder")
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=parent))
    except OSError as exc:
        raise OutputError(f"cannot create the output folder in {parent}: {exc.strerror}") from None
    try:
        yield tmp
        if target.exists():
            old = pathlib.Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=parent))
            os.rename(target, old / "previous")
            os.rename(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_json(path: pathlib.Path, data: Any) -> None:
    """Write strict JSON (NaN or Infinity is an error, never written)."""
    text = json.dumps(data, indent=1, allow_nan=False)
    write_text_atomic(path, text + "\n")


def write_text_atomic(path: pathlib.Path, text: str) -> None:
    """Write a file through a temporary name and a rename."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
