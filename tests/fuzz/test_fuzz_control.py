"""Fuzz the control-socket parser: random and mutated request lines raise only RequestError."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from tests.fuzz.budget import fuzz_settings
from tests.fuzz.mutate import mutated_bytes, mutated_text
from wheelchaird.control import COMMANDS, RequestError, parse_request

FUZZ = fuzz_settings(200)

VALID_LINES = [
    '{"cmd": "status"}',
    '{"cmd": "pose", "x": -6.0, "y": -5.0, "theta": 3.14159}',
    '{"cmd": "goto", "x": 2.0, "y": 0.0}',
    '{"cmd": "stop"}',
    '{"cmd": "manual"}',
    '{"cmd": "resume"}',
]

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8) | st.sampled_from(COMMANDS),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from(["cmd", "x", "y", "theta", "z"]) | st.text(max_size=4), inner, max_size=5),
    max_leaves=12,
)


def _check_accepted(request) -> None:  # type: ignore[no-untyped-def]
    """A request that parses is one of the six, with finite numbers only."""
    assert request.cmd in COMMANDS
    for name in ("x", "y", "theta"):
        value = getattr(request, name, 0.0)
        assert isinstance(value, float) and math.isfinite(value)


def _parse(line: bytes | str) -> None:
    try:
        request = parse_request(line)
    except RequestError as err:
        assert str(err)  # the reply says why
    else:
        _check_accepted(request)


@FUZZ
@given(st.binary(max_size=300))
@example(b"\xff\xfe")
@example(b"[" * 10000)
@example(b'{"cmd": "goto", "x": 1e999, "y": 0}')
def test_random_bytes_raise_only_request_error(line: bytes) -> None:
    _parse(line)


@FUZZ
@given(st.sampled_from(VALID_LINES).flatmap(lambda s: mutated_bytes(s.encode(), max_edits=5)))
def test_mutated_request_bytes_raise_only_request_error(line: bytes) -> None:
    _parse(line)


@FUZZ
@given(st.sampled_from(VALID_LINES).flatmap(lambda s: mutated_text(s, max_edits=5)))
def test_mutated_request_text_raise_only_request_error(line: str) -> None:
    _parse(line)


@FUZZ
@given(json_values)
def test_any_json_value_raises_only_request_error(value) -> None:  # type: ignore[no-untyped-def]
    _parse(json.dumps(value))


@FUZZ
@given(
    st.sampled_from(COMMANDS),
    st.dictionaries(st.sampled_from(["x", "y", "theta", "extra"]), st.one_of(st.floats(), st.integers(), st.text(max_size=3), st.none(), st.booleans())),
)
def test_every_command_with_random_fields_raises_only_request_error(cmd: str, fields: dict) -> None:  # type: ignore[type-arg]
    _parse(json.dumps(dict(fields, cmd=cmd)))


def test_str_with_lone_surrogate_raises_request_error() -> None:
    with pytest.raises(RequestError):
        parse_request('{"cmd": "stop", "x": "\ud800"}')
