"""The fast telemetry line is the careful one, byte for byte: `json.dumps(to_json_value(record))`.

Random records the way the daemon builds them (str keys, floats, None, lists,
the stage times) and the unusual ones (NaN and infinities, numpy scalars and
arrays, tuples, paths, int, bool and None keys, dict and list subclasses),
nested: the same text, or the same error.
"""

from __future__ import annotations

import collections
import json
import math
from pathlib import PurePosixPath
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wheelchaird.telemetry import _dumps, to_json_value


def careful(obj: Any) -> str:
    """The line as it was written before the fast path (commit 7febfd2)."""
    return json.dumps(to_json_value(obj), allow_nan=False, separators=(",", ":"))


floats = st.floats(allow_nan=True, allow_infinity=True)
scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**70), 2**70), floats, st.text(max_size=5),
    floats.map(np.float64), st.floats(width=32).map(np.float32), st.integers(-1000, 1000).map(np.int64),
    st.booleans().map(np.bool_), st.just(PurePosixPath("/var/log/x.jsonl")), st.just(-0.0),
    st.lists(floats, max_size=4).map(lambda v: np.array(v, dtype=float)),
    st.lists(st.integers(-5, 5), max_size=3).map(np.array),
)
odd_keys = st.one_of(st.integers(-3, 3), st.booleans(), st.none(), st.floats(allow_nan=False))
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.lists(inner, max_size=3).map(tuple),
        st.dictionaries(st.text(max_size=4), inner, max_size=4),
        st.dictionaries(st.one_of(st.text(max_size=3), odd_keys), inner, max_size=3),
        st.dictionaries(st.text(max_size=3), inner, max_size=3).map(collections.OrderedDict),
        st.lists(inner, max_size=3).map(collections.UserList),
    ),
    max_leaves=25,
)


def _outcome(fn: Any, obj: Any) -> tuple[str, str]:
    try:
        return ("ok", fn(obj))
    except (TypeError, ValueError) as exc:
        return (type(exc).__name__, str(exc))


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.text(max_size=6), values, max_size=8))
def test_any_record_is_written_as_the_careful_path_writes_it(record: dict[str, Any]) -> None:
    assert _outcome(_dumps, record) == _outcome(careful, record)


@pytest.mark.slow
@settings(max_examples=5000, deadline=None)
@given(st.dictionaries(st.text(max_size=6), values, max_size=8))
def test_many_records_are_written_as_the_careful_path_writes_them(record: dict[str, Any]) -> None:
    assert _outcome(_dumps, record) == _outcome(careful, record)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.none(), st.floats(0.0, 3.0), st.just(math.nan)), min_size=6, max_size=6),
       st.lists(st.floats(-50, 50), min_size=3, max_size=3), st.floats(0, 5), st.booleans())
def test_a_cycle_record_is_written_as_the_careful_path_writes_it(ranges: list[float | None], pose: list[float],
                                                                 ms: float, with_numpy: bool) -> None:
    cov = np.diag([ms, ms / 2.0, math.inf if ms > 4.9 else ms / 3.0])
    record = {"type": "cycle", "k": 7, "t": 7.0, "mode": "seek", "pose": np.array(pose) if with_numpy else pose,
              "cov": cov if with_numpy else cov.tolist(), "ranges": ranges, "cmd": (0.25, 0.2), "goal": None,
              "stage_ms": {"poll": ms, "sense": ms / 7.0}, "calib": {"left": 1.0, "right": np.float64(0.99)}}
    assert _dumps(record) == careful(record)
