"""The paper's eq. 19-20: sensor noise from a recording of the chair standing still, as config values.

Stand the chair still in front of walls (every sonar seeing one), record
telemetry for a few minutes, then: for each sonar and each wheel speed, the
mean x^ = (1/N) sum x_i (eq. 19) and the variance s^2 = (1/N) sum (x_i - x^)^2
(eq. 20, the paper's 1/N form) over the samples present (a sonar's `null`,
no echo, is not a sample; it is counted as a dropout).

What goes into `config/wheelchaird.toml` (`[ekf]`, the keys of
`wheelchaird.localisation.ekf.EkfParams`):
- `sigma_range_m`: the R diagonal's sigma_d, one per sensor in the chair
  file's order (the daemon also takes a single value). A sensor that heard
  no echo gets the largest measured sigma, so none is trusted beyond what
  was seen, and a comment names it.
- `dv_left_m_s`, `dv_right_m_s`: the paper models a wheel-speed error as
  uniform on [-dV, dV] (Qmax = dV^2/3, eq. 11), so the dV with the measured
  variance is sqrt(3) * sigma. A chair that stands still with quantised
  encoders measures exactly zero speed: that is no usable dV (the EKF needs
  dV > 0), and the output says so instead of printing 0 (record at a
  constant commanded speed to measure it).
Record at a period no shorter than the PIC's sweep (four rangings, ~0.26 s):
a reading repeated in two cycles would count twice and shrink the variance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wheelchaird.evaluate.trace import Trace

__all__ = ["Calibration", "SampleStats", "calibrate", "format_calibration", "sample_stats"]

STILL_M = 0.01  # the true pose moving more than this is not "standing still"


@dataclass(frozen=True)
class SampleStats:
    """Mean and variance (eq. 19-20) of one channel's samples; `missing` counts nulls."""

    name: str
    n: int
    missing: int
    mean: float
    variance: float

    @property
    def sigma(self) -> float:
        return math.sqrt(self.variance)


def sample_stats(name: str, values: np.ndarray) -> SampleStats:
    """Eq. 19 and eq. 20 (1/N) over the finite values."""
    v = np.asarray(values, dtype=float)
    ok = v[np.isfinite(v)]
    if len(ok) == 0:
        return SampleStats(name, 0, len(v), math.nan, math.nan)
    mean = float(np.mean(ok))
    return SampleStats(name, len(ok), len(v) - len(ok), mean, float(np.mean((ok - mean) ** 2)))


@dataclass(frozen=True)
class Calibration:
    """The figures of one still recording."""

    source: str
    cycles: int
    sonars: list[SampleStats]
    wheels: list[SampleStats]  # left, right
    warnings: list[str]

    @property
    def sigma_range_m(self) -> list[float] | None:
        """Per sensor, in order; a sensor without echoes takes the largest measured sigma."""
        measured = [s.sigma for s in self.sonars if s.n >= 2]
        if not measured:
            return None
        fallback = max(measured)
        return [s.sigma if s.n >= 2 else fallback for s in self.sonars]

    @property
    def dv_m_s(self) -> list[float | None]:
        """(left, right): dV = sqrt(3) sigma, a uniform error with the measured variance."""
        return [math.sqrt(3.0) * s.sigma if s.n >= 2 else None for s in self.wheels]


def calibrate(trace: Trace, skip_s: float = 0.0) -> Calibration:
    """Eq. 19-20 over the cycles after `skip_s` seconds (let the chair settle)."""
    keep = trace.t >= trace.t[0] + skip_s if trace.cycles else np.zeros(0, dtype=bool)
    warnings: list[str] = []
    if not keep.any():
        raise ValueError(f"{trace.path}: no cycles after skipping {skip_s} s")
    if trace.truth is not None:
        truth = trace.truth[keep]
        moved = float(np.nanmax(np.hypot(*(truth[:, :2] - truth[0, :2]).T)))
        if moved > STILL_M:
            warnings.append(f"the chair moved {moved:.3f} m during the recording: not standing still")
    if trace.cmd is not None and np.nanmax(np.abs(trace.cmd[keep])) > 0:
        warnings.append("non-zero wheel speeds were commanded: the figures mix motion into the noise")
    sonars = []
    if trace.ranges is not None:
        for i, sensor in enumerate(trace.sensors):
            stats = sample_stats(sensor.name or f"sensor{i}", trace.ranges[keep, i])
            if stats.n < 2:
                warnings.append(f"sonar {stats.name} heard {stats.n} echoes: no variance (is a wall in its beam?)")
            sonars.append(stats)
    else:
        warnings.append("no ranges in the telemetry")
    wheels = []
    if trace.wheel is not None:
        wheels = [sample_stats(f"wheel {side}", trace.wheel[keep, j]) for j, side in enumerate(("left", "right"))]
    else:
        warnings.append("no measured wheel speeds in the telemetry")
    return Calibration(str(trace.path), int(keep.sum()), sonars, wheels, warnings)


def format_calibration(cal: Calibration) -> str:
    """The figures, then the [ekf] values ready to paste into wheelchaird.toml."""
    lines = [f"# wheelchair-eval calibrate {cal.source}: {cal.cycles} cycles (eq. 19-20, variance 1/N)"]
    for w in cal.warnings:
        lines.append(f"# WARNING: {w}")
    lines.append("# channel        samples  no-echo        mean        sigma     variance")
    for s in [*cal.sonars, *cal.wheels]:
        unit = "m" if s in cal.sonars else "m/s"
        lines.append(
            f"# {s.name:<14} {s.n:7d} {s.missing:8d} {s.mean:11.5f} {unit:<3} {s.sigma:10.6f} {s.variance:12.4e}"
        )
    lines.append("[ekf]")
    sigmas = cal.sigma_range_m
    if sigmas is not None and all(v > 0 for v in sigmas):
        filled = [s.name for s in cal.sonars if s.n < 2]
        names = ", ".join(s.name for s in cal.sonars)
        lines.append(f"# sigma_d per sensor ({names}), m" + (f"; no echoes, given the largest: {', '.join(filled)}" if filled else ""))
        lines.append("sigma_range_m = [" + ", ".join(f"{v:.4f}" for v in sigmas) + "]")
    else:
        lines.append("# sigma_range_m: not measurable from this recording (no echoes, or no spread)")
    dvs = cal.dv_m_s
    if dvs and all(v is not None and v > 0 for v in dvs):
        lines.append("# dV = sqrt(3) sigma: a uniform error on [-dV, dV] with the measured variance (eq. 11)")
        for key, dv in zip(("dv_left_m_s", "dv_right_m_s"), dvs, strict=True):
            lines.append(f"{key} = {dv:.5f}")
    else:
        lines.append(
            "# dv_left_m_s, dv_right_m_s: the measured wheel speeds did not vary (a still chair's quantised "
            "encoders read exactly 0); keep the configured values, or record at a constant commanded speed"
        )
    return "\n".join(lines)
