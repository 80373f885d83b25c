"""Writing results so that nothing is half-done: a folder appears whole, or not at all.

The output is built in a hidden temporary folder beside the target (``.<name>.tmp-<pid>-*``)
and renamed into place. Replacing an existing folder swaps the two atomically where the
system can (Linux ``renameat2(RENAME_EXCHANGE)``), so a reader, or a run killed at any
instant, sees the previous complete folder or the new complete one, never neither.
Temporary folders left by killed runs are removed by the next run into the same place.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import json
import os
import pathlib
import re
import shutil
import sys
import tempfile
from collections.abc import Iterator
from typing import Any

from grasptrace.errors import OutputError

__all__ = ["atomic_output_dir", "write_json", "write_text_atomic", "exchange_paths"]

_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


@functools.cache
def _renameat2():
    """libc's renameat2, or None where the system has none."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


def exchange_paths(a: pathlib.Path, b: pathlib.Path) -> bool:
    """Swap two existing paths atomically; False where the system cannot (nothing done)."""
    fn = _renameat2()
    if fn is None:
        return False
    rc = fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: file system or kernel cannot
        return False
    raise OSError(err, os.strerror(err), str(a))


def _fsync_dir(path: pathlib.Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale(parent: pathlib.Path, name: str) -> None:
    """Remove ``.<name>.tmp-<pid>-*`` / ``.<name>.old-<pid>-*`` left by runs no longer alive."""
    pattern = re.compile(rf"^\.{re.escape(name)}\.(?:tmp|old)-(\d+)-")
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    for p in entries:
        m = pattern.match(p.name)
        if m and p.is_dir() and not p.is_symlink() and not _pid_alive(int(m.group(1))):
            shutil.rmtree(p, ignore_errors=True)


@contextlib.contextmanager
def atomic_output_dir(
    target: str | pathlib.Path, *, force: bool = False, protect: tuple[pathlib.Path, ...] = ()
) -> Iterator[pathlib.Path]:
    """Build an output folder in a temporary folder beside ``target``, then rename it in.

    A run that fails or is killed leaves either no ``target`` or the previous complete one
    (plus, at worst, a hidden ``.<name>.tmp-<pid>-*`` folder beside it, removed by the next
    run).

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

    Raises
    ------
    OutputError
        If ``target`` exists without ``force``, is not a folder, lies inside a protected
        folder, or cannot be written.
    """
    target = pathlib.Path(target).absolute()
    for p in protect:
        p = pathlib.Path(p).resolve()
        t = target.resolve()
        if t == p or p in t.parents:
            raise OutputError(f"output folder {target} lies inside the recording {p}: refused")
    if target.is_symlink():
        raise OutputError(f"output path {target} is a symbolic link: refused")
    if target.exists() and not force:
        raise OutputError(f"output folder {target} exists; use --force to replace it")
    if target.exists() and not target.is_dir():
        raise OutputError(f"output path {target} exists and is not a folder")
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        _remove_stale(parent, target.name)
        tmp = pathlib.Path(
            tempfile.mkdtemp(prefix=f".{target.name}.tmp-{os.getpid()}-", dir=parent)
        )
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes 0700; an output is an ordinary folder
    except OSError as exc:
        raise OutputError(f"cannot create the output folder in {parent}: {exc.strerror}") from None
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        _fsync_dir(tmp)
        if target.exists():
            if exchange_paths(tmp, target):
                shutil.rmtree(tmp, ignore_errors=True)  # now holds the previous output
            else:
                old = pathlib.Path(
                    tempfile.mkdtemp(prefix=f".{target.name}.old-{os.getpid()}-", dir=parent)
                )
                os.rename(target, old / "previous")
                os.rename(tmp, target)
                shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, target)
        _fsync_dir(parent)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"cannot write the output folder {target}: {exc.strerror}") from None


def write_json(path: pathlib.Path, data: Any) -> None:
    """Write strict JSON (NaN or Infinity is an error, never written).

    Raises
    ------
    OutputError
        If ``data`` holds NaN, Infinity or a value JSON cannot hold.
    """
    try:
        text = json.dumps(data, indent=1, allow_nan=False)
    except (TypeError, ValueError) as exc:
        name = pathlib.Path(path).name
        raise OutputError(f"{name}: cannot be written as strict JSON: {exc}") from exc
    write_text_atomic(path, text + "\n")


def write_text_atomic(path: pathlib.Path, text: str) -> None:
    """Write a file through a temporary name, flushed to disk, and a rename."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8", newline="\n") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
