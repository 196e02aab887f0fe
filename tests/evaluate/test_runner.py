"""wheelchair-eval run: real lock-step runs of a short scenario through wheelchaird.emulate."""

from __future__ import annotations

import json
import tomllib
from dataclasses import replace
from pathlib import Path

import pytest

from wheelchaird.evaluate.cli import main
from wheelchaird.evaluate.runner import (
    assumed_sigma,
    plan_jobs,
    run_job,
    run_jobs,
    scenario_for_job,
    scenario_with_seed,
    with_method,
)
from wheelchaird.telemetry import RESULTS, read_telemetry

ROOT = Path(__file__).resolve().parents[2]
STRAIGHT = ROOT / "config" / "scenarios" / "bench-straight.toml"


def test_another_seed_is_a_faithful_copy(tmp_path: Path) -> None:
    assert scenario_with_seed(STRAIGHT, 1, tmp_path) == STRAIGHT  # its own seed: the file itself
    copy = scenario_with_seed(STRAIGHT, 7, tmp_path)
    data, original = tomllib.loads(copy.read_text()), tomllib.loads(STRAIGHT.read_text())
    assert data["seed"] == 7
    assert Path(data["map"]) == (STRAIGHT.parent / original["map"]).resolve()
    assert {k: v for k, v in data.items() if k not in ("seed", "map")} == {
        k: v for k, v in original.items() if k not in ("seed", "map")
    }


def test_parallel_runs_are_measured_and_repeatable(tmp_path: Path) -> None:
    jobs = plan_jobs([STRAIGHT], seeds=2, out_dir=tmp_path)
    assert [j.seed for j in jobs] == [1, 2]
    seen: list[int] = []
    runs = run_jobs(jobs, workers=2, progress=lambda done, total, m: seen.append(done))
    assert seen == [1, 2]
    for job, m in zip(jobs, runs, strict=True):
        assert m.result in RESULTS, m.reason
        assert m.seed == job.seed and m.scenario == "bench-straight"
        assert m.cycles > 5 and m.path_source == "truth" and m.path_length_m > 0
        # The reference is a lower bound: a real drive is never "shorter than shortest".
        assert m.path_length_ratio is None or m.path_length_ratio >= 0.999
        header = read_telemetry(job.telemetry).header
        assert tomllib.loads(Path(header["scenario"]).read_text())["seed"] == job.seed
    # Lock-step: the same seed is the same run, to the last figure (but the
    # compute time, which is the host's wall clock and is meant to vary).
    again = run_job(replace(jobs[0], telemetry=tmp_path / "again.jsonl"))
    assert replace(again, telemetry="", compute_ms_p99=None) == replace(runs[0], telemetry="", compute_ms_p99=None)


def test_a_run_that_cannot_start_is_an_error_row(tmp_path: Path) -> None:
    job = replace(plan_jobs([STRAIGHT], 1, tmp_path)[0], config=tmp_path / "missing.toml")
    m = run_job(job)
    assert m.result == "error" and "missing.toml" in m.reason


def test_cli_run_writes_the_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["run", str(STRAIGHT), "--seeds", "1", "--jobs", "1", "--out", str(tmp_path / "out"), "--plots"])
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert len(report["runs"]) == 1
    assert report["created"].endswith("Z") and len(report["source"]["commit"]) >= 7  # which code made it
    assert report["method"] == report["runs"][0]["method"] in ("ekf", "pf")  # the default, as the daemon said
    arrived = report["runs"][0]["result"] == "arrived" and report["runs"][0]["collisions"] == 0
    assert code == (0 if arrived else 1)
    assert "bench-straight" in capsys.readouterr().out
    assert (tmp_path / "out" / "report.csv").read_text().startswith("kind,scenario,seed")
    assert (tmp_path / "out" / "img" / "bench-straight-seed1.png").read_bytes().startswith(b"\x89PNG")


