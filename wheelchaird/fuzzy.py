"""Zero-order Takagi-Sugeno-Kang fuzzy engine: triangular terms, constant conclusions, rule bases as TOML data.

Inference (docs/navigation.md, "Fuzzy engine"):
- every input is clamped to its variable's range, then fuzzified by triangles;
- a rule's firing strength is the t-norm of its antecedent memberships: the
  algebraic product by default (``conjunction = "product"``), or the minimum;
- each output is the firing-strength-weighted mean of the rules' constants;
- when no rule fires (or an input is NaN) every output is 0: a stop, never NaN.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from wheelchaird.chairconfig import format_validation_error, read_toml
from wheelchaird.errors import ConfigError

__all__ = [
    "FuzzyVariable",
    "Inference",
    "Rule",
    "RuleBase",
    "RuleBaseError",
    "Triangle",
    "load_rulebase",
    "to_fll",
]

Conjunction = Literal["product", "min"]


class RuleBaseError(ConfigError):
    """A rule base is inconsistent: the message names the file, the rule or the term."""


@dataclass(frozen=True, slots=True)
class Triangle:
    """Triangular membership function with feet a, c and peak b (a <= b <= c, a < c).

    A shoulder is a triangle with a == b (left shoulder: 1 for every x <= b)
    or b == c (right shoulder: 1 for every x >= b); that is how the terms at
    the ends of a variable's range stay at 1 beyond it.
    """

    a: float
    b: float
    c: float

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.a, self.b, self.c)):
            raise ValueError(f"triangle ({self.a}, {self.b}, {self.c}) has a non-finite point")
        if not (self.a <= self.b <= self.c) or not self.a < self.c:
            raise ValueError(f"triangle ({self.a}, {self.b}, {self.c}) needs a <= b <= c and a < c")

    @property
    def left_shoulder(self) -> bool:
        return self.a == self.b

    @property
    def right_shoulder(self) -> bool:
        return self.b == self.c

    def __call__(self, x: float) -> float:
        a, b, c = self.a, self.b, self.c
        if x <= b:
            if a == b:
                return 1.0
            if x <= a:
                return 0.0
            return (x - a) / (b - a)
        if b == c:
            return 1.0
        if x >= c:
            return 0.0
        return (c - x) / (c - b)

    def grid(self, x: np.ndarray) -> np.ndarray:
        """Vectorised membership (used by the coverage check, not at run time)."""
        return np.array([self(float(v)) for v in x])


@dataclass(frozen=True)
class FuzzyVariable:
    """An input variable: its terms and the range inputs are clamped to."""

    name: str
    terms: dict[str, Triangle]
    lo: float | None = None
    hi: float | None = None
    unit: str = ""

    def __post_init__(self) -> None:
        if not self.terms:
            raise ValueError(f"input {self.name!r} has no terms")
        if self.lo is None:
            object.__setattr__(self, "lo", min(t.a for t in self.terms.values()))
        if self.hi is None:
            object.__setattr__(self, "hi", max(t.c for t in self.terms.values()))
        assert self.lo is not None and self.hi is not None
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo < self.hi):
            raise ValueError(f"input {self.name!r} has an empty or non-finite range [{self.lo}, {self.hi}]")

    def breakpoints(self) -> list[float]:
        """The range ends and every term breakpoint inside the range, sorted."""
        assert self.lo is not None and self.hi is not None
        pts = {self.lo, self.hi}
        for t in self.terms.values():
            pts.update(v for v in (t.a, t.b, t.c) if self.lo <= v <= self.hi)
        return sorted(pts)


@dataclass(frozen=True)
class Rule:
    """IF input is term AND ... THEN output is singleton, ...; omitted inputs do not matter."""

    label: str
    when: dict[str, str]
    then: dict[str, str]


@dataclass(frozen=True)
class Inference:
    """One evaluation with its diagnostics."""

    outputs: dict[str, float]
    total_strength: float
    strengths: tuple[float, ...]

    @property
    def fired(self) -> bool:
        return self.total_strength > 0.0


@dataclass
class RuleBase:
    """A validated zero-order TSK rule base, compiled for fast evaluation."""

    inputs: Sequence[FuzzyVariable]
    outputs: Sequence[str]
    rules: Sequence[Rule]
    singletons: Mapping[str, float]
    conjunction: Conjunction = "product"
    name: str = "rulebase"
    source: str = "<memory>"
    output_unit: str = ""
    descriptions: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.inputs = tuple(self.inputs)
        self.outputs = tuple(self.outputs)
        self.rules = tuple(self.rules)
        self.singletons = dict(self.singletons)
        self._validate()
        self._compile()
        self._check_coverage()

    # -- validation -------------------------------------------------------
    def _fail(self, where: str, what: str) -> RuleBaseError:
        return RuleBaseError(f"{self.source}: {where}: {what}")

    def _validate(self) -> None:
        if self.conjunction not in ("product", "min"):
            raise self._fail("conjunction", f"must be 'product' or 'min', not {self.conjunction!r}")
        if not self.inputs:
            raise self._fail("inputs", "no input variables")
        if not self.outputs:
            raise self._fail("outputs", "no output variables")
        names = [v.name for v in self.inputs]
        if len(set(names)) != len(names):
            raise self._fail("inputs", f"duplicate input names {names}")
        if len(set(self.outputs)) != len(self.outputs):
            raise self._fail("outputs", f"duplicate output names {list(self.outputs)}")
        for name, value in self.singletons.items():
            if not math.isfinite(value):
                raise self._fail(f"singleton {name!r}", f"value {value} is not finite")
        for var in self.inputs:
            assert var.lo is not None and var.hi is not None
            for tname, tri in var.terms.items():
                if tri.c < var.lo or tri.a > var.hi or (tri.c == var.lo and not tri.right_shoulder) or (
                    tri.a == var.hi and not tri.left_shoulder
                ):
                    raise self._fail(
                        f"input {var.name!r} term {tname!r}",
                        f"triangle ({tri.a}, {tri.b}, {tri.c}) lies outside the range [{var.lo}, {var.hi}]",
                    )
        if not self.rules:
            raise self._fail("rules", "no rules")
        by_name = {v.name: v for v in self.inputs}
        seen: dict[tuple[tuple[str, str], ...], str] = {}
        for rule in self.rules:
            if not rule.when:
                raise self._fail(rule.label, "has no antecedent")
            for iname, tname in rule.when.items():
                if iname not in by_name:
                    raise self._fail(rule.label, f"unknown input {iname!r} (known: {', '.join(names)})")
                if tname not in by_name[iname].terms:
                    known = ", ".join(by_name[iname].terms)
                    raise self._fail(rule.label, f"unknown term {tname!r} of input {iname!r} (known: {known})")
            for oname, sname in rule.then.items():
                if oname not in self.outputs:
                    raise self._fail(rule.label, f"unknown output {oname!r} (known: {', '.join(self.outputs)})")
                if sname not in self.singletons:
                    known = ", ".join(self.singletons)
                    raise self._fail(rule.label, f"unknown singleton {sname!r} for output {oname!r} (known: {known})")
            missing = [o for o in self.outputs if o not in rule.then]
            if missing:
                raise self._fail(rule.label, f"gives no conclusion for output(s) {missing}")
            key = tuple(sorted(rule.when.items()))
            if key in seen:
                raise self._fail(rule.label, f"has the same antecedent as {seen[key]}")
            seen[key] = rule.label

    def _compile(self) -> None:
        index = {v.name: i for i, v in enumerate(self.inputs)}
        self._term_names = [list(v.terms) for v in self.inputs]
        self._terms = [tuple(v.terms.values()) for v in self.inputs]
        self._bounds = [(float(v.lo), float(v.hi)) for v in self.inputs]  # type: ignore[arg-type]
        self._names = [v.name for v in self.inputs]
        compiled = []
        for rule in self.rules:
            ante = tuple((index[i], self._term_names[index[i]].index(t)) for i, t in rule.when.items())
            cons = tuple(float(self.singletons[rule.then[o]]) for o in self.outputs)
            compiled.append((ante, cons))
        self._compiled = tuple(compiled)

    def _check_coverage(self) -> None:
        """Every point of the input box fires at least one rule.

        Memberships are piecewise linear between breakpoints, so on each open
        cell between consecutive breakpoints a term is either zero throughout
        or positive throughout. Checking every breakpoint and every cell
        midpoint (per input, on the product grid) is therefore exact.
        """
        axes = []
        for var in self.inputs:
            bp = var.breakpoints()
            mids = [(x0 + x1) / 2.0 for x0, x1 in zip(bp, bp[1:])]
            axes.append(np.array(sorted(bp + mids)))
        mus = [np.stack([t.grid(ax) for t in terms], axis=1) for ax, terms in zip(axes, self._terms)]
        shape = tuple(len(ax) for ax in axes)
        total = np.zeros(shape)
        n = len(axes)
        for ante, _ in self._compiled:
            w = np.ones(shape)
            for i, ti in ante:
                m = mus[i][:, ti].reshape([-1 if k == i else 1 for k in range(n)])
                w = w * m if self.conjunction == "product" else np.minimum(w, m)
            total += w
        holes = np.argwhere(total <= 0.0)
        if holes.size:
            idx = holes[0]
            where = ", ".join(f"{v.name}={axes[k][idx[k]]:.6g}" for k, v in enumerate(self.inputs))
            raise self._fail("rules", f"incomplete coverage: no rule fires at {where} ({len(holes)} grid points)")

    # -- inference --------------------------------------------------------
    def infer(self, inputs: Mapping[str, float]) -> Inference:
        """Evaluate with diagnostics; a missing input is a KeyError, NaN gives a stop."""
        mus: list[tuple[float, ...]] = []
        for name, (lo, hi), terms in zip(self._names, self._bounds, self._terms):
            x = float(inputs[name])
            if math.isnan(x):
                return self._stop(0.0, ())
            x = lo if x < lo else hi if x > hi else x
            mus.append(tuple([t(x) for t in terms]))
        n_out = len(self.outputs)
        acc = [0.0] * n_out
        total = 0.0
        strengths = []
        keep = strengths.append
        product = self.conjunction == "product"
        # (the conjunction chosen once, not per term; the sums in the rules' order, as written out)
        for ante, cons in self._compiled:
            w = 1.0
            if product:
                for i, ti in ante:
                    w = w * mus[i][ti]
                    if w == 0.0:
                        break
            else:
                for i, ti in ante:
                    m = mus[i][ti]
                    w = m if m < w else w
                    if w == 0.0:
                        break
            keep(w)
            if w > 0.0:
                total += w
                for k in range(n_out):
                    acc[k] += w * cons[k]
        if not total > 0.0:
            return self._stop(0.0, tuple(strengths))
        return Inference({o: acc[k] / total for k, o in enumerate(self.outputs)}, total, tuple(strengths))

    def _stop(self, total: float, strengths: tuple[float, ...]) -> Inference:
        return Inference({o: 0.0 for o in self.outputs}, total, strengths)

    def evaluate(self, inputs: Mapping[str, float]) -> dict[str, float]:
        """Outputs in the rule base's unit; all zero when nothing fires or an input is NaN."""
        return self.infer(inputs).outputs

    def input(self, name: str) -> FuzzyVariable:
        for v in self.inputs:
            if v.name == name:
                return v
        raise KeyError(name)


