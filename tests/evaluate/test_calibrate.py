"""Eq. 19-20 on synthetic still recordings whose mean and variance are known."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from wheelchaird.evaluate.calibrate import calibrate, format_calibration, sample_stats
from wheelchaird.evaluate.cli import main
from wheelchaird.evaluate.trace import load_trace
from tests.evaluate.handmade import write_telemetry

N = 2000
MEANS = [1.2, 0.8, 2.5, 1.0]
SIGMAS = [0.01, 0.02, 0.005, 0.015]


def still_recording(path: Path, wheel_sigma: float = 0.0, seed: int = 7) -> tuple[Path, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ranges = rng.normal(MEANS, SIGMAS, size=(N, 4))
    ranges[::10, 2] = np.nan  # sensor 2 misses one echo in ten
    wheels = rng.normal(0.0, wheel_sigma, size=(N, 2)) if wheel_sigma else np.zeros((N, 2))
    truth = np.tile([1.0, 2.0, 0.5], (N, 1))

    def extra(k: int) -> dict[str, object]:
        return {"ranges": [None if math.isnan(r) else float(r) for r in ranges[k]], "wheel": wheels[k], "cmd": [0.0, 0.0]}

    return write_telemetry(path, truth, result="stopped", extra=extra), ranges, wheels


def test_eq19_eq20_per_sensor_and_wheel(tmp_path: Path) -> None:
    path, ranges, wheels = still_recording(tmp_path / "still.jsonl", wheel_sigma=0.004)
    cal = calibrate(load_trace(path))
    assert cal.warnings == []
    for i, stats in enumerate(cal.sonars):
        x = ranges[:, i][np.isfinite(ranges[:, i])]
        assert stats.n == len(x)
        assert stats.mean == pytest.approx(x.sum() / len(x), abs=1e-12)  # eq. 19
        assert stats.variance == pytest.approx(((x - x.mean()) ** 2).sum() / len(x), rel=1e-9)  # eq. 20, 1/N
        assert stats.sigma == pytest.approx(SIGMAS[i], rel=0.1)  # and it is the noise we put in
    assert cal.sonars[2].missing == N // 10
    assert cal.sigma_range_m == pytest.approx([s.sigma for s in cal.sonars])
    assert cal.dv_m_s == pytest.approx(list(math.sqrt(3) * wheels.std(axis=0)), rel=1e-9)
    text = format_calibration(cal)
    assert "sigma_range_m = [" + ", ".join(f"{s.sigma:.4f}" for s in cal.sonars) + "]" in text
    assert f"dv_left_m_s = {cal.dv_m_s[0]:.5f}" in text and f"dv_right_m_s = {cal.dv_m_s[1]:.5f}" in text
    # What is printed is what the daemon's config accepts.
    from wheelchaird.localisation.ekf import EkfParams

    pasted = tomllib.loads(text.split("[ekf]", 1)[1])
    params = EkfParams.model_validate(pasted)
    assert params.sigma_range_m == pytest.approx(cal.sigma_range_m, abs=1e-4)


def test_a_still_chair_with_quantised_encoders_gives_no_dv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path, _, _ = still_recording(tmp_path / "still.jsonl")
    assert main(["calibrate", str(path)]) == 0
    out = capsys.readouterr().out
    assert "[ekf]" in out and "sigma_range_m = [" in out
    assert "dv_left_m_s = " not in out  # no usable dV, and it says why
    assert "did not vary" in out


def test_a_moving_chair_is_flagged(tmp_path: Path) -> None:
    truth = np.column_stack([np.linspace(0, 1, 50), np.zeros(50), np.zeros(50)])
    cal = calibrate(load_trace(write_telemetry(tmp_path / "moving.jsonl", truth)))
    assert any("not standing still" in w for w in cal.warnings)
    assert any("commanded" in w for w in cal.warnings)


def test_sample_stats_of_nothing() -> None:
    stats = sample_stats("x", np.array([np.nan, np.nan]))
    assert stats.n == 0 and stats.missing == 2 and math.isnan(stats.mean)


def test_calibrate_recovers_the_emulators_sonar_noise(tmp_path: Path) -> None:
    """End to end: the daemon standing still in the emulator, its telemetry, eq. 19-20."""
    from wheelchaird import emulate
    from wheelchaird.config import load_config
    from wheelchaird.telemetry import TelemetryWriter

    scenario = Path(__file__).resolve().parents[2] / "config" / "scenarios" / "bench-straight.toml"
    sigma = tomllib.loads(scenario.read_text())["noise"]["sonar_sigma"]
    with TelemetryWriter(tmp_path / "still.jsonl", keep_previous=0) as writer:
        run = emulate.EmulatedRun(load_config(), scenario, telemetry=writer)
        try:
            run.begin(goto=False)  # a pose, no goal: the chair stands where it is
            run.daemon.run(max_cycles=150)
        finally:
            run.finish()
    cal = calibrate(load_trace(tmp_path / "still.jsonl"))
    heard = [s for s in cal.sonars if s.n >= 100]
    assert len(heard) >= 2, cal.sonars  # the open room's walls are in at least two beams
    for stats in heard:
        assert stats.sigma == pytest.approx(sigma, rel=0.2)  # the emulator's noise, measured back
    assert all(w.variance == 0.0 for w in cal.wheels)  # standing still: encoders read exactly 0
    front = [s.name for s in cal.sonars].index("front")
    if cal.sonars[front].n < 2:  # nothing within 3 m ahead: it takes the largest measured sigma
        assert cal.sigma_range_m is not None and cal.sigma_range_m[front] == max(s.sigma for s in heard)
