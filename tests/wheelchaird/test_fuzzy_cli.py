"""`wheelchaird fuzzy`: eval prints the controllers' speeds, export writes FLL that evaluates the same."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from wheelchaird.controllers import AvoidController, SeekController
from wheelchaird.fuzzy import load_rulebase
from wheelchaird.fuzzy_cli import main

ROOT = Path(__file__).resolve().parents[2]
LINE = re.compile(r"Vd = (-?[\d.]+) mm/s \(right\)  Vg = (-?[\d.]+) mm/s \(left\)")


def _speeds(out: str) -> tuple[float, float]:
    m = LINE.search(out)
    assert m, out
    return float(m.group(1)), float(m.group(2))


def test_eval_avoid_prints_table_1(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "avoid", "--dl", "0.25", "--df", "none", "--dr", "0.75"]) == 0
    assert _speeds(capsys.readouterr().out) == (0.0, 200.0)  # rule 8: W T I -> Z, H


def test_eval_accepts_a_leading_fuzzy_word(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fuzzy", "eval", "avoid", "--dl", "3", "--df", "3", "--dr", "3"]) == 0
    assert _speeds(capsys.readouterr().out) == (250.0, 250.0)


def test_eval_seek_matches_the_controller(capsys: pytest.CaptureFixture[str]) -> None:
    seek = SeekController.from_config()
    for d, phi in [(2.0, 0.3), (0.5, -2.0), (4.0, math.pi)]:
        assert main(["eval", "seek", "--d", str(d), "--phi", str(phi)]) == 0
        vd, vg = _speeds(capsys.readouterr().out)
        left, right = seek.command(d, phi)
        assert (vd, vg) == pytest.approx((round(right * 1000, 1), round(left * 1000, 1)))


def test_eval_seek_inside_tolerance_says_arrived(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "seek", "--d", "0.1", "--phi", "1.0"]) == 0
    out = capsys.readouterr().out
    assert _speeds(out) == (0.0, 0.0) and "arrived" in out


@pytest.mark.parametrize(
    "argv",
    [["eval", "avoid", "--dl", "x", "--df", "1", "--dr", "1"], ["eval", "seek", "--d", "nan", "--phi", "0"], ["export", "park"], []],
)
def test_usage_errors_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    assert capsys.readouterr().err


def test_a_bad_rule_base_is_reported(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "avoid.toml"
    bad.write_text((ROOT / "config" / "fuzzy" / "avoid.toml").read_text().replace('Vg = "VH" } },\n]', 'Vg = "XL" } },\n]'))
    assert main(["export", "avoid", "--rules", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "rule 27" in err and "XL" in err


# -- FLL -----------------------------------------------------------------------


def _parse_fll(text: str):
    """A small, independent reader of the FLL subset the export uses."""
    inputs, outputs, rules, conj = {}, {}, [], None
    current = None
    for raw in text.splitlines():
        line = raw.strip()
        if line.startswith("InputVariable:"):
            current = inputs.setdefault(line.split(":", 1)[1].strip(), {"terms": {}})
        elif line.startswith("OutputVariable:"):
            current = outputs.setdefault(line.split(":", 1)[1].strip(), {"terms": {}})
        elif line.startswith("RuleBlock:"):
            current = None
        elif line.startswith("range:") and current is not None:
            current["range"] = tuple(float(v) for v in line.split()[1:3])
        elif line.startswith("lock-range:") and current is not None:
            current["lock"] = line.split()[1] == "true"
        elif line.startswith("term:") and current is not None:
            _, name, kind, *params = line.split()
            current["terms"][name] = (kind, [float(p) for p in params])
        elif line.startswith("conjunction:"):
            conj = line.split()[1]
        elif line.startswith("defuzzifier:"):
            assert line.split()[1:] == ["WeightedAverage", "TakagiSugeno"]
        elif line.startswith("rule:"):
            m = re.match(r"rule: if (.*) then (.*)", line)
            assert m
            ante = [tuple(p.split(" is ")) for p in m.group(1).split(" and ")]
            cons = [tuple(p.split(" is ")) for p in m.group(2).split(" and ")]
            rules.append((ante, cons))
    return inputs, outputs, rules, conj


def _mu(kind: str, p: list[float], x: float) -> float:
    if kind == "Triangle":
        a, b, c = p
        if x < a or x > c:
            return 0.0
        if x == b:
            return 1.0
        return (x - a) / (b - a) if x < b else (c - x) / (c - b)
    if kind == "Ramp":
        s, e = p
        if s < e:
            return 0.0 if x <= s else 1.0 if x >= e else (x - s) / (e - s)
        return 0.0 if x >= s else 1.0 if x <= e else (s - x) / (s - e)
    raise AssertionError(kind)


def _eval_fll(parsed, values: dict[str, float]) -> dict[str, float]:
    inputs, outputs, rules, conj = parsed
    mu = {}
    for name, var in inputs.items():
        x = values[name]
        if var["lock"]:
            x = min(max(x, var["range"][0]), var["range"][1])
        mu[name] = {t: _mu(k, p, x) for t, (k, p) in var["terms"].items()}
    num = {o: 0.0 for o in outputs}
    den = {o: 0.0 for o in outputs}
    for ante, cons in rules:
        ms = [mu[i][t] for i, t in ante]
        w = math.prod(ms) if conj == "AlgebraicProduct" else min(ms)
        for o, t in cons:
            kind, (value,) = outputs[o]["terms"][t]
            assert kind == "Constant"
            num[o] += w * value
            den[o] += w
    return {o: num[o] / den[o] if den[o] > 0 else 0.0 for o in outputs}


@pytest.mark.parametrize("which", ["avoid", "seek"])
def test_export_is_fll_that_evaluates_like_the_engine(
    which: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / f"{which}.fll"
    assert main(["export", which, "-o", str(out)]) == 0
    text = out.read_text()
    assert text.startswith(f"Engine: {which}\n") and "conjunction: AlgebraicProduct" in text
    assert main(["export", which]) == 0
    assert capsys.readouterr().out == text
    parsed = _parse_fll(text)
    rb = load_rulebase(ROOT / "config" / "fuzzy" / f"{which}.toml")
    assert len(parsed[2]) == len(rb.rules)
    rng = np.random.default_rng(3)
    names = [v.name for v in rb.inputs]
    for _ in range(500):
        values = {n: float(rng.uniform(-0.5, 4.0) if n != "phi" else rng.uniform(-math.pi, math.pi)) for n in names}
        ours = rb.evaluate(values)
        theirs = _eval_fll(parsed, values)
        assert theirs == pytest.approx(ours, abs=1e-9)


def test_avoid_controller_and_cli_share_the_rule_base(capsys: pytest.CaptureFixture[str]) -> None:
    avoid = AvoidController.from_config()
    assert main(["eval", "avoid", "--dl", "0.6", "--df", "0.4", "--dr", "1.2"]) == 0
    vd, vg = _speeds(capsys.readouterr().out)
    left, right = avoid.command(0.6, 0.4, 1.2)
    assert (vd, vg) == pytest.approx((round(right * 1000, 1), round(left * 1000, 1)))


def test_the_exported_avoidance_names_the_papers_year(capsys: pytest.CaptureFixture[str]) -> None:
    """Njah & Jallouli's paper is of 2015 (README, READING.md); the FLL header said 2016."""
    assert main(["export", "avoid"]) == 0
    out = capsys.readouterr().out
    assert "Njah & Jallouli (2015)" in out and "2016" not in out