# -- the TOML file ---------------------------------------------------------


class _InputFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    description: str = ""
    unit: str = ""
    range: tuple[float, float]
    terms: dict[str, tuple[float, float, float]] = Field(min_length=1)


class _RuleFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    n: int | None = None
    when: dict[str, str]
    then: dict[str, str]


class _RuleBaseFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    description: str = ""
    conjunction: Conjunction = "product"
    output_unit: Literal["mm/s", "m/s", ""] = ""
    inputs: dict[str, _InputFile] = Field(min_length=1)
    outputs: dict[str, str] = Field(min_length=1)  # name -> description
    singletons: dict[str, float] = Field(min_length=1)
    rules: list[_RuleFile] = Field(min_length=1)


def load_rulebase(path: Path | str) -> RuleBase:
    """Load a rule base from TOML (config/fuzzy/*.toml) and validate it.

    Errors (ConfigError / RuleBaseError) name the file and the rule, term or
    field: unknown inputs, terms or singletons, malformed triangles, duplicate
    antecedents, and input points where no rule fires.
    """
    source = str(path)
    data = read_toml(path)
    try:
        spec = _RuleBaseFile.model_validate(data)
    except ValidationError as exc:
        raise RuleBaseError(format_validation_error(source, exc)) from exc
    variables = []
    for iname, ispec in spec.inputs.items():
        terms = {}
        for tname, (a, b, c) in ispec.terms.items():
            try:
                terms[tname] = Triangle(a, b, c)
            except ValueError as exc:
                raise RuleBaseError(f"{source}: input {iname!r} term {tname!r}: {exc}") from exc
        try:
            variables.append(FuzzyVariable(iname, terms, ispec.range[0], ispec.range[1], ispec.unit))
        except ValueError as exc:
            raise RuleBaseError(f"{source}: input {iname!r}: {exc}") from exc
    rules = [
        Rule(f"rule {r.n if r.n is not None else k + 1}", dict(r.when), dict(r.then)) for k, r in enumerate(spec.rules)
    ]
    descriptions = {"": spec.description, **{k: v.description for k, v in spec.inputs.items()}, **spec.outputs}
    return RuleBase(
        variables,
        list(spec.outputs),
        rules,
        spec.singletons,
        conjunction=spec.conjunction,
        name=spec.name,
        source=source,
        output_unit=spec.output_unit,
        descriptions=descriptions,
    )


