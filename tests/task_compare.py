"""Compare two task.json documents within a float tolerance (for the before/after-change test).

Numbers compare to ``atol``; strings, booleans, None and the structure exactly. Keys that
depend on the run and not on the analysis (timings, the recording's absolute path,
provenance's hashes of files) are left out.
"""

from __future__ import annotations

import math

RUN_KEYS = frozenset({"timings_s", "recording", "provenance"})


def differences(a, b, *, atol: float = 1e-6, path: str = "", skip=RUN_KEYS) -> list[str]:
    """Where ``a`` and ``b`` differ: a list of 'path: a != b' lines (empty when equal)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        keys = [k for k in dict.fromkeys([*a, *b]) if not (path == "" and k in skip)]
        for k in keys:
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'b' if k not in a else 'a'}")
            else:
                out += differences(a[k], b[k], atol=atol, path=f"{path}/{k}", skip=skip)
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} != {len(b)} items"]
        out = []
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            out += differences(x, y, atol=atol, path=f"{path}[{i}]", skip=skip)
        return out
    num = (int, float)
    if isinstance(a, num) and isinstance(b, num) and not isinstance(a, bool | None):
        if isinstance(b, bool) or not math.isclose(a, b, rel_tol=0.0, abs_tol=atol):
            return [f"{path}: {a!r} != {b!r}"]
        return []
    return [] if a == b and type(a) is type(b) else [f"{path}: {a!r} != {b!r}"]
