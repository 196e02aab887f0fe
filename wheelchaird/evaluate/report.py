"""Reports of many runs: per-scenario aggregates, report.json / report.csv, terminal tables, comparison.

A report is JSON: `{"version": 1, "runs": [RunMetrics...], "scenarios":
{name: aggregate}}`. An aggregate has the success rate (runs that arrived),
the collision count, and for each figure its median over the runs and its
worst case (with the seed of the worst run). Time to goal, path length,
path-length ratio and goal miss are taken over the runs that arrived (a run
cut short by a timeout or a collision has a short path, not an efficient
one, and its miss is its failure, already counted); the other figures over
every run. "Worst" and "better" follow each figure's direction:
less is better for times, ratios and errors, more for clearance and success,
and closer to 3 (the state dimension) for the mean NEES.

Issue 11's bar for a family of runs (`bar_failures`): no false arrival (a run
that says `arrived` more than `FALSE_ARRIVAL_M` from the goal in truth), at
least 95 % arrive, the estimate's final error at most 0.3 x odometry's in at
least 95 % of the runs, no collision. An aggregate counts `false_arrivals` and
`ratio_ok` (runs within that 0.3) for it; the report's `all` is the aggregate
of every run together. `format_side_by_side` shows two reports (e.g. the EKF
and the particle filter on the same family) per scenario in one table.
"""

from __future__ import annotations

import csv
import json
import math
import os
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wheelchaird.evaluate.metrics import RunMetrics

__all__ = [
    "FIGURES",
    "Change",
    "ScenarioComparison",
    "aggregate",
    "bar_failures",
    "build_report",
    "compare_reports",
    "format_comparison",
    "format_side_by_side",
    "report_label",
    "format_table",
    "load_report",
    "write_report",
]

REPORT_VERSION = 1
NEES_TARGET = 3.0  # E[NEES] of a consistent 3-state filter
ARRIVED_ONLY = frozenset({"time_to_goal_s", "path_length_m", "path_length_ratio", "time_ratio", "goal_miss_m"})
FALSE_ARRIVAL_M = 0.30  # an arrival farther than this from the goal in truth is false (issue 11)
RATIO_TO_ODOM = 0.3  # the estimate's final error should be at most this times odometry's
BAR_SHARE = 0.95  # ... in this share of the runs, which arrive in the same share

# figure -> direction: "low" (less is better), "high", or "nees" (closer to 3 is better)
FIGURES: dict[str, str] = {
    "time_to_goal_s": "low",
    "path_length_m": "low",
    "path_length_ratio": "low",
    "time_ratio": "low",
    "goal_miss_m": "low",
    "min_clearance_m": "high",
    "ekf_rmse_m": "low",
    "ekf_final_error_m": "low",
    "odom_rmse_m": "low",
    "odom_final_error_m": "low",
    "mean_nees": "nees",
    "ekf_max_error_m": "low",
    "final_error_ratio": "low",
    "compute_ms_p99": "low",
    "latency_ms_p50": "low",
}


def _badness(value: float, direction: str) -> float:
    if direction == "low":
        return value
    if direction == "high":
        return -value
    return abs(math.log(value / NEES_TARGET)) if value > 0 else math.inf


def aggregate(runs: Sequence[RunMetrics]) -> dict[str, Any]:
    """One scenario's aggregate over its runs: success rate, collisions, medians, worst cases."""
    n = len(runs)
    arrived = [r for r in runs if r.result == "arrived"]
    out: dict[str, Any] = {
        "runs": n,
        "arrived": len(arrived),
        "success_rate": len(arrived) / n if n else None,
        "collisions": sum(r.collisions for r in runs),
        "runs_with_collision": sum(1 for r in runs if r.collisions > 0),
        "results": {res: sum(1 for r in runs if r.result == res) for res in sorted({r.result for r in runs})},
        "false_arrivals": sum(1 for r in arrived if _usable(r.goal_miss_m) and r.goal_miss_m > FALSE_ARRIVAL_M),
        "ratio_ok": sum(1 for r in runs if _usable(r.final_error_ratio) and r.final_error_ratio <= RATIO_TO_ODOM),
    }
    out["ratio_ok_share"] = out["ratio_ok"] / n if n else None
    for name, direction in FIGURES.items():
        pool = arrived if name in ARRIVED_ONLY else runs
        values = [(getattr(r, name), r.seed) for r in pool if _usable(getattr(r, name))]
        if not values:
            out[f"median_{name}"] = out[f"worst_{name}"] = out[f"worst_{name}_seed"] = None
            continue
        out[f"median_{name}"] = statistics.median(v for v, _ in values)
        worst_value, worst_seed = max(values, key=lambda vs: _badness(vs[0], direction))
        out[f"worst_{name}"] = worst_value
        out[f"worst_{name}_seed"] = worst_seed
    return out