# -- fuzzylite export ------------------------------------------------------


def _fll_ident(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "_." else "_" for ch in name) or "_"


def to_fll(rb: RuleBase) -> str:
    """The rule base in fuzzylite's FLL: TakagiSugeno, Constant terms, same conjunction, WeightedAverage.

    Inputs are exported with ``lock-range: true`` (this engine clamps inputs to
    the range); shoulders at the range ends are plain Triangles there, and a
    shoulder inside the range is exported as a Ramp (1 beyond its peak).
    """

    def num(v: float) -> str:
        return repr(float(v))

    out = [f"Engine: {_fll_ident(rb.name)}"]
    if rb.descriptions.get(""):
        out.append(f"  description: {' '.join(rb.descriptions[''].split())}")
    for var in rb.inputs:
        assert var.lo is not None and var.hi is not None
        out += [f"InputVariable: {_fll_ident(var.name)}"]
        if rb.descriptions.get(var.name):
            out.append(f"  description: {' '.join(rb.descriptions[var.name].split())}")
        out += ["  enabled: true", f"  range: {num(var.lo)} {num(var.hi)}", "  lock-range: true"]
        for tname, t in var.terms.items():
            if t.left_shoulder and t.a > var.lo:
                term = f"Ramp {num(t.c)} {num(t.b)}"
            elif t.right_shoulder and t.c < var.hi:
                term = f"Ramp {num(t.a)} {num(t.b)}"
            else:
                term = f"Triangle {num(t.a)} {num(t.b)} {num(t.c)}"
            out.append(f"  term: {_fll_ident(tname)} {term}")
    used = sorted({s for r in rb.rules for s in r.then.values()}, key=lambda s: rb.singletons[s])
    values = [rb.singletons[s] for s in used]
    lo, hi = min(values), max(values)
    for oname in rb.outputs:
        out += [
            f"OutputVariable: {_fll_ident(oname)}",
            "  enabled: true",
            f"  range: {num(lo)} {num(hi if hi > lo else lo + 1.0)}",
            "  lock-range: false",
            "  aggregation: none",
            "  defuzzifier: WeightedAverage TakagiSugeno",
            "  default: 0.000000",
            "  lock-previous: false",
        ]
        for s in used:
            out.append(f"  term: {_fll_ident(s)} Constant {num(rb.singletons[s])}")
    conj = "AlgebraicProduct" if rb.conjunction == "product" else "Minimum"
    out += [
        f"RuleBlock: {_fll_ident(rb.name)}",
        "  enabled: true",
        f"  conjunction: {conj}",
        "  disjunction: none",
        "  implication: none",
        "  activation: General",
    ]
    for rule in rb.rules:
        ante = " and ".join(f"{_fll_ident(i)} is {_fll_ident(t)}" for i, t in rule.when.items())
        cons = " and ".join(f"{_fll_ident(o)} is {_fll_ident(rule.then[o])}" for o in rb.outputs)
        out.append(f"  rule: if {ante} then {cons}")
    return "\n".join(out) + "\n"
