"""The JSON Schema of ``task.json`` (analysis.md §7), shipped in the package, and a checker.

:func:`validate_task` uses :mod:`jsonschema` when it is installed (a test dependency) and
otherwise a small built-in checker of the keywords the shipped schema uses, so the runtime
never needs it. Both refuse NaN and Infinity, which strict JSON cannot hold.
"""

from __future__ import annotations

import functools
import json
import math
import re
from importlib import resources
from typing import Any

from grasptrace.errors import OutputError

__all__ = ["task_schema", "validate_task", "task_errors"]

_SCHEMA_FILE = "task.schema.json"


@functools.cache
def _schema_text() -> str:
    return resources.files("grasptrace").joinpath("data", _SCHEMA_FILE).read_text("utf-8")


def task_schema() -> dict:
    """The JSON Schema (draft 2020-12) of ``task.json``, as a fresh dict."""
    return json.loads(_schema_text())


def _where(path) -> str:
    return "/" + "/".join(str(p) for p in path) if path else "(root)"


def _nonfinite(value: Any, path: tuple = ()) -> list[str]:
    if isinstance(value, float) and not math.isfinite(value):
        return [f"{_where(path)}: {value!r} is not a JSON number (strict JSON)"]
    if isinstance(value, dict):
        return [e for k, v in value.items() for e in _nonfinite(v, (*path, k))]
    if isinstance(value, list | tuple):
        return [e for i, v in enumerate(value) for e in _nonfinite(v, (*path, i))]
    return []


# ------------------------------------------------------------------ built-in fallback checker

_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
}


def _resolve(root: dict, ref: str) -> dict:
    if not ref.startswith("#/"):
        raise ValueError(f"unsupported $ref {ref!r}")
    node: Any = root
    for part in ref[2:].split("/"):
        node = node[part]
    return node


def _check(value: Any, schema: dict, root: dict, path: tuple) -> list[str]:
    """Errors of ``value`` against ``schema`` (the subset of keywords task.schema.json uses)."""
    if "$ref" in schema:
        return _check(value, _resolve(root, schema["$ref"]), root, path)
    where = _where(path)
    if "anyOf" in schema:
        branches = [_check(value, s, root, path) for s in schema["anyOf"]]
        if all(branches):
            return [f"{where}: {value!r:.80} matches none of the allowed forms ({branches[0][0]})"]
    if "const" in schema and value != schema["const"]:
        return [f"{where}: expected {schema['const']!r}, found {value!r:.80}"]
    if "enum" in schema and not any(value == e and type(value) is type(e) for e in schema["enum"]):
        return [f"{where}: {value!r:.80} is not one of {schema['enum']}"]
    if "type" in schema:
        kinds = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        if not any(_TYPES[k](value) for k in kinds):
            return [f"{where}: expected {' or '.join(kinds)}, found {type(value).__name__}"]
    errors: list[str] = []
    if _TYPES["number"](value):
        if "minimum" in schema and value < schema["minimum"]:
            errors.append(f"{where}: {value} is less than the minimum {schema['minimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            errors.append(f"{where}: {value} is more than the maximum {schema['maximum']}")
        if "exclusiveMinimum" in schema and value <= schema["exclusiveMinimum"]:
            errors.append(f"{where}: {value} is not more than {schema['exclusiveMinimum']}")
    if isinstance(value, str):
        if len(value) < schema.get("minLength", 0):
            errors.append(f"{where}: string shorter than {schema['minLength']}")
        if "pattern" in schema and not re.search(schema["pattern"], value):
            errors.append(f"{where}: {value!r:.80} does not match {schema['pattern']!r}")
    if isinstance(value, list):
        if len(value) < schema.get("minItems", 0):
            errors.append(f"{where}: {len(value)} items, expected at least {schema['minItems']}")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            errors.append(f"{where}: {len(value)} items, expected at most {schema['maxItems']}")
        if "items" in schema:
            for i, item in enumerate(value):
                errors += _check(item, schema["items"], root, (*path, i))
    if isinstance(value, dict):
        for key in schema.get("required", ()):
            if key not in value:
                errors.append(f"{where}: required field {key!r} is missing")
        props = schema.get("properties", {})
        extra = schema.get("additionalProperties", True)
        for key, item in value.items():
            if key in props:
                errors += _check(item, props[key], root, (*path, key))
            elif extra is False:
                errors.append(f"{where}: unexpected field {key!r}")
            elif isinstance(extra, dict):
                errors += _check(item, extra, root, (*path, key))
    return errors


def task_errors(doc: Any, *, use_jsonschema: bool | None = None) -> list[str]:
    """Every way ``doc`` departs from the task.json schema (empty when it conforms).

    Parameters
    ----------
    doc : object
        A parsed ``task.json`` (or the dict :func:`grasptrace.task.task_document` returns).
    use_jsonschema : bool, optional
        Force (True) or forbid (False) the :mod:`jsonschema` package; by default it is used
        when installed.

    Returns
    -------
    list of str
        One sentence per problem, each starting with the JSON pointer of the field.
    """
    schema = task_schema()
    errors = _nonfinite(doc)
    if use_jsonschema is None:
        try:
            import jsonschema  # noqa: F401
        except ImportError:
            use_jsonschema = False
        else:
            use_jsonschema = True
    if use_jsonschema:
        import jsonschema

        validator = jsonschema.Draft202012Validator(schema)
        for e in sorted(validator.iter_errors(doc), key=lambda e: list(map(str, e.path))):
            while e.context:  # anyOf: report the branch that got furthest
                e = jsonschema.exceptions.best_match(e.context)
            errors.append(f"{_where(tuple(e.absolute_path))}: {e.message[:200]}")
    else:
        errors += _check(doc, schema, schema, ())
    return errors


def validate_task(doc: Any, *, use_jsonschema: bool | None = None) -> None:
    """Check a task document against the shipped schema.

    Raises
    ------
    OutputError
        Naming the first field that does not conform (and how many problems there are).
    """
    errors = task_errors(doc, use_jsonschema=use_jsonschema)
    if errors:
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise OutputError(f"task.json does not conform to its schema: {errors[0]}{more}")
