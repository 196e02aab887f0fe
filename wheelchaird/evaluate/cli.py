"""`wheelchair-eval`: run scenarios and report, plot a run, compare two reports, calibrate the EKF's noise.

    wheelchair-eval run SCENARIO... [--seeds N] [--first-seed S] [--jobs J] [--out DIR] [--runs] [--plots]
                        [--config FILE] [--method ekf|pf] [--perturb-sonar F]
    wheelchair-eval metrics TELEMETRY... [--scenario FILE | --map FILE]
    wheelchair-eval plot TELEMETRY [-o FILE.png] [--scenario FILE | --map FILE]
    wheelchair-eval compare A/report.json B/report.json [--tolerance REL] [--strict]
    wheelchair-eval calibrate TELEMETRY [--skip SECONDS]
    wheelchair-eval export TELEMETRY [-o FILE.mcap] [--map FILE]      MCAP with Foxglove schemas

Exit status: 0 when every run arrived without a collision (run), or the
command did its work; 1 when some run failed (run) or, with --strict,
something got worse (compare); 2 on bad input (a file that
cannot be read, a bad option), with the file and the problem on stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from wheelchaird.errors import ConfigError
from wheelchaird.evaluate.metrics import RunMetrics

__all__ = ["main"]


def _progress(stream: object) -> object:
    tty = getattr(stream, "isatty", lambda: False)()

    def show(done: int, total: int, m: RunMetrics) -> None:
        width = 24
        filled = int(width * done / total)
        bar = "#" * filled + "." * (width - filled)
        what = f"{m.scenario} seed {m.seed}: {m.result}"
        if m.time_to_goal_s is not None:
            what += f" in {m.time_to_goal_s:.0f} s"
        line = f"[{bar}] {done}/{total} {what}"
        if m.result == "error":  # a bad scenario or a crash: the reason in full, on a line of its own
            print(("\r" if tty else "") + f"{line}: {m.reason}", file=stream, flush=True)  # type: ignore[arg-type]
            return
        if m.result != "arrived" and m.reason:
            line += f" ({m.reason})"
        if tty:
            print(f"\r{line:<100.100}", end="" if done < total else "\n", file=stream, flush=True)  # type: ignore[arg-type]
        else:
            print(line, file=stream, flush=True)  # type: ignore[arg-type]

    return show


def _cmd_run(args: argparse.Namespace) -> int:
    from wheelchaird.evaluate.clock import utc_now_iso  # noqa: PLC0415
    from wheelchaird.evaluate.report import build_report, format_table, write_report  # noqa: PLC0415
    from wheelchaird.evaluate.runner import check_method, plan_jobs, run_jobs, source_version  # noqa: PLC0415

    from wheelchaird.config import load_config  # noqa: PLC0415

    load_config(args.config) if args.config is not None else load_config()  # a bad one is bad input: exit 2
    check_method(args.config, args.method)
    jobs = plan_jobs(
        args.scenarios,
        args.seeds,
        args.out,
        args.config,
        first_seed=args.first_seed,
        method=args.method,
        perturb_sonar=args.perturb_sonar,
    )
    workers = args.jobs or max(os.cpu_count() or 1, 1)
    how = f", method {args.method}" if args.method else ""
    how += f", sonars perturbed by {args.perturb_sonar:+g}" if args.perturb_sonar else ""
    print(f"{len(jobs)} runs ({len(args.scenarios)} scenarios x {args.seeds} seeds{how}), {workers} processes", file=sys.stderr)
    runs = run_jobs(jobs, workers, progress=_progress(sys.stderr))  # type: ignore[arg-type]
    report = build_report(
        runs,
        created=utc_now_iso(),
        source=source_version(),
        seeds=args.seeds,
        first_seed=args.first_seed,
        # the method asked for, else the one the daemon said it ran (the config's default)
        method=args.method or "/".join(sorted({r.method for r in runs if r.method})) or None,
        perturb_sonar=args.perturb_sonar,
        scenario_files=[str(Path(s).resolve()) for s in args.scenarios],
    )
    json_path, csv_path = write_report(report, args.out)
    print(format_table(report, runs=args.runs))
    print(f"\nreport: {json_path}  {csv_path}")
    if args.plots:
        from wheelchaird.evaluate.plot import plot_telemetry  # noqa: PLC0415

        first: dict[str, RunMetrics] = {}
        for job, m in zip(jobs, runs, strict=True):
            if m.result != "error":
                first.setdefault(job.name, m)
        for name, m in first.items():
            out, _ = plot_telemetry(m.telemetry, Path(args.out) / "img" / f"{name}-seed{m.seed}.png")
            print(f"plot: {out}")
    failed = [r for r in runs if not (r.result == "arrived" and r.collisions == 0)]
    if failed:
        kinds = sorted({r.result for r in failed})
        print(f"wheelchair-eval run: {len(failed)} of {len(runs)} runs did not arrive ({', '.join(kinds)}): exit 1",
              file=sys.stderr)
    return 1 if failed else 0


def _scene_override(args: argparse.Namespace) -> object:
    from wheelchaird.evaluate.scene import scene_from_files  # noqa: PLC0415

    if args.scenario or args.map:
        return scene_from_files(scenario_path=args.scenario, map_path=args.map)
    return None


def _cmd_metrics(args: argparse.Namespace) -> int:
    from wheelchaird.evaluate.metrics import metrics_from_file  # noqa: PLC0415
    from wheelchaird.evaluate.report import build_report, format_table  # noqa: PLC0415

    scene = _scene_override(args)
    runs = [metrics_from_file(p, scene=scene, scenario=Path(p).stem) for p in args.telemetry]  # type: ignore[arg-type]
    if args.json:
        print(json.dumps([r.as_dict() for r in runs], indent=2))
    else:
        print(format_table(build_report(runs), runs=True))
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from wheelchaird.evaluate.plot import plot_telemetry  # noqa: PLC0415

    out, note = plot_telemetry(args.telemetry, args.output, scene=_scene_override(args))  # type: ignore[arg-type]
    if note:
        print(f"wheelchair-eval plot: {note}", file=sys.stderr)
    print(out)
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from wheelchaird.evaluate.report import (  # noqa: PLC0415
        compare_reports,
        format_comparison,
        format_side_by_side,
        load_report,
        report_label,
    )

    a, b = load_report(args.a), load_report(args.b)
    comparisons = compare_reports(a, b, rel_tol=args.tolerance)
    for label, report in ((args.a, a), (args.b, b)):
        source = report.get("source") or {}
        print(f"{label}: {report_label(report, 'as configured')}, made {report.get('created', '?')} from commit "
              f"{source.get('commit', '?')}" + (" (with uncommitted changes)" if source.get("dirty") else ""))
    print(format_side_by_side(a, b, report_label(a, "A"), report_label(b, "B")))
    print()
    print(format_comparison(comparisons, str(args.a), str(args.b)))
    if args.strict:  # for CI: a regression (or a scenario no longer run) fails the job
        regressed = [c.scenario for c in comparisons if c.status == "only_a" or c.by_verdict("worse") or c.by_verdict("gone")]
        if regressed:
            print(f"wheelchair-eval compare: worse in {', '.join(regressed)}", file=sys.stderr)
            return 1
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from wheelchaird.evaluate.calibrate import calibrate, format_calibration  # noqa: PLC0415
    from wheelchaird.evaluate.trace import load_trace  # noqa: PLC0415

    print(format_calibration(calibrate(load_trace(args.telemetry), skip_s=args.skip)))
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from wheelchaird.evaluate.export import export_mcap  # noqa: PLC0415

    output = args.output or Path(args.telemetry).with_suffix(".mcap")
    counts = export_mcap(args.telemetry, output, map_path=args.map)
    print(f"{output}: {sum(counts.values())} messages on {len(counts)} topics")
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wheelchair-eval", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser(
        "run",
        help="drive scenarios in lock-step and report",
        description="Drive each scenario over SEEDS seeds in lock-step and write report.json and report.csv.",
        epilog="Exit status: 0 when every run arrived without a collision; 1 when some run did not "
        "(timeout, collision, fault, or error: a scenario that cannot be loaded, its reason on stderr); "
        "2 on bad input (an option, an unreadable config).",
    )
    run.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario TOML files")
    run.add_argument("--seeds", type=int, default=1, help="runs per scenario: its seed and the next ones (default 1)")
    run.add_argument("--jobs", type=int, default=0, help="parallel processes (default: one per CPU)")
    run.add_argument("--out", type=Path, default=Path("eval-out"), help="report directory (default eval-out)")
    run.add_argument("--runs", action="store_true", help="also print a line per run")
    run.add_argument("--plots", action="store_true", help="draw each scenario's first run into OUT/img/")
    run.add_argument("--config", type=Path, default=None, help="the daemon's config (default config/wheelchaird.toml)")
    run.add_argument("--first-seed", type=int, default=None, help="the first seed (default: each scenario's own)")
    run.add_argument("--method", default=None, help="the [localisation] method for these runs (ekf, pf; default: the config's)")
    run.add_argument(
        "--perturb-sonar", type=float, default=0.0, metavar="F",
        help="emulated beam width, specular cut-off and sonar sigma times 1 + F (e.g. 0.3), against what the daemon assumes",
    )
    run.set_defaults(func=_cmd_run)

    metrics = sub.add_parser("metrics", help="measure recorded telemetry files")
    metrics.add_argument("telemetry", nargs="+", type=Path)
    metrics.add_argument("--json", action="store_true", help="print JSON instead of a table")
    metrics.set_defaults(func=_cmd_metrics)

    plot = sub.add_parser("plot", help="draw one run (needs the plot extra: matplotlib)")
    plot.add_argument("telemetry", type=Path)
    plot.add_argument("-o", "--output", type=Path, default=None, help="picture file (default: TELEMETRY.png)")
    plot.set_defaults(func=_cmd_plot)

    for p in (metrics, plot):
        p.add_argument("--scenario", type=Path, default=None, help="the world, if the header's paths do not resolve")
        p.add_argument("--map", type=Path, default=None, help="a bare map instead of a scenario")

    compare = sub.add_parser("compare", help="per scenario, what got better and what got worse")
    compare.add_argument("a", type=Path, metavar="A/report.json")
    compare.add_argument("b", type=Path, metavar="B/report.json")
    compare.add_argument("--tolerance", type=float, default=0.02, help="relative change counted as no change")
    compare.add_argument("--strict", action="store_true", help="exit 1 when any figure of any scenario got worse")
    compare.set_defaults(func=_cmd_compare)

    export = sub.add_parser("export", help="a run as MCAP with Foxglove's schemas (needs the export extra)")
    export.add_argument("telemetry", type=Path)
    export.add_argument("-o", "--output", type=Path, default=None, help="MCAP file (default: TELEMETRY.mcap)")
    export.add_argument("--map", type=Path, default=None, help="the map, if the header's path does not resolve")
    export.set_defaults(func=_cmd_export)

    cal = sub.add_parser("calibrate", help="eq. 19-20: sensor noise from a still recording, as config values")
    cal.add_argument("telemetry", type=Path)
    cal.add_argument("--skip", type=float, default=0.0, help="seconds at the start to leave out (settling)")
    cal.set_defaults(func=_cmd_calibrate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `wheelchair-eval` console script."""
    args = _parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ConfigError, ValueError, OSError) as exc:
        print(f"wheelchair-eval {args.command}: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # PlotUnavailable and other refusals with a clear message
        print(f"wheelchair-eval {args.command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