def bar_failures(agg: dict[str, Any]) -> list[str]:
    """What of issue 11's bar an aggregate misses (empty: it meets it)."""
    failures = []
    if agg.get("false_arrivals", 0):
        failures.append(f"{agg['false_arrivals']} false arrival(s)")
    if (agg.get("success_rate") or 0.0) < BAR_SHARE:
        failures.append(f"{agg['arrived']} of {agg['runs']} arrived")
    if (agg.get("ratio_ok_share") or 0.0) < BAR_SHARE:
        failures.append(f"final error <= {RATIO_TO_ODOM} x odometry's in {agg.get('ratio_ok', 0)} of {agg['runs']}")
    if agg.get("collisions", 0):
        failures.append(f"{agg['collisions']} collision(s)")
    return failures


def _usable(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def build_report(runs: Iterable[RunMetrics], **meta: Any) -> dict[str, Any]:
    """The report of these runs (scenarios in first-seen order); `meta` goes in as is."""
    runs = list(runs)
    by_scenario: dict[str, list[RunMetrics]] = {}
    for run in runs:
        by_scenario.setdefault(run.scenario, []).append(run)
    return {
        "version": REPORT_VERSION,
        **meta,
        "scenarios": {name: aggregate(group) for name, group in by_scenario.items()},
        "all": aggregate(runs),
        "runs": [r.as_dict() for r in runs],
    }


def _clean(value: Any) -> Any:
    """JSON has no NaN or infinity: write null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def write_report(report: dict[str, Any], out_dir: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Write report.json and report.csv in out_dir; returns their paths.

    The CSV has one row a run (`kind` = run) and, per scenario, a `median` and
    a `worst` row carrying the aggregate in the same figure columns.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    json_path, csv_path = out / "report.json", out / "report.csv"
    json_path.write_text(json.dumps(_clean(report), indent=2, allow_nan=False) + "\n")
    columns = ["kind", *RunMetrics.field_names(), "success_rate"]
    with csv_path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        for run in report["runs"]:
            writer.writerow(_clean({"kind": "run", **run}))
        for name, agg in report["scenarios"].items():
            for kind in ("median", "worst"):
                row: dict[str, Any] = {"kind": kind, "scenario": name, "success_rate": agg["success_rate"]}
                row["collisions"] = agg["collisions"]
                for figure in FIGURES:
                    row[figure] = agg.get(f"{kind}_{figure}")
                writer.writerow(_clean(row))
    return json_path, csv_path


def load_report(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A report.json, checked enough to compare; errors name the file."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise ValueError(f"{path}: no such report") from exc
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from exc
    if not isinstance(data, dict) or data.get("version") != REPORT_VERSION or not isinstance(data.get("scenarios"), dict):
        raise ValueError(f"{path}: not a wheelchair-eval report (version {REPORT_VERSION} with 'scenarios')")
    return data


# Terminal ---------------------------------------------------------------------


def _fmt(value: Any, digits: int = 2, scale: float = 1.0, suffix: str = "") -> str:
    if not _usable(value):
        return "-"
    return f"{value * scale:.{digits}f}{suffix}"


_SUMMARY_COLUMNS = [
    ("scenario", None),
    ("runs", None),
    ("success", None),
    ("false", None),
    ("coll", None),
    ("<=0.3 odom", None),
    ("t_goal s", "median_time_to_goal_s"),
    ("ratio", "median_path_length_ratio"),
    ("ratio max", "worst_path_length_ratio"),
    ("time x max", "worst_time_ratio"),
    ("miss m", "median_goal_miss_m"),
    ("clear min m", "worst_min_clearance_m"),
    ("EKF rmse m", "median_ekf_rmse_m"),
    ("odom rmse m", "median_odom_rmse_m"),
    ("EKF final m", "median_ekf_final_error_m"),
    ("final/odom", "median_final_error_ratio"),
    ("max err m", "worst_ekf_max_error_m"),
    ("NEES", "median_mean_nees"),
]
_FIRST_FIGURE = 6  # the columns before it are counts


def _summary_row(name: str, agg: dict[str, Any]) -> list[str]:
    row = [name, str(agg["runs"]), _fmt(agg["success_rate"], 0, 100, "%"), str(agg.get("false_arrivals", "-"))]
    row += [str(agg["collisions"]), _fmt(agg.get("ratio_ok_share"), 0, 100, "%")]
    row += [_fmt(agg.get(key), 1 if key == "median_time_to_goal_s" else 3) for _, key in _SUMMARY_COLUMNS[_FIRST_FIGURE:]]
    return row


def _table(rows: list[list[str]]) -> str:
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.rjust(w) if i else cell.ljust(w) for i, (cell, w) in enumerate(zip(row, widths))) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def format_table(report: dict[str, Any], runs: bool = False) -> str:
    """The per-scenario summary (and, with runs=True, a line per run) as aligned text."""
    rows = [[title for title, _ in _SUMMARY_COLUMNS]]
    for name, agg in report["scenarios"].items():
        rows.append(_summary_row(name, agg))
    if len(report["scenarios"]) > 1 and "all" in report:
        rows.append(_summary_row("all", report["all"]))
    text = _table(rows)
    if runs:
        per_run = [["scenario", "seed", "result", "t s", "miss m", "length m", "ratio", "time x", "clear m",
                    "EKF rmse", "odom rmse", "final/odom", "max err", "NEES"]]
        for r in report["runs"]:
            per_run.append(
                [
                    r["scenario"],
                    str(r["seed"]),
                    r["result"],
                    _fmt(r["sim_time_s"], 1),
                    _fmt(r["goal_miss_m"], 2),
                    _fmt(r["path_length_m"], 2),
                    _fmt(r["path_length_ratio"], 3),
                    _fmt(r.get("time_ratio"), 2),
                    _fmt(r["min_clearance_m"], 3),
                    _fmt(r["ekf_rmse_m"], 3),
                    _fmt(r["odom_rmse_m"], 3),
                    _fmt(r.get("final_error_ratio"), 3),
                    _fmt(r.get("ekf_max_error_m"), 3),
                    _fmt(r["mean_nees"], 2),
                ]
            )
        text = _table(per_run) + "\n\n" + text
    return text


# Comparison --------------------------------------------------------------------


@dataclass(frozen=True)
class Change:
    """One figure of one scenario, before (A) and after (B)."""

    figure: str
    before: float | None
    after: float | None
    verdict: str  # "better", "worse", "same", "new", "gone"


@dataclass
class ScenarioComparison:
    """What got better and what got worse in one scenario (or that it is only in A or B)."""

    scenario: str
    status: str  # "both", "only_a", "only_b"
    changes: list[Change] = field(default_factory=list)

    def by_verdict(self, verdict: str) -> list[Change]:
        return [c for c in self.changes if c.verdict == verdict]


def _verdict(before: Any, after: Any, direction: str, rel_tol: float, abs_tol: float) -> str:
    if not _usable(before) and not _usable(after):
        return "same"
    if not _usable(before):
        return "new"
    if not _usable(after):
        return "gone"
    if math.isclose(before, after, rel_tol=rel_tol, abs_tol=abs_tol):
        return "same"
    return "better" if _badness(after, direction) < _badness(before, direction) else "worse"


_COMPARED: list[tuple[str, str]] = [
    ("success_rate", "high"),
    ("collisions", "low"),
    ("false_arrivals", "low"),
    ("ratio_ok_share", "high"),
    *[(f"median_{name}", d) for name, d in FIGURES.items()],
    ("worst_min_clearance_m", "high"),
    ("worst_path_length_ratio", "low"),
    ("worst_ekf_final_error_m", "low"),
    ("worst_ekf_max_error_m", "low"),
    ("worst_time_to_goal_s", "low"),
]


def compare_reports(
    a: dict[str, Any], b: dict[str, Any], rel_tol: float = 0.02, abs_tol: float = 1e-3
) -> list[ScenarioComparison]:
    """Per scenario, each aggregate figure of A against B; within the tolerances is "same"."""
    out: list[ScenarioComparison] = []
    names = list(a["scenarios"]) + [n for n in b["scenarios"] if n not in a["scenarios"]]
    for name in names:
        if name not in b["scenarios"]:
            out.append(ScenarioComparison(name, "only_a"))
            continue
        if name not in a["scenarios"]:
            out.append(ScenarioComparison(name, "only_b"))
            continue
        before, after = a["scenarios"][name], b["scenarios"][name]
        changes = [
            Change(key, before.get(key), after.get(key), _verdict(before.get(key), after.get(key), d, rel_tol, abs_tol))
            for key, d in _COMPARED
        ]
        out.append(ScenarioComparison(name, "both", changes))
    return out


def format_comparison(comparisons: list[ScenarioComparison], label_a: str = "A", label_b: str = "B") -> str:
    """Readable lines: per scenario, what got better and what got worse."""
    lines = [f"comparing {label_a} -> {label_b}"]
    for comp in comparisons:
        if comp.status != "both":
            where = label_a if comp.status == "only_a" else label_b
            lines.append(f"{comp.scenario}: only in {where}")
            continue
        better, worse = comp.by_verdict("better"), comp.by_verdict("worse")
        if not better and not worse:
            lines.append(f"{comp.scenario}: no change")
            continue
        lines.append(f"{comp.scenario}:")
        for title, group in (("better", better), ("worse", worse)):
            for c in group:
                delta = ""
                if _usable(c.before) and _usable(c.after) and c.before:
                    delta = f" ({(c.after - c.before) / abs(c.before):+.1%})"
                lines.append(f"  {title:6s} {c.figure}: {_fmt(c.before, 3)} -> {_fmt(c.after, 3)}{delta}")
        for c in comp.changes:
            if c.verdict in ("new", "gone"):
                lines.append(f"  {c.verdict:6s} {c.figure}: {_fmt(c.before, 3)} -> {_fmt(c.after, 3)}")
    return "\n".join(lines)


def report_label(report: dict[str, Any], fallback: str) -> str:
    """A short name of a report: its method (and sonar perturbation) when it says, else `fallback`."""
    method = report.get("method")
    perturb = report.get("perturb_sonar") or 0.0
    if not method and not perturb:
        return fallback
    return (method or "as configured") + (f", sonar {perturb:+g}" if perturb else "")


_SIDE = [
    # title, how to show one aggregate
    ("arrived", lambda g: f"{g['arrived']}/{g['runs']}"),
    ("false", lambda g: str(g.get("false_arrivals", "-"))),
    ("<=0.3 odom", lambda g: _fmt(g.get("ratio_ok_share"), 0, 100, "%")),
    ("final/odom", lambda g: _fmt(g.get("median_final_error_ratio"), 2)),
    ("final m", lambda g: _fmt(g.get("median_ekf_final_error_m"), 2)),
    ("coll", lambda g: str(g["collisions"])),
    ("NEES", lambda g: _fmt(g.get("median_mean_nees"), 1)),
    ("max err m", lambda g: _fmt(g.get("worst_ekf_max_error_m"), 2)),
]


def format_side_by_side(a: dict[str, Any], b: dict[str, Any], label_a: str = "A", label_b: str = "B") -> str:
    """Per scenario, A's and B's figures next to each other (A | B in each column), then every run together.

    Columns: arrivals, false arrivals, share of runs whose final error is at
    most 0.3 x odometry's, the median of that ratio and of the final error,
    collisions, median NEES, the worst max error; and whether the family
    meets issue 11's bar (`bar_failures`).
    """
    names = list(a["scenarios"]) + [n for n in b["scenarios"] if n not in a["scenarios"]]
    rows = [["scenario", *[title for title, _ in _SIDE]]]
    for name, ga, gb in [*((n, a["scenarios"].get(n), b["scenarios"].get(n)) for n in names),
                         ("all", a.get("all"), b.get("all"))]:
        if ga is None and gb is None:
            continue
        rows.append([name, *[f"{show(ga) if ga else '-'} | {show(gb) if gb else '-'}" for _, show in _SIDE]])
    lines = [f"side by side: {label_a} | {label_b}", _table(rows)]
    for label, report in ((label_a, a), (label_b, b)):
        agg = report.get("all")
        if agg is not None:
            failures = bar_failures(agg)
            lines.append(f"{label}: " + ("meets issue 11's bar" if not failures else "misses issue 11's bar: " + "; ".join(failures)))
    return "\n".join(lines)
