"""The lean fuzzy inference gives what the plain one did (tests/wheelchaird/reference/fuzzy_v0.py), bit for bit.

The shipped seek and avoid rule bases, with the product and with the minimum
conjunction, at random inputs, at the terms' corners and beyond the ranges:
the same outputs, total strength and rule strengths.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.wheelchaird.reference import fuzzy_v0 as ref
from wheelchaird.controllers import DEFAULT_FUZZY_DIR
from wheelchaird.fuzzy import RuleBase, load_rulebase


def _pair(name: str, conjunction: str) -> tuple[RuleBase, ref.RuleBase]:
    shipped = load_rulebase(DEFAULT_FUZZY_DIR / f"{name}.toml")
    args = {f.name: getattr(shipped, f.name) for f in dataclasses.fields(shipped)}
    args["conjunction"] = conjunction
    return RuleBase(**args), ref.RuleBase(**args)


PAIRS = [_pair(name, conj) for name in ("seek", "avoid") for conj in ("product", "min")]


def _corners(rb: RuleBase) -> list[list[float]]:
    """Each input's term corners, the ends of its range, and a hair off each."""
    out = []
    for v in rb.inputs:
        xs = {float(v.lo), float(v.hi)}
        for t in v.terms.values():
            xs |= {float(t.a), float(t.b), float(t.c)}
        out.append(sorted(x + d for x in xs for d in (0.0, 1e-12, -1e-12)))
    return out


def _same(new: RuleBase, old: ref.RuleBase, inputs: dict[str, float]) -> None:
    a, b = new.infer(inputs), old.infer(inputs)
    assert np.array([*a.outputs.values(), a.total_strength, *a.strengths]).tobytes() == \
        np.array([*b.outputs.values(), b.total_strength, *b.strengths]).tobytes()
    assert list(a.outputs) == list(b.outputs)


value = st.one_of(st.floats(-20.0, 20.0), st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 1e300]))


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(range(len(PAIRS))), st.lists(value, min_size=3, max_size=3))
def test_random_inputs(which: int, xs: list[float]) -> None:
    new, old = PAIRS[which]
    _same(new, old, {v.name: x for v, x in zip(new.inputs, xs)})


def test_every_corner_of_every_term() -> None:
    fired = 0
    for new, old in PAIRS:
        axes = _corners(new)
        for idx in np.ndindex(*[len(a) for a in axes]):
            inputs = {v.name: axes[k][i] for k, (v, i) in enumerate(zip(new.inputs, idx))}
            _same(new, old, inputs)
            fired += new.infer(inputs).fired
    assert fired > 100  # the corners fire rules (the comparison is not of two stops)
