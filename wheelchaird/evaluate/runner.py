"""Runs many scenario x seed combinations in lock-step, in parallel processes, and measures each.

Each job drives one scenario with one seed through `wheelchaird.emulate`
(the only daemon module that reaches the emulator), writes its telemetry to
`OUT/telemetry/NAME-seedS.jsonl` and computes its metrics in the same worker
process (the planner's grid is built once per scenario and process). A job
that raises is reported as result `error` with the exception as its reason:
one broken run never loses the others.

A job may override the daemon's `[localisation] method` (`--method ekf|pf`)
and move the emulated sonars away from what the daemon assumes
(`--perturb-sonar F`, through the `[noise]` keys of a copy of the scenario):
the beam width and the specular cut-off multiplied by 1 + F
(`sonar_beam_scale`, `sonar_specular_scale`: the emulator's defaults are the
chair file's half-angle and 0.5 rad, which is what the filters are told),
and the sonar noise set to 1 + F times the sigma the running filter assumes
(`sonar_sigma`: `[localisation] sigma_m` for the particle filter, `[ekf]
sigma_range_m` for the EKF, 0.1 m both as shipped).
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import subprocess
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from wheelchaird.chairconfig import read_toml
from wheelchaird.evaluate.geometry import Box, Scene
from wheelchaird.evaluate.metrics import RunMetrics, compute_metrics
from wheelchaird.evaluate.planner import GridPlanner
from wheelchaird.evaluate.scene import load_scenario_file, scene_from_files
from wheelchaird.evaluate.trace import load_trace

__all__ = [
    "Job",
    "assumed_sigma",
    "check_method",
    "error_metrics",
    "plan_jobs",
    "run_job",
    "run_jobs",
    "scenario_for_job",
    "scenario_with_seed",
    "source_version",
    "with_method",
]

ROOT = Path(__file__).resolve().parents[2]
# What decides how a run goes: a change here without a commit makes the report unrepeatable.
_SOURCES = ("wheelchaird", "sim_hw", "firmware_protocol", "config")


@dataclass(frozen=True)
class Job:
    """One run: a scenario file, a seed, where its telemetry goes."""

    scenario: Path
    name: str
    seed: int
    telemetry: Path
    config: Path | None = None  # the daemon's config; None: config/wheelchaird.toml
    method: str | None = None  # overrides the config's [localisation] method; None: as configured
    perturb_sonar: float = 0.0  # beam, specular cut-off and sigma of the emulated sonars times 1 + this


def plan_jobs(
    scenarios: Sequence[str | os.PathLike[str]],
    seeds: int,
    out_dir: str | os.PathLike[str],
    config: str | os.PathLike[str] | None = None,
    *,
    first_seed: int | None = None,
    method: str | None = None,
    perturb_sonar: float = 0.0,
) -> list[Job]:
    """scenario x seeds jobs: from `first_seed` (default: the scenario's own seed), `seeds` integers."""
    if seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {seeds}")
    if first_seed is not None and first_seed < 0:
        raise ValueError(f"--first-seed must be 0 or more, got {first_seed}")
    if not (math.isfinite(perturb_sonar) and -0.9 <= perturb_sonar <= 1.0):
        raise ValueError(f"--perturb-sonar must be a fraction between -0.9 and 1.0, got {perturb_sonar}")
    jobs = []
    names: set[str] = set()
    for path in scenarios:
        path = Path(path).resolve()
        spec, _ = load_scenario_file(path)  # fail before any run on a bad file
        name = spec.name or path.stem
        if name in names:
            name = f"{name}-{path.stem}"
        names.add(name)
        for i in range(seeds):
            seed = (spec.seed if first_seed is None else first_seed) + i
            telemetry = Path(out_dir).resolve() / "telemetry" / f"{name}-seed{seed}.jsonl"
            jobs.append(
                Job(path, name, seed, telemetry, Path(config).resolve() if config else None, method, perturb_sonar)
            )
    return jobs


# A TOML table header on its own line ([noise], [[unmapped]]), not an array's row.
_TABLE_HEADER = re.compile(r"^\s*\[\[?\s*[A-Za-z0-9_.\-\"' ]+\s*\]\]?\s*(#.*)?$")


@lru_cache(maxsize=8)
def _world(scenario: Path) -> Scene:
    return scene_from_files(scenario_path=scenario)


@lru_cache(maxsize=8)
def _planner(scenario: Path, box: Box) -> GridPlanner:
    return GridPlanner(_world(scenario), box.inscribed_radius)


def scenario_with_seed(scenario: Path, seed: int, out_dir: Path) -> Path:
    """The scenario file itself if it has this seed, else a copy with the seed (and its map absolute).

    `wheelchaird.emulate` takes the seed from the file, so another seed needs
    another file; only the top-level `seed` and `map` lines are rewritten,
    and the copy is read back to prove it says what was meant.
    """
    spec, map_path = load_scenario_file(scenario)
    if spec.seed == seed:
        return scenario
    lines = scenario.read_text().splitlines()
    top = next((i for i, line in enumerate(lines) if _TABLE_HEADER.match(line)), len(lines))
    head = [line for line in lines[:top] if not re.match(r"\s*(seed|map)\s*=", line)]
    head += [f"seed = {seed}", f"map = {json.dumps(str(map_path))}"]
    copy = out_dir / "scenarios" / f"{scenario.stem}-seed{seed}.toml"
    copy.parent.mkdir(parents=True, exist_ok=True)
    copy.write_text("\n".join(head + lines[top:]) + "\n")
    check, check_map = load_scenario_file(copy)
    if check.seed != seed or check_map != map_path:
        raise ValueError(f"{scenario}: could not write a copy with seed {seed} ({copy})")
    return copy


# The emulator's [noise] scales of the beam and the specular cut-off (sim_hw/scenario.py NoiseSpec), default 1.
_SCALED = ("sonar_beam_scale", "sonar_specular_scale")
_SET = ("sonar_sigma", "sonar_sigma_scale")  # the noise itself: set, not scaled


def _perturbed_noise(lines: list[str], values: dict[str, float]) -> list[str]:
    """The file's lines with the [noise] table's keys `values` set (the table added if absent)."""
    new = [f"{key} = {value!r}" for key, value in values.items()]
    start = next((i for i, line in enumerate(lines) if re.match(r"^\s*\[\s*noise\s*\]\s*(#.*)?$", line)), None)
    if start is None:
        return [*lines, "", "[noise]", *new]
    end = next((i for i in range(start + 1, len(lines)) if _TABLE_HEADER.match(lines[i])), len(lines))
    body = [line for line in lines[start + 1 : end] if not re.match(rf"\s*({'|'.join(values)})\s*=", line)]
    return [*lines[: start + 1], *new, *body, *lines[end:]]


def scenario_for_job(
    scenario: Path, seed: int, out_dir: Path, perturb_sonar: float = 0.0, assumed_sigma_m: float | None = None
) -> Path:
    """The scenario file as a job drives it: `scenario_with_seed`, and with the sonars perturbed.

    Perturbed, the copy's `[noise]` beam and specular scales are the file's
    (default 1) times 1 + perturb_sonar, and its sonar sigma is 1 +
    perturb_sonar times `assumed_sigma_m` (the filter's; None: the file's
    sigma is scaled instead). It is read back to prove that and that nothing
    else changed.
    """
    path = scenario_with_seed(scenario, seed, out_dir)
    if perturb_sonar == 0.0:
        return path
    factor = 1.0 + perturb_sonar
    _, map_path = load_scenario_file(path)
    data = read_toml(path)
    noise = data.get("noise", {})
    if not isinstance(noise, dict):
        raise ValueError(f"{scenario}: noise: not a table, cannot perturb the sonars")
    values = {key: float(noise.get(key, 1.0)) * factor for key in _SCALED}
    if assumed_sigma_m is not None:
        values.update(sonar_sigma=assumed_sigma_m * factor, sonar_sigma_scale=1.0)
    else:
        values["sonar_sigma_scale"] = float(noise.get("sonar_sigma_scale", 1.0)) * factor
    lines = path.read_text().splitlines()
    top = next((i for i, line in enumerate(lines) if _TABLE_HEADER.match(line)), len(lines))
    head = [line for line in lines[:top] if not re.match(r"\s*map\s*=", line)] + [f"map = {json.dumps(str(map_path))}"]
    copy = out_dir / "scenarios" / f"{scenario.stem}-seed{seed}-sonar{perturb_sonar:+g}.toml"
    copy.parent.mkdir(parents=True, exist_ok=True)
    copy.write_text("\n".join(_perturbed_noise(head + lines[top:], values)) + "\n")
    expected = {**data, "map": str(map_path), "noise": {**noise, **values}}
    if read_toml(copy) != expected or load_scenario_file(copy)[1] != map_path:
        raise ValueError(f"{scenario}: could not write a copy with the sonars perturbed by {perturb_sonar:+g} ({copy})")
    return copy


def assumed_sigma(config: Any) -> float:
    """The sonar sigma the configured estimator assumes, m (the EKF's largest when it has one per sensor)."""
    loc = getattr(config, "localisation", None)
    if loc is not None and loc.method == "pf":
        return float(loc.sigma_m)
    sigma = config.ekf.sigma_range_m
    return float(max(sigma)) if isinstance(sigma, (list, tuple)) else float(sigma)


def check_method(config_path: str | os.PathLike[str] | None, method: str | None) -> None:
    """Fail now (ValueError naming the method) if the daemon's config cannot run `method`."""
    from wheelchaird.config import load_config  # noqa: PLC0415

    if method is not None:
        with_method(load_config(config_path) if config_path is not None else load_config(), method)


def with_method(config: Any, method: str | None) -> Any:
    """The config with its [localisation] method replaced (validated as the config file would be)."""
    if method is None:
        return config
    current = getattr(config, "localisation", None)
    if current is None:  # a version with the EKF only
        if method == "ekf":
            return config
        raise ValueError(f"--method {method}: this version of the daemon has no [localisation] method but the EKF")
    try:
        chosen = type(current).model_validate({**current.model_dump(), "method": method})
    except ValidationError as exc:
        raise ValueError(f"--method {method}: not a [localisation] method of this daemon ({exc.errors()[0]['msg']})") from None
    return config.model_copy(update={"localisation": chosen})


def _drive(job: Job) -> None:
    """Drive the scenario in lock-step with the seed, writing telemetry (through wheelchaird.emulate)."""
    from wheelchaird import emulate  # noqa: PLC0415  (the emulator only when a run is asked for)
    from wheelchaird.config import load_config  # noqa: PLC0415
    from wheelchaird.logs import configure_logging  # noqa: PLC0415
    from wheelchaird.telemetry import TelemetryWriter  # noqa: PLC0415

    configure_logging("error", sys.stderr)  # the report carries the story; keep the progress readable
    out_dir = job.telemetry.parent.parent
    job.telemetry.parent.mkdir(parents=True, exist_ok=True)
    config = with_method(load_config(job.config) if job.config is not None else load_config(), job.method)
    scenario = scenario_for_job(job.scenario, job.seed, out_dir, job.perturb_sonar, assumed_sigma(config))
    with TelemetryWriter(job.telemetry, keep_previous=0) as writer:
        emulate.run_scenario(config, scenario, fast=True, telemetry=writer, out=io.StringIO())


def run_job(job: Job, drive: Callable[[Job], None] = _drive) -> RunMetrics:
    """Drive one job and measure it; any failure becomes an `error` row."""
    try:
        drive(job)
        trace = load_trace(job.telemetry)
        metrics = compute_metrics(
            trace, _world(job.scenario), planner=_planner(job.scenario, trace.box), scenario=job.name, seed=job.seed
        )
        metrics.method = metrics.method or job.method or ""  # a daemon that does not say: what was asked
        return metrics
    except Exception as exc:  # noqa: BLE001  (a broken run is a result, not the end of the campaign)
        return error_metrics(job, f"{type(exc).__name__}: {exc}")


def error_metrics(job: Job, reason: str) -> RunMetrics:
    """The report row of a run that could not be driven or measured."""
    return RunMetrics(
        scenario=job.name,
        seed=job.seed,
        telemetry=str(job.telemetry),
        result="error",
        reason=reason,
        cycles=0,
        sim_time_s=None,
        time_to_goal_s=None,
        path_source="",
        path_length_m=None,
        shortest_path_m=None,
        path_length_ratio=None,
        goal_miss_m=None,
        min_clearance_m=None,
        collisions=0,
        ekf_rmse_m=None,
        ekf_final_error_m=None,
        odom_rmse_m=None,
        odom_final_error_m=None,
        mean_nees=None,
        compute_ms_p99=None,
        latency_ms_p50=None,
        method=job.method or "",
    )


def source_version() -> dict[str, object]:
    """The git commit the runs were made from, and whether the code or configs differed from it."""
    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10, check=False)
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    commit = git("rev-parse", "--short", "HEAD")
    if commit is None:
        return {"commit": None, "dirty": None}
    status = git("status", "--porcelain", "--", *_SOURCES)
    return {"commit": commit, "dirty": bool(status)}


def run_jobs(
    jobs: Sequence[Job],
    workers: int,
    progress: Callable[[int, int, RunMetrics], None] | None = None,
    drive: Callable[[Job], None] = _drive,
) -> list[RunMetrics]:
    """Every job, `workers` processes at a time (1: in this process); results in job order."""
    results: dict[int, RunMetrics] = {}
    done = 0
    if workers <= 1 or len(jobs) <= 1:
        for i, job in enumerate(jobs):
            results[i] = run_job(job, drive)
            done += 1
            if progress:
                progress(done, len(jobs), results[i])
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(run_job, job, drive): i for i, job in enumerate(jobs)}
            for future in as_completed(futures):
                i = futures[future]
                try:
                    results[i] = future.result()
                except Exception as exc:  # noqa: BLE001  (a worker that died)
                    results[i] = error_metrics(jobs[i], f"worker failed: {type(exc).__name__}: {exc}")
                done += 1
                if progress:
                    progress(done, len(jobs), results[i])
    return [results[i] for i in range(len(jobs))]
