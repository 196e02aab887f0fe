"""The picture of one run, as the paper's Fig. 11-12: the map and the paths above, the signals below.

Above: walls and known furniture, unmapped obstacles (hatched), the true path
coloured by the daemon's mode, the EKF path with its 2-sigma position
ellipses now and then, the odometry path, the footprint at intervals, the
sonar echoes (each range laid along its sensor's axis from the true pose, or
the EKF pose without truth), the shortest-path reference, start and goal.
Below: wheel speeds commanded and measured, the mode over time, the EKF's
standard deviations over time, and (with truth) the position error of the
EKF and of odometry alone against the EKF's own 2-sigma bound.

matplotlib is an optional extra (`pip install 'wheelchaird[plot]'`); it is
imported only when a plot is drawn, and its absence is a clear error. The
figure is drawn with the object API (no pyplot, no GUI backend), so it works
headless.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from wheelchaird.errors import ConfigError
from wheelchaird.evaluate.geometry import Scene
from wheelchaird.evaluate.planner import GridPlanner
from wheelchaird.evaluate.scene import scene_from_header
from wheelchaird.evaluate.trace import Trace, load_trace

__all__ = ["MODE_COLOURS", "PlotUnavailable", "plot_run", "plot_telemetry", "sonar_hits"]

MODE_COLOURS = {
    "idle": "#7f7f7f",
    "seek": "#2ca02c",
    "avoid": "#ff7f0e",
    "arrived": "#1f77b4",
    "manual": "#9467bd",
    "stopped": "#8c564b",
    "fault": "#d62728",
}
MODES = list(MODE_COLOURS)


class PlotUnavailable(RuntimeError):
    """matplotlib is not installed."""


def _matplotlib() -> Any:
    try:
        import matplotlib  # noqa: PLC0415  (optional extra: imported only to draw)

        matplotlib.use("Agg")
        from matplotlib.figure import Figure  # noqa: PLC0415
    except ImportError as exc:
        raise PlotUnavailable(
            "wheelchair-eval plot needs matplotlib, an optional extra: pip install 'wheelchaird[plot]'"
        ) from exc
    return Figure


def sonar_hits(trace: Trace, poses: np.ndarray) -> np.ndarray:
    """World points of every echo: each range along its sensor's axis from the pose, shape (H, 2)."""
    if trace.ranges is None or not trace.sensors:
        return np.zeros((0, 2))
    pts = []
    for i, sensor in enumerate(trace.sensors):
        r = trace.ranges[:, i]
        ok = np.isfinite(r) & np.all(np.isfinite(poses), axis=1)
        x, y, th = poses[ok, 0], poses[ok, 1], poses[ok, 2]
        sx = x + sensor.x * np.cos(th) - sensor.y * np.sin(th)
        sy = y + sensor.x * np.sin(th) + sensor.y * np.cos(th)
        heading = th + sensor.theta
        pts.append(np.column_stack([sx + r[ok] * np.cos(heading), sy + r[ok] * np.sin(heading)]))
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _ellipse(cov_xy: np.ndarray, centre: np.ndarray, k_sigma: float = 2.0) -> np.ndarray:
    vals, vecs = np.linalg.eigh(0.5 * (cov_xy + cov_xy.T))
    vals = np.maximum(vals, 0.0)
    a = np.linspace(0, 2 * math.pi, 48)
    circle = np.stack([np.cos(a), np.sin(a)])
    return centre + (vecs @ (k_sigma * np.sqrt(vals)[:, None] * circle)).T


def _draw_scene(ax: Any, scene: Scene) -> None:
    from matplotlib.patches import Circle, Polygon  # noqa: PLC0415

    for i, (a, b) in enumerate(scene.walls):
        ax.plot([a[0], b[0]], [a[1], b[1]], color="black", lw=2.0, solid_capstyle="butt", label="walls" if i == 0 else None)
    for i, poly in enumerate(scene.polygons):
        ax.add_patch(Polygon(poly, closed=True, fc="#cccccc", ec="black", lw=1.0, label="known furniture" if i == 0 else None))
    label = "unmapped obstacle"
    for x, y, r in scene.unmapped_circles:
        ax.add_patch(Circle((x, y), r, fc="#ffd8a8", ec="#d9480f", hatch="//", lw=1.0, label=label))
        label = None
    for poly in scene.unmapped_polygons:
        ax.add_patch(Polygon(poly, closed=True, fc="#ffd8a8", ec="#d9480f", hatch="//", lw=1.0, label=label))
        label = None


