"""The TSK engine: membership shapes, inference, and the load-time validation of rule bases."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from wheelchaird.errors import ConfigError
from wheelchaird.fuzzy import FuzzyVariable, Rule, RuleBase, RuleBaseError, Triangle, load_rulebase

ROOT = Path(__file__).resolve().parents[2]
FUZZY = ROOT / "config" / "fuzzy"


def test_triangle_shape() -> None:
    t = Triangle(0.0, 1.0, 3.0)
    assert t(-1.0) == 0.0 and t(0.0) == 0.0
    assert t(0.5) == pytest.approx(0.5)
    assert t(1.0) == 1.0
    assert t(2.0) == pytest.approx(0.5)
    assert t(3.0) == 0.0 and t(4.0) == 0.0


def test_shoulders_stay_at_one_beyond_the_peak() -> None:
    left, right = Triangle(0.25, 0.25, 0.75), Triangle(0.75, 1.5, 1.5)
    assert left(0.0) == 1.0 and left(0.5) == pytest.approx(0.5) and left(0.75) == 0.0
    assert right(3.0) == 1.0 and right(1.125) == pytest.approx(0.5) and right(0.75) == 0.0


@pytest.mark.parametrize("abc", [(1.0, 0.0, 2.0), (0.0, 2.0, 1.0), (1.0, 1.0, 1.0), (0.0, math.nan, 1.0)])
def test_malformed_triangles_are_refused(abc: tuple[float, float, float]) -> None:
    with pytest.raises(ValueError):
        Triangle(*abc)


def _one_input_rb(**kw: object) -> RuleBase:
    x = FuzzyVariable("x", {"lo": Triangle(0.0, 0.0, 1.0), "hi": Triangle(0.0, 1.0, 1.0)}, 0.0, 1.0)
    rules = [Rule("rule 1", {"x": "lo"}, {"y": "A"}), Rule("rule 2", {"x": "hi"}, {"y": "B"})]
    return RuleBase([x], ["y"], rules, {"A": 0.0, "B": 10.0}, **kw)  # type: ignore[arg-type]


def test_weighted_mean_of_constants() -> None:
    rb = _one_input_rb()
    assert rb.evaluate({"x": 0.3})["y"] == pytest.approx(3.0)
    assert rb.evaluate({"x": 5.0})["y"] == pytest.approx(10.0)  # clamped to the range


def test_nan_input_is_a_stop_not_nan() -> None:
    rb = _one_input_rb()
    assert rb.evaluate({"x": math.nan}) == {"y": 0.0}


def test_nothing_firing_at_run_time_is_a_stop() -> None:
    # Coverage is checked over the range; a rule base built on a partition
    # with a hole is refused, so build a valid one and feed a zero-strength
    # point by disabling all rules through an impossible antecedent pair.
    x = FuzzyVariable("x", {"a": Triangle(0.0, 0.0, 1.0), "b": Triangle(0.0, 1.0, 1.0)}, 0.0, 1.0)
    y = FuzzyVariable("y", {"a": Triangle(0.0, 0.0, 1.0), "b": Triangle(0.0, 1.0, 1.0)}, 0.0, 1.0)
    rules = [
        Rule("r1", {"x": "a", "y": "a"}, {"o": "P"}),
        Rule("r2", {"x": "b", "y": "b"}, {"o": "P"}),
        Rule("r3", {"x": "a", "y": "b"}, {"o": "P"}),
    ]
    # (x=1, y=0) fires nothing: the coverage check must see it.
    with pytest.raises(RuleBaseError, match="incomplete coverage: no rule fires at x=1, y=0"):
        RuleBase([x, y], ["o"], rules, {"P": 100.0})


def test_min_conjunction() -> None:
    x = FuzzyVariable("x", {"a": Triangle(0.0, 0.0, 1.0), "b": Triangle(0.0, 1.0, 1.0)}, 0.0, 1.0)
    y = FuzzyVariable("y", {"a": Triangle(0.0, 0.0, 1.0), "b": Triangle(0.0, 1.0, 1.0)}, 0.0, 1.0)
    rules = [Rule(f"r{i}{j}", {"x": i, "y": j}, {"o": "P" if (i, j) == ("b", "b") else "Z"}) for i in "ab" for j in "ab"]
    prod = RuleBase([x, y], ["o"], rules, {"P": 1.0, "Z": 0.0}, conjunction="product")
    mini = RuleBase([x, y], ["o"], rules, {"P": 1.0, "Z": 0.0}, conjunction="min")
    assert prod.evaluate({"x": 0.5, "y": 0.5})["o"] == pytest.approx(0.25)
    # min: strengths 0.5 each, the mean of (0, 0, 0, 1)
    assert mini.evaluate({"x": 0.5, "y": 0.5})["o"] == pytest.approx(0.25)
    assert prod.evaluate({"x": 0.8, "y": 0.4})["o"] == pytest.approx(0.32)
    assert mini.evaluate({"x": 0.8, "y": 0.4})["o"] == pytest.approx(0.4 / (0.2 + 0.2 + 0.6 + 0.4))


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "rb.toml"
    p.write_text(text)
    return p


GOOD = """
name = "t"
output_unit = "mm/s"
rules = [
  { when = { x = "lo" }, then = { y = "A" } },
  { when = { x = "hi" }, then = { y = "B" } },
]
[inputs.x]
range = [0.0, 1.0]
terms = { lo = [0.0, 0.0, 1.0], hi = [0.0, 1.0, 1.0] }
[outputs]
y = "an output"
[singletons]
A = 0.0
B = 100.0
"""


def test_load_good_file(tmp_path: Path) -> None:
    rb = load_rulebase(_write(tmp_path, GOOD))
    assert rb.evaluate({"x": 0.25})["y"] == pytest.approx(25.0)


@pytest.mark.parametrize(
    ("old", "new", "expect"),
    [
        ('then = { y = "B" }', 'then = { y = "C" }', r"rule 2: unknown singleton 'C'"),
        ('{ x = "hi" }', '{ x = "mid" }', r"rule 2: unknown term 'mid' of input 'x'"),
        ('{ x = "hi" }', '{ z = "hi" }', r"rule 2: unknown input 'z'"),
        ("hi = [0.0, 1.0, 1.0]", "hi = [1.0, 0.5, 1.0]", r"input 'x' term 'hi'.*a <= b <= c"),
        (
            "lo = [0.0, 0.0, 1.0], hi = [0.0, 1.0, 1.0]",
            "lo = [0.0, 0.0, 0.4], hi = [0.5, 1.0, 1.0]",
            r"incomplete coverage: no rule fires at x=0.4",
        ),
        ('{ x = "hi" }, then = { y = "B" }', '{ x = "lo" }, then = { y = "B" }', r"rule 2: has the same antecedent as rule 1"),
        ('then = { y = "B" }', "then = { }", r"rule 2: gives no conclusion"),
        ("range = [0.0, 1.0]", "range = [0.0, 1.0]\nextra = 1", r"inputs.x.extra"),
        ("A = 0.0", 'A = "fast"', r"singletons.A"),
    ],
)
def test_validation_errors_name_file_and_rule_or_term(tmp_path: Path, old: str, new: str, expect: str) -> None:
    assert old in GOOD
    p = _write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ConfigError, match=expect) as info:
        load_rulebase(p)
    assert str(p) in str(info.value)


def test_missing_and_broken_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_rulebase(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_rulebase(_write(tmp_path, "name = ["))


@pytest.mark.parametrize("name", ["avoid", "seek"])
def test_shipped_rule_bases_load(name: str) -> None:
    rb = load_rulebase(FUZZY / f"{name}.toml")
    assert rb.name == name and rb.output_unit == "mm/s"


@given(
    st.floats(-1.0, 4.0, allow_nan=False),
    st.floats(-1.0, 4.0, allow_nan=False),
    st.floats(-1.0, 4.0, allow_nan=False),
)
def test_avoid_output_is_finite_and_within_the_singletons(dl: float, df: float, dr: float) -> None:
    rb = load_rulebase(FUZZY / "avoid.toml")
    inf = rb.infer({"dl": dl, "df": df, "dr": dr})
    assert inf.fired
    for v in inf.outputs.values():
        assert -1e-9 <= v <= 250.0 + 1e-9


@given(st.floats(0.0, 50.0), st.floats(-math.pi, math.pi))
def test_seek_output_fires_everywhere(d: float, phi: float) -> None:
    rb = load_rulebase(FUZZY / "seek.toml")
    inf = rb.infer({"d": d, "phi": phi})
    assert inf.fired
    assert all(-250.0 - 1e-9 <= v <= 250.0 + 1e-9 for v in inf.outputs.values())
