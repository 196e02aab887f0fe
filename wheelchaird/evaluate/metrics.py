"""How well one run drove, from its telemetry and its world: the figures of a report row.

Definitions (each a field of `RunMetrics`; None when the telemetry lacks what it needs):
- `result`: the end line's result, or `incomplete` when the file has no end line.
- `time_to_goal_s`: from the first cycle to the first `arrived` cycle (else
  to the end line) of a run whose result is `arrived` (the start checks
  before the first cycle are not driving time).
- `path_length_m`: the length of the true path (`truth`), or of the EKF path
  when the run has no truth (a real chair); `path_source` says which.
- `path_length_ratio`: that length over the shortest collision-free path
  between the same two points (where the run began and where it ended), for
  the disc inscribed in the footprint (`planner`: a lower bound, so the ratio
  is honest: 1 is perfect, never better).
- `time_ratio`: `time_to_goal_s` over the time the shortest path takes at the
  chair's full speed (`max_speed_m_s` of the telemetry header: the
  governor's wheel limit); `time_budget_s` is 2.5 times that time plus 20 s
  for the turns (the door evaluation's bound, issue 13).
- `goal_miss_m`: how far the true (else EKF) position ended from the goal of
  the last cycle that had one: an `arrived` is the EKF's judgement, this is
  where the chair really stopped.
- `min_clearance_m`: the least distance between the footprint and any
  surface (walls, known polygons, unmapped obstacles), over the true poses
  and between them (interpolated so that no corner moves more than 2 cm
  unchecked). `collisions`: contact episodes (clearance 0), and at least 1
  when the run ended as `collision`.
- `ekf_rmse_m`, `ekf_final_error_m`: the EKF's position error against truth,
  root mean square over the cycles and at the last one; `odom_*` the same for
  dead reckoning alone.
- `ekf_max_error_m`: the largest position error of the estimate over the
  cycles; `final_error_ratio`: `ekf_final_error_m / odom_final_error_m`, the
  estimate's final error against plain odometry's (issue 11's bar: at most
  0.3). The `ekf_*` figures are those of whichever estimator ran (`method`,
  from the telemetry's start record when it says, else what the run asked).
- `mean_nees`: mean over the cycles of e' P^-1 e with e = pose - truth (the
  heading wrapped) and P the EKF covariance; a consistent filter averages 3.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from wheelchaird.evaluate.geometry import Box, Scene, footprint_clearance
from wheelchaird.evaluate.planner import GridPlanner
from wheelchaird.evaluate.scene import scene_from_header
from wheelchaird.evaluate.trace import Trace, load_trace

__all__ = [
    "RunMetrics",
    "clearance_along",
    "compute_metrics",
    "max_position_error",
    "mean_nees",
    "metrics_from_file",
    "path_length",
    "position_errors",
    "wrap_angle",
]

CONTACT_M = 1e-9  # clearance at or below this is contact
STEP_M = 0.02  # the most any footprint corner moves between two clearance checks


@dataclass
class RunMetrics:
    """One run's figures (see the module docstring for each definition)."""

    scenario: str
    seed: int | None
    telemetry: str
    result: str
    reason: str
    cycles: int
    sim_time_s: float | None
    time_to_goal_s: float | None
    path_source: str
    path_length_m: float | None
    shortest_path_m: float | None
    path_length_ratio: float | None
    goal_miss_m: float | None
    min_clearance_m: float | None
    collisions: int
    ekf_rmse_m: float | None
    ekf_final_error_m: float | None
    odom_rmse_m: float | None
    odom_final_error_m: float | None
    mean_nees: float | None
    compute_ms_p99: float | None
    latency_ms_p50: float | None
    time_ratio: float | None = None
    time_budget_s: float | None = None
    note: str = ""
    ekf_max_error_m: float | None = None
    final_error_ratio: float | None = None
    method: str = ""

    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunMetrics:
        known = set(cls.field_names())
        return cls(**{k: v for k, v in data.items() if k in known})


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    wrapped = np.mod(np.asarray(angle, dtype=float) + math.pi, 2 * math.pi) - math.pi
    return np.where(wrapped == -math.pi, math.pi, wrapped)


