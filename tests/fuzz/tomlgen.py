"""A tiny TOML writer (inline tables and arrays only) and leaf-level mutations of parsed documents."""

from __future__ import annotations

import json
import math
from typing import Any

from hypothesis import strategies as st


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string (surrogates become TOML errors)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def dumps(doc: dict[str, Any]) -> str:
    """`doc` as TOML: one `key = value` line per top-level key."""
    return "".join(f"{json.dumps(str(k))} = {_value(v)}\n" for k, v in doc.items())


# Values a file could hold where another was expected.
leaf_values = st.one_of(
    st.none(),  # None means: delete the key
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.sampled_from([0, -1, 1, 65535, 65536, 10**18]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-12, 1e308, -1e308]),
    st.text(max_size=12),
    st.sampled_from(["", "sim://cb405", "../maps/nowhere.toml", "E", "joystick", "pic", "cb405"]),
    st.lists(st.integers(-5, 5), max_size=3),
    st.lists(st.floats(-10, 10), max_size=3),
    st.dictionaries(st.sampled_from(["x", "y", "theta", "r", "zzz"]), st.floats(-10, 10), max_size=3),
)


def leaf_paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path to a value in `doc` (tables and arrays included, so whole subtrees are replaced too)."""
    paths = [prefix] if prefix else []
    if isinstance(doc, dict):
        for k, v in doc.items():
            paths += leaf_paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            paths += leaf_paths(v, prefix + (i,))
    return paths


def replace(doc: Any, path: tuple[Any, ...], value: Any) -> Any:
    """A copy of `doc` with the value at `path` replaced by `value` (None: deleted, or a new key added)."""
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(doc, dict):
        out = dict(doc)
        if rest:
            out[head] = replace(doc[head], rest, value)
        elif value is None:
            out.pop(head, None)
        else:
            out[head] = value
        return out
    out_list = list(doc)
    if rest:
        out_list[head] = replace(doc[head], rest, value)
    elif value is None:
        del out_list[head]
    else:
        out_list[head] = value
    return out_list


@st.composite
def mutated_documents(draw: st.DrawFn, doc: dict[str, Any], max_edits: int = 3) -> dict[str, Any]:
    """`doc` with 1..max_edits values replaced, deleted, or unknown keys added."""
    for _ in range(draw(st.integers(1, max_edits))):
        paths = leaf_paths(doc)
        if not paths or draw(st.integers(0, 9)) == 0:
            value = draw(leaf_values)
            if value is not None:
                doc = dict(doc, **{draw(st.sampled_from(["zz_unknown", "map", "events", "name"])): value})
            continue
        path = draw(st.sampled_from(paths))
        doc = replace(doc, path, draw(leaf_values))
    return doc
