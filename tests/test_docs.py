"""docs/architecture.md names what the code has: its references resolve."""

from __future__ import annotations

import importlib
import pathlib
import pkgutil
import re

import grasptrace

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "architecture.md"


def _modules():
    out = {}
    for info in pkgutil.walk_packages(grasptrace.__path__, "grasptrace."):
        if info.name.endswith(("scene3d", "__main__")) or ".report." in info.name:
            continue  # plotly-only or the report's internals: imported on demand
        out[info.name] = importlib.import_module(info.name)
    return out


def test_dotted_references_resolve():
    text = DOC.read_text(encoding="utf-8")
    missing = []
    for ref in sorted(set(re.findall(r"`(grasptrace(?:\.\w+)+)", text))):
        parts = ref.split(".")
        for i in range(len(parts), 0, -1):  # the longest importable module, then attributes
            try:
                obj = importlib.import_module(".".join(parts[:i]))
            except ImportError:
                continue
            try:
                for name in parts[i:]:
                    obj = getattr(obj, name)
            except AttributeError:
                missing.append(ref)
            break
    assert missing == []


def test_functions_and_classes_in_code_blocks_exist():
    text = DOC.read_text(encoding="utf-8")
    blocks = "\n".join(re.findall(r"```python\n(.*?)```", text, flags=re.S))
    names = set(re.findall(r"^\s*(?:def|class)\s+(\w+)", blocks, flags=re.M))
    known = set()
    for mod in _modules().values():
        known |= set(vars(mod))
        for value in vars(mod).values():
            if isinstance(value, type):
                known |= set(vars(value))
    assert sorted(names - known) == []