def _finite_rows(*arrays: np.ndarray) -> np.ndarray:
    ok = np.ones(len(arrays[0]), dtype=bool)
    for a in arrays:
        ok &= np.all(np.isfinite(a.reshape(len(a), -1)), axis=1)
    return ok


def path_length(xy: np.ndarray) -> float:
    """Length of a polyline (N, >=2), skipping rows with NaN."""
    pts = np.asarray(xy, dtype=float)[:, :2]
    pts = pts[_finite_rows(pts)]
    if len(pts) < 2:
        return 0.0
    return float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))


def position_errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[float | None, float | None]:
    """(RMSE, final error) of the estimate's position against truth, metres."""
    err = _distances(estimate, truth)
    if err is None:
        return None, None
    return float(np.sqrt(np.mean(err**2))), float(err[-1])


def max_position_error(estimate: np.ndarray, truth: np.ndarray) -> float | None:
    """The largest position error of the estimate against truth over the run, metres."""
    err = _distances(estimate, truth)
    return None if err is None else float(np.max(err))


def _distances(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray | None:
    ok = _finite_rows(estimate[:, :2], truth[:, :2])
    return np.hypot(*(estimate[ok, :2] - truth[ok, :2]).T) if ok.any() else None


def mean_nees(pose: np.ndarray, cov: np.ndarray, truth: np.ndarray) -> float | None:
    """Mean normalised estimation error squared (3 DOF), over cycles with a usable covariance."""
    err = pose - truth
    err[:, 2] = wrap_angle(err[:, 2])
    ok = _finite_rows(err, cov)
    values = []
    for e, p in zip(err[ok], cov[ok], strict=True):
        p = 0.5 * (p + p.T)
        try:
            chol = np.linalg.cholesky(p)
        except np.linalg.LinAlgError:
            continue  # not positive definite: no NEES for this cycle
        z = np.linalg.solve(chol, e)
        values.append(float(z @ z))
    return float(np.mean(values)) if values else None


def _interpolated(poses: np.ndarray, box: Box) -> tuple[np.ndarray, np.ndarray]:
    """Poses between the recorded ones (no corner moving more than STEP_M); and the interval of each."""
    reach = float(np.max(np.hypot(*box.corners.T)))
    theta = np.unwrap(poses[:, 2])
    move = np.hypot(*np.diff(poses[:, :2], axis=0).T) + np.abs(np.diff(theta)) * reach
    steps = np.maximum(np.ceil(move / STEP_M).astype(int), 1)
    out = [poses[:1]]
    owner = [np.zeros(1, dtype=int)]
    unwrapped = np.column_stack([poses[:, :2], theta])
    for i, n in enumerate(steps):
        f = (np.arange(1, n + 1) / n)[:, None]
        out.append(unwrapped[i] + f * (unwrapped[i + 1] - unwrapped[i]))
        owner.append(np.full(n, i + 1))
    return np.concatenate(out), np.concatenate(owner)


def clearance_along(scene: Scene, box: Box, poses: np.ndarray) -> np.ndarray:
    """Per recorded pose (N, 3), the least clearance of the footprint since the previous pose."""
    poses = np.asarray(poses, dtype=float)
    result = np.full(len(poses), np.nan)
    ok = _finite_rows(poses)
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return result
    dense, owner = _interpolated(poses[idx], box)
    clearance = footprint_clearance(scene, box, dense)
    per = np.full(len(idx), np.inf)
    np.minimum.at(per, owner, clearance)
    result[idx] = per
    return result


def _contact_episodes(clearance: np.ndarray) -> int:
    contact = np.nan_to_num(clearance, nan=np.inf) <= CONTACT_M
    return int(np.count_nonzero(contact[1:] & ~contact[:-1]) + (1 if len(contact) and contact[0] else 0))


def _percentile(values: np.ndarray | None, q: float) -> float | None:
    if values is None:
        return None
    v = values[np.isfinite(values)]
    return float(np.percentile(v, q)) if len(v) else None


def compute_metrics(
    trace: Trace,
    scene: Scene,
    *,
    planner: GridPlanner | None = None,
    scenario: str = "",
    seed: int | None = None,
) -> RunMetrics:
    """Every figure of one run; `planner` may be shared by the runs of one scenario."""
    notes: list[str] = []
    result = trace.result if trace.result is not None else "incomplete"
    driven = trace.driven
    source = "truth" if trace.truth is not None else "ekf"
    ok = _finite_rows(driven)
    sim_time = trace.end_t if trace.end_t is not None else (float(trace.t[-1]) if trace.cycles else None)

    time_to_goal = None
    if result == "arrived":
        arrived = [i for i, m in enumerate(trace.modes) if m == "arrived"]
        t_end = float(trace.t[arrived[0]]) if arrived else trace.end_t
        time_to_goal = None if t_end is None or not trace.cycles else t_end - float(trace.t[0])

    length = path_length(driven) if ok.any() else None
    shortest = ratio = None
    if ok.sum() >= 2:
        planner = planner or GridPlanner(scene, trace.box.inscribed_radius)
        first, last = driven[ok][0], driven[ok][-1]
        plan = planner.shortest_path(first[:2], last[:2])
        if plan.found:
            shortest = plan.length_m
            # Start and end closer than a grid cell: a ratio would only measure noise.
            if shortest > planner.cell_m and length is not None:
                ratio = length / shortest
        else:
            notes.append(plan.reason)
    time_ratio = budget = None
    speed = trace.header.get("max_speed_m_s")
    if shortest is not None and isinstance(speed, (int, float)) and speed > 0:
        full_speed_s = shortest / float(speed)
        budget = 2.5 * full_speed_s + 20.0
        if time_to_goal is not None and full_speed_s > 0:
            time_ratio = time_to_goal / full_speed_s

    goal_miss = None
    if trace.goal is not None and ok.any():
        with_goal = np.flatnonzero(np.all(np.isfinite(trace.goal), axis=1))
        if len(with_goal):
            goal_miss = float(np.hypot(*(driven[ok][-1, :2] - trace.goal[with_goal[-1]])))

    min_clearance = None
    collisions = 0
    if trace.truth is not None:
        clearance = clearance_along(scene, trace.box, trace.truth)
        if np.isfinite(clearance).any():
            min_clearance = float(np.nanmin(clearance))
            collisions = _contact_episodes(clearance)
    else:
        notes.append("no truth: clearance not measured")
    if result == "collision":
        collisions = max(collisions, 1)

    ekf_rmse = ekf_final = odom_rmse = odom_final = nees = ekf_max = ratio_to_odom = None
    if trace.truth is not None:
        ekf_rmse, ekf_final = position_errors(trace.pose, trace.truth)
        ekf_max = max_position_error(trace.pose, trace.truth)
        if trace.odom is not None:
            odom_rmse, odom_final = position_errors(trace.odom, trace.truth)
        if trace.cov is not None:
            nees = mean_nees(trace.pose, trace.cov, trace.truth)
        if ekf_final is not None and odom_final:
            ratio_to_odom = ekf_final / odom_final

    return RunMetrics(
        scenario=scenario or str(trace.header.get("scenario") or trace.path.stem),
        seed=seed,
        telemetry=str(trace.path),
        result=result,
        reason=trace.reason,
        cycles=trace.cycles,
        sim_time_s=sim_time,
        time_to_goal_s=time_to_goal,
        path_source=source,
        path_length_m=length,
        shortest_path_m=shortest,
        path_length_ratio=ratio,
        time_ratio=time_ratio,
        time_budget_s=budget,
        goal_miss_m=goal_miss,
        min_clearance_m=min_clearance,
        collisions=collisions,
        ekf_rmse_m=ekf_rmse,
        ekf_final_error_m=ekf_final,
        odom_rmse_m=odom_rmse,
        odom_final_error_m=odom_final,
        mean_nees=nees,
        compute_ms_p99=_percentile(trace.compute_ms, 99),
        latency_ms_p50=_percentile(trace.latency_ms, 50),
        note="; ".join(notes),
        ekf_max_error_m=ekf_max,
        final_error_ratio=ratio_to_odom,
        method=str(trace.header.get("method") or ""),
    )


def metrics_from_file(
    path: str | os.PathLike[str],
    *,
    scene: Scene | None = None,
    scenario: str = "",
    seed: int | None = None,
) -> RunMetrics:
    """Metrics of a telemetry file; its world from the header's scenario/map unless `scene` is given."""
    trace = load_trace(path)
    scene = scene or scene_from_header(trace.header, Path(path))
    return compute_metrics(trace, scene, scenario=scenario, seed=seed)
