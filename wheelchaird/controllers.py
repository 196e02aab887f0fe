"""The two fuzzy controllers of the paper: obstacle avoidance (Table 1) and goal seeking, in m/s."""

from __future__ import annotations

import math
from pathlib import Path

from wheelchaird.errors import ConfigError
from wheelchaird.fuzzy import RuleBase, load_rulebase
from wheelchaird.localisation.odometry import wrap_angle

__all__ = ["AvoidController", "SeekController", "DEFAULT_FUZZY_DIR"]

DEFAULT_FUZZY_DIR = Path(__file__).resolve().parent.parent / "config" / "fuzzy"

_UNIT_TO_M_S = {"mm/s": 1e-3, "m/s": 1.0}


def _check(rb: RuleBase, inputs: set[str], outputs: set[str]) -> float:
    have_in = {v.name for v in rb.inputs}
    if have_in != inputs or set(rb.outputs) != outputs:
        raise ConfigError(
            f"{rb.source}: expected inputs {sorted(inputs)} and outputs {sorted(outputs)}, "
            f"got {sorted(have_in)} and {sorted(rb.outputs)}"
        )
    if rb.output_unit not in _UNIT_TO_M_S:
        raise ConfigError(f"{rb.source}: output_unit must be one of {sorted(_UNIT_TO_M_S)}, not {rb.output_unit!r}")
    return _UNIT_TO_M_S[rb.output_unit]


class AvoidController:
    """Table 1: (dl, df, dr) in metres -> (left, right) wheel speeds in m/s.

    A range of None (no echo) is far: the variable's upper range limit. A NaN
    range gives a stop (0, 0), as does a point where nothing fires.
    """

    def __init__(self, rulebase: RuleBase) -> None:
        self.rulebase = rulebase
        self._scale = _check(rulebase, {"dl", "df", "dr"}, {"Vd", "Vg"})
        self._far = {n: float(rulebase.input(n).hi) for n in ("dl", "df", "dr")}  # type: ignore[arg-type]

    @classmethod
    def from_config(cls, path: Path | str = DEFAULT_FUZZY_DIR / "avoid.toml") -> AvoidController:
        return cls(load_rulebase(path))

    def command(self, dl_m: float | None, df_m: float | None, dr_m: float | None) -> tuple[float, float]:
        far = self._far
        out = self.rulebase.evaluate(
            {
                "dl": far["dl"] if dl_m is None else dl_m,
                "df": far["df"] if df_m is None else df_m,
                "dr": far["dr"] if dr_m is None else dr_m,
            }
        )
        left, right = out["Vg"] * self._scale, out["Vd"] * self._scale
        if not (math.isfinite(left) and math.isfinite(right)):
            return 0.0, 0.0
        return left, right


class SeekController:
    """Goal seeking: (d, phi) -> (left, right) m/s; stops inside the goal tolerance.

    phi is the goal's bearing relative to the heading (positive = left),
    wrapped here to (-pi, pi]; non-finite inputs give a stop.
    """

    def __init__(self, rulebase: RuleBase, goal_tolerance_m: float = 0.25) -> None:
        if not (math.isfinite(goal_tolerance_m) and goal_tolerance_m >= 0.0):
            raise ValueError(f"goal_tolerance_m must be >= 0, got {goal_tolerance_m}")
        self.rulebase = rulebase
        self.goal_tolerance_m = float(goal_tolerance_m)
        self._scale = _check(rulebase, {"d", "phi"}, {"Vd", "Vg"})

    @classmethod
    def from_config(
        cls, path: Path | str = DEFAULT_FUZZY_DIR / "seek.toml", goal_tolerance_m: float = 0.25
    ) -> SeekController:
        return cls(load_rulebase(path), goal_tolerance_m)

    def arrived(self, d_m: float) -> bool:
        return math.isfinite(d_m) and d_m <= self.goal_tolerance_m

    def command(self, d_m: float, phi_rad: float) -> tuple[float, float]:
        if not (math.isfinite(d_m) and math.isfinite(phi_rad)) or d_m < 0.0 or self.arrived(d_m):
            return 0.0, 0.0
        out = self.rulebase.evaluate({"d": d_m, "phi": wrap_angle(phi_rad)})
        left, right = out["Vg"] * self._scale, out["Vd"] * self._scale
        if not (math.isfinite(left) and math.isfinite(right)):
            return 0.0, 0.0
        return left, right

    def turn(self, phi_rad: float) -> tuple[float, float]:
        """A turn on the spot towards bearing phi: the rule base's row for d = N (d = 0), which
        turns without going forward; `command` would call d = 0 arrived and stop."""
        if not math.isfinite(phi_rad):
            return 0.0, 0.0
        out = self.rulebase.evaluate({"d": 0.0, "phi": wrap_angle(phi_rad)})
        left, right = out["Vg"] * self._scale, out["Vd"] * self._scale
        if not (math.isfinite(left) and math.isfinite(right)):
            return 0.0, 0.0
        return left, right

    def command_to(self, pose: tuple[float, float, float], goal: tuple[float, float]) -> tuple[float, float]:
        """Eq. 2-4 then `command`: the speeds that drive from `pose` towards `goal`."""
        d, phi = goal_polar(pose, goal)
        return self.command(d, phi)


def goal_polar(pose: tuple[float, float, float], goal: tuple[float, float]) -> tuple[float, float]:
    """Eq. 2-4: distance to the goal and its bearing relative to the heading, wrapped to (-pi, pi]."""
    x, y, th = pose
    dx, dy = goal[0] - x, goal[1] - y
    return math.hypot(dx, dy), wrap_angle(math.atan2(dy, dx) - th)