def _mode_coloured_path(ax: Any, xy: np.ndarray, modes: list[str]) -> None:
    from matplotlib.collections import LineCollection  # noqa: PLC0415

    segments = np.stack([xy[:-1, :2], xy[1:, :2]], axis=1)
    ok = np.all(np.isfinite(segments.reshape(len(segments), -1)), axis=1)
    colours = [MODE_COLOURS.get(m, "black") for m in modes[1:]]
    # On top: where the EKF path departs from the truth is what the eye should find.
    ax.add_collection(
        LineCollection(segments[ok], colors=np.array(colours, dtype=object)[ok].tolist(), lw=2.5, alpha=0.85, zorder=6)
    )
    for mode in dict.fromkeys(modes):
        ax.plot([], [], color=MODE_COLOURS.get(mode, "black"), lw=2.5, label=f"true path: {mode}")


def plot_run(trace: Trace, scene: Scene | None, out: str | os.PathLike[str], *, title: str | None = None, dpi: int = 110) -> Path:
    """Draw one run to `out` (PNG, or any format matplotlib knows by the suffix)."""
    figure_cls = _matplotlib()
    from matplotlib.patches import Polygon  # noqa: PLC0415

    fig = figure_cls(figsize=(10, 15), layout="constrained")
    grid = fig.add_gridspec(5, 1, height_ratios=[4.0, 1.0, 0.8, 1.0, 1.0])
    ax = fig.add_subplot(grid[0])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{trace.path.name}: {trace.result or 'incomplete'}")

    n = trace.cycles
    every = max(n // 12, 1)
    driven = trace.driven
    if scene is not None:
        _draw_scene(ax, scene)
        ok = np.all(np.isfinite(driven), axis=1)
        if ok.sum() >= 2:
            pts = driven[ok]
            plan = GridPlanner(scene, trace.box.inscribed_radius).shortest_path(pts[0, :2], pts[-1, :2])
            if plan.found:
                ax.plot(*plan.points.T, color="#2ca02c", ls=":", lw=1.2, label=f"shortest (disc), {plan.length_m:.2f} m")
    hits = sonar_hits(trace, driven)
    if len(hits):
        ax.scatter(hits[:, 0], hits[:, 1], s=4, color="#e64980", alpha=0.4, lw=0, label="sonar echoes", zorder=2)
    for k in range(0, n, every):
        if np.all(np.isfinite(driven[k])):
            ax.add_patch(Polygon(trace.box.world_corners(driven[k]), closed=True, fill=False, ec="#495057", lw=0.7, zorder=3))
    if trace.truth is not None:
        _mode_coloured_path(ax, trace.truth, trace.modes)
    if trace.odom is not None:
        ax.plot(trace.odom[:, 0], trace.odom[:, 1], color="#d62728", ls="--", lw=1.2, label="odometry", zorder=5)
    ax.plot(trace.pose[:, 0], trace.pose[:, 1], color="#1c7ed6", lw=1.2, label="EKF", zorder=5)
    if trace.cov is not None:
        for k in range(0, n, every):
            if np.all(np.isfinite(trace.cov[k])) and np.all(np.isfinite(trace.pose[k])):
                e = _ellipse(trace.cov[k][:2, :2], trace.pose[k, :2])
                ax.plot(e[:, 0], e[:, 1], color="#1c7ed6", lw=0.8, zorder=6)
        ax.plot([], [], color="#1c7ed6", lw=0.8, label="EKF 2σ ellipses")
    if n:
        ax.plot(*driven[0, :2], marker="^", ms=10, color="#2b8a3e", ls="", label="start", zorder=7)
    if trace.goal is not None and np.isfinite(trace.goal).any():
        g = trace.goal[np.all(np.isfinite(trace.goal), axis=1)][-1]
        ax.plot(*g, marker="*", ms=15, color="#f59f00", mec="black", ls="", label="goal", zorder=7)
    ax.autoscale_view()
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, framealpha=0.85)
    ax.grid(alpha=0.3)

    t = trace.t
    speeds = fig.add_subplot(grid[1])
    for j, (side, colour) in enumerate((("left", "#1c7ed6"), ("right", "#d6336c"))):
        if trace.cmd is not None:
            speeds.step(t, trace.cmd[:, j], where="post", color=colour, ls="--", lw=1.0, label=f"{side} commanded")
        if trace.wheel is not None:
            speeds.plot(t, trace.wheel[:, j], color=colour, lw=1.2, label=f"{side} measured")
    speeds.set_ylabel("wheel speed (m/s)")
    speeds.legend(fontsize=7, ncols=4, loc="upper right")
    speeds.grid(alpha=0.3)

    modes_ax = fig.add_subplot(grid[2], sharex=speeds)
    levels = np.array([MODES.index(m) if m in MODES else -1 for m in trace.modes])
    modes_ax.step(t, levels, where="post", color="black", lw=1.0)
    modes_ax.scatter(t, levels, c=[MODE_COLOURS.get(m, "black") for m in trace.modes], s=6, zorder=3)
    modes_ax.set_yticks(range(len(MODES)), MODES, fontsize=7)
    modes_ax.set_ylabel("mode")
    modes_ax.grid(alpha=0.3)

    sigma_ax = fig.add_subplot(grid[3], sharex=speeds)
    if trace.cov is not None:
        diag = np.sqrt(np.maximum(np.diagonal(trace.cov, axis1=1, axis2=2), 0.0))
        sigma_ax.plot(t, diag[:, 0], label="σx (m)", color="#1c7ed6")
        sigma_ax.plot(t, diag[:, 1], label="σy (m)", color="#37b24d")
        sigma_ax.plot(t, diag[:, 2], label="σθ (rad)", color="#f08c00")
    sigma_ax.set_ylabel("EKF σ")
    sigma_ax.legend(fontsize=7, ncols=3, loc="upper right")
    sigma_ax.grid(alpha=0.3)

    # The paper's Fig. 12 point: how far each estimate is from the truth, and
    # whether the EKF's own 2-sigma bound covers its error.
    error_ax = fig.add_subplot(grid[4], sharex=speeds)
    if trace.truth is not None:
        ekf_err = np.hypot(*(trace.pose[:, :2] - trace.truth[:, :2]).T)
        error_ax.plot(t, ekf_err, color="#1c7ed6", label="EKF position error (m)")
        if trace.odom is not None:
            odom_err = np.hypot(*(trace.odom[:, :2] - trace.truth[:, :2]).T)
            error_ax.plot(t, odom_err, color="#d62728", ls="--", label="odometry position error (m)")
        if trace.cov is not None:
            bound = 2.0 * np.sqrt(np.maximum(trace.cov[:, 0, 0] + trace.cov[:, 1, 1], 0.0))
            error_ax.plot(t, bound, color="#1c7ed6", ls=":", lw=1.0, label="EKF 2σ (m)")
        error_ax.legend(fontsize=7, ncols=3, loc="upper left")
    else:
        error_ax.text(0.5, 0.5, "no truth in this telemetry", transform=error_ax.transAxes, ha="center")
    error_ax.set_ylabel("error vs truth")
    error_ax.set_xlabel("t (s)")
    error_ax.grid(alpha=0.3)

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return out


def plot_telemetry(
    path: str | os.PathLike[str], out: str | os.PathLike[str] | None = None, *, scene: Scene | None = None
) -> tuple[Path, str]:
    """Plot a telemetry file (default: beside it, .png); returns the picture and a note if the map is missing."""
    trace = load_trace(path)
    note = ""
    if scene is None:
        try:
            scene = scene_from_header(trace.header, Path(path))
        except ConfigError as exc:
            note = f"drawn without the map: {exc}"
    target = Path(out) if out is not None else Path(path).with_suffix(".png")
    return plot_run(trace, scene, target), note
