"""The paper's eq. 19-20: sensor noise from a recording of the chair standing still, as config values.

Stand the chair still in front of walls (every sonar seeing one), record
telemetry for a few minutes, then: for each sonar and each wheel speed, the
mean x^ = (1/N) sum x_i (eq. 19) and the variance s^2 = (1/N) sum (x_i - x^)^2
(eq. 20, the paper's 1/N form) over the samples present (a sonar's `null`,
no echo, is not a sample; it is counted as a dropout).

What goes into `config/wheelchaird.toml`:
- `[ekf] sonar_sigma_m`: the daemon uses one sigma for every sonar (the R
  diagonal's sigma_d); the largest per-sensor sigma is printed, so no sensor
  is trusted more than it deserves; each sensor's own figure is in a comment.
- `[ekf] wheel_speed_error_m_s`: the paper models a wheel-speed error as
  uniform on [-dV, dV] (Qmax = dV^2/3, eq. 11), so the dV with the measured
  variance is sqrt(3) * sigma; the larger wheel's is printed. A chair that
  stands still with quantised encoders measures exactly zero speed: that is
  no usable dV (the EKF needs dV > 0), and the output says so instead of
  printing 0 (record at a constant commanded speed to measure it).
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
    def sonar_sigma_m(self) -> float | None:
        sigmas = [s.sigma for s in self.sonars if s.n >= 2]
        return max(sigmas) if sigmas else None

    @property
    def wheel_speed_error_m_s(self) -> float | None:
        """dV = sqrt(3) sigma (uniform error with the measured variance), the larger wheel's."""
        sigmas = [s.sigma for s in self.wheels if s.n >= 2]
        return math.sqrt(3.0) * max(sigmas) if sigmas else None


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
    sigma = cal.sonar_sigma_m
    if sigma is not None and sigma > 0:
        per = ", ".join(f"{s.name} {s.sigma:.4f}" for s in cal.sonars if s.n >= 2)
        lines.append(f"# per sensor (m): {per}; the daemon takes one sigma for all: the largest")
        lines.append(f"sonar_sigma_m = {sigma:.4f}")
    else:
        lines.append("# sonar_sigma_m: not measurable from this recording (no echoes, or no spread)")
    dv = cal.wheel_speed_error_m_s
    if dv is not None and dv > 0:
        lines.append("# dV = sqrt(3) sigma: a uniform error on [-dV, dV] with the measured variance (eq. 11)")
        lines.append(f"wheel_speed_error_m_s = {dv:.5f}")
    else:
        lines.append(
            "# wheel_speed_error_m_s: the measured wheel speeds did not vary (a still chair's quantised "
            "encoders read exactly 0); keep the configured value, or record at a constant commanded speed"
        )
    return "\n".join(lines)