def test_cli_run_refuses_a_bad_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nmap = "nowhere.toml"\n')
    assert main(["run", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "start" in err


def test_seed_copy_keeps_arrays_and_tables_intact(tmp_path: Path) -> None:
    (tmp_path / "m.toml").write_text('walls = [[[0.0, 0.0], [4.0, 0.0]]]\n')
    original = tmp_path / "s.toml"
    original.write_text(
        'name = "multi"\nmap = "m.toml"\nstart = { x = 1.0, y = 1.0, theta = 0.0 }\n'
        "extra = [\n  [1, 2],\n  [3, 4],\n]\n"
        'goal = { x = 2.0, y = 1.0 }\ntime_limit = 10.0\nseed = 3\n'
        '[[unmapped]]\nname = "box"\npolygon = [[1.5, 1.5], [1.8, 1.5], [1.8, 1.8]]\n'
    )
    data = tomllib.loads(scenario_with_seed(original, 4, tmp_path / "out").read_text())
    assert data["seed"] == 4 and data["extra"] == [[1, 2], [3, 4]]
    assert data["unmapped"][0]["name"] == "box" and data["goal"] == {"x": 2.0, "y": 1.0}


def test_a_perturbed_copy_scales_the_sonar_physics_and_nothing_else(tmp_path: Path) -> None:
    drift = ROOT / "config" / "scenarios" / "drift" / "drift-room-c.toml"
    assert scenario_for_job(drift, 1, tmp_path) == drift  # its own seed, no perturbation: the file itself
    copy = scenario_for_job(drift, 104, tmp_path, perturb_sonar=0.3, assumed_sigma_m=0.1)
    data, original = tomllib.loads(copy.read_text()), tomllib.loads(drift.read_text())
    assert data["seed"] == 104 and Path(data["map"]) == (drift.parent / original["map"]).resolve()
    changed = {k: data["noise"].pop(k) for k in ("sonar_beam_scale", "sonar_specular_scale", "sonar_sigma_scale")}
    assert changed == pytest.approx({"sonar_beam_scale": 1.3, "sonar_specular_scale": 1.3, "sonar_sigma_scale": 1.0})
    assert data["noise"].pop("sonar_sigma") == pytest.approx(0.13)  # 30 % above what the filter assumes
    original["noise"].pop("sonar_sigma")
    assert data["noise"] == original["noise"] and data["unmapped"] == original["unmapped"]
    # a file without [noise] gets one; scales already there are multiplied; no filter sigma: the file's scaled
    narrow = tomllib.loads(scenario_for_job(STRAIGHT, 1, tmp_path, perturb_sonar=-0.3).read_text())["noise"]
    assert narrow["sonar_beam_scale"] == pytest.approx(0.7) and narrow["sonar_sigma_scale"] == pytest.approx(0.7)
    twice = scenario_for_job(copy, 104, tmp_path / "again", perturb_sonar=0.3)
    assert tomllib.loads(twice.read_text())["noise"]["sonar_specular_scale"] == pytest.approx(1.69)


def test_the_assumed_sigma_is_the_running_filters() -> None:
    from wheelchaird.config import load_config

    config = load_config()
    assert assumed_sigma(with_method(config, "ekf")) == config.ekf.sigma_range_m
    assert assumed_sigma(with_method(config, "pf")) == config.localisation.sigma_m


def test_first_seed_and_method_are_planned_per_job(tmp_path: Path) -> None:
    jobs = plan_jobs([STRAIGHT], seeds=3, out_dir=tmp_path, first_seed=101, method="ekf", perturb_sonar=0.3)
    assert [j.seed for j in jobs] == [101, 102, 103]
    assert {(j.method, j.perturb_sonar) for j in jobs} == {("ekf", 0.3)}
    with pytest.raises(ValueError, match="--perturb-sonar"):
        plan_jobs([STRAIGHT], seeds=1, out_dir=tmp_path, perturb_sonar=float("nan"))


def test_cli_run_refuses_a_method_the_daemon_does_not_have(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(STRAIGHT), "--method", "kalman", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "--method kalman" in err and not (tmp_path / "out").exists()  # refused before any run


def test_a_run_with_a_method_and_perturbed_sonars_is_driven_so(tmp_path: Path) -> None:
    job = plan_jobs([STRAIGHT], seeds=1, out_dir=tmp_path, method="ekf", perturb_sonar=0.3)[0]
    m = run_job(job)
    assert m.result in RESULTS and m.method == "ekf", m.reason
    header = read_telemetry(job.telemetry).header
    noise = tomllib.loads(Path(header["scenario"]).read_text())["noise"]
    assert noise["sonar_beam_scale"] == pytest.approx(1.3) and noise["sonar_sigma"] == pytest.approx(0.13)
