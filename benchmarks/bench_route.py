"""The route planner on the Fig. 12 hall: start-up and one plan, against the previous planner in the same run.

Run: .venv/bin/python benchmarks/bench_route.py [--base REV] [--plans N]

The previous planner is `wheelchaird/route.py` and the `route_*.py` modules
beside it as they were at REV (default: the commit before the compiled
planner came in, the pure-Python A*; `--base main` for the planner on main),
read with `git show` into a temporary package and imported from there: it
lives only in this benchmark. Both are timed (CPU time, `time.process_time`:
steadier than wall time on a shared machine) in the same process on the same
inputs:

- start-up: building the planner for the map (best and median of 5);
- plan, field kept: the daemon's common case, the same goal and no new
  echoes (a re-plan every `replan_every` cycles from where the chair is
  now): N start points on free cells of the hall, one goal;
- plan, new echoes: each plan with a different cluster of remembered echo
  points near the straight line (a new cost grid every time: the new
  planner runs its A* round the changes on the map's field, or keeps the
  route where the echoes cannot change it);
- unreachable: a goal fenced in by echoes, against the same goal with a
  gap in the fence (reachable);
- the daemon's re-plans: every plan the route follower made in one
  lock-step run of paper-fig12 (this tree's daemon, its remembered echoes as
  they were), replayed on both planners, best of 3 per plan; with how many
  of the re-plans due that run the follower kept (`RoutePlanner.judge`).

Printed: p50 / p99 / max in ms for each planner and the ratio old / new of
the p50. Figures, no asserts; the targets (issue 13) are printed beside them.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from wheelchaird.mapfile import load_map
from wheelchaird.route import RoutePlanner, RouteSettings

ROOT = Path(__file__).resolve().parent.parent
MAP = ROOT / "config" / "maps" / "cluttered-hall.toml"
START, GOAL = (-5.0, -5.0), (8.5, 9.5)  # paper-fig12.toml
FIG12 = ROOT / "config" / "scenarios" / "paper-fig12.toml"


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True, text=True).stdout.strip()


def default_base() -> str:
    added = _git("log", "--diff-filter=A", "--format=%H", "--", "wheelchaird/route_field.py").splitlines()
    return f"{added[-1]}^" if added else "HEAD"


def load_old(rev: str, tmp: Path) -> Any:
    """`wheelchaird/route.py` at REV, with the `wheelchaird.route_*` modules it imports taken from REV too."""
    names = [Path(f).stem for f in _git("ls-tree", "--name-only", rev, "wheelchaird/").splitlines()
             if Path(f).name.startswith("route") and f.endswith(".py")]
    package = tmp / "route_previous"
    package.mkdir()
    (package / "__init__.py").write_text("")
    for name in names:
        source = _git("show", f"{rev}:wheelchaird/{name}.py")
        for other in names:
            source = source.replace(f"wheelchaird.{other} ", f"route_previous.{other} ").replace(
                f"wheelchaird.{other}\n", f"route_previous.{other}\n")
        (package / f"{name}.py").write_text(source + "\n")
    sys.path.insert(0, str(tmp))
    try:
        return importlib.import_module("route_previous.route")
    finally:
        sys.path.remove(str(tmp))


def daemon_plans(scenario: Path) -> tuple[list[tuple[Any, Any, Any, Any]], int, int]:
    """(the (start, goal, echoes, doors entered) of every plan the route follower made in one
    lock-step run of the scenario, the re-plans it kept, the plans it made)."""
    import wheelchaird.route as route_module
    from wheelchaird import emulate
    from wheelchaird.config import DEFAULT_CONFIG, load_config
    from wheelchaird.telemetry import TelemetryWriter

    calls: list[tuple[Any, Any, Any, Any]] = []
    original = route_module.RoutePlanner.plan

    def recorded(self: Any, start: Any, goal: Any, obstacles: Any = None, entered: Any = frozenset()) -> Any:
        calls.append((tuple(start), tuple(goal), None if obstacles is None else np.array(obstacles), entered))
        return original(self, start, goal, obstacles, entered)

    route_module.RoutePlanner.plan = recorded  # type: ignore[method-assign]
    try:
        with tempfile.TemporaryDirectory() as tmp, TelemetryWriter(Path(tmp) / "t.jsonl", keep_previous=0) as writer:
            run = emulate.EmulatedRun(load_config(DEFAULT_CONFIG), scenario, fast=True, telemetry=writer)
            try:
                run.begin()
                run.run()
            finally:
                run.finish()
    finally:
        route_module.RoutePlanner.plan = original  # type: ignore[method-assign]
    router = run.daemon.router
    return calls, int(getattr(router, "kept", 0)), len(calls)


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.process_time()
    out = fn()
    return (time.process_time() - t0) * 1000.0, out


def stats(ms: list[float]) -> str:
    a = np.asarray(ms)
    return f"p50 {np.percentile(a, 50):7.2f}  p99 {np.percentile(a, 99):7.2f}  max {a.max():7.2f} ms"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", default=None, help="git revision of the previous planner")
    parser.add_argument("--plans", type=int, default=200, help="plans per case (default 200)")
    args = parser.parse_args(argv)
    base = args.base or default_base()
    building = load_map(MAP)
    segments = building.segments()
    polygons = [np.asarray(p.points, dtype=float) for p in building.polygons]
    rng = np.random.default_rng(12)
    with tempfile.TemporaryDirectory() as tmp:
        old_mod = load_old(base, Path(tmp))
        print(f"route planner on {MAP.name}; previous planner from {_git('rev-parse', '--short', base)}, "
              f"new from the work tree ({_git('rev-parse', '--short', 'HEAD')})")
        builds: dict[str, list[float]] = {"previous": [], "new": []}
        for _ in range(5):
            builds["previous"].append(timed(lambda: old_mod.RoutePlanner(segments, polygons, old_mod.RouteSettings()))[0])
            builds["new"].append(timed(lambda: RoutePlanner(segments, polygons, RouteSettings()))[0])
        old = old_mod.RoutePlanner(segments, polygons, old_mod.RouteSettings())
        new = RoutePlanner(segments, polygons, RouteSettings())
        print("\nstart-up (build for the map), target < 200 ms")
        for name, ms in builds.items():
            print(f"  {name:9s} best {min(ms):7.1f}  median {np.median(ms):7.1f} ms")
        print(f"  ratio previous / new (median): {np.median(builds['previous']) / np.median(builds['new']):.1f}x")

        clear = new.clearance()
        free = np.argwhere(clear > 0.6)
        rng.shuffle(free)
        starts = []
        for iy, ix in free:  # free cells inside the hall (the grid's margin outside the walls is not)
            xy = tuple(new.grid.origin + new.settings.cell_m * np.array([ix, iy]))
            if building.contains_free(xy[0], xy[1], 0.6):
                starts.append(xy)
            if len(starts) == args.plans:
                break

        def case(title: str, calls: list[tuple[Any, Any, Any]], target: str) -> None:
            print(f"\n{title}{target}")
            p50 = {}
            for name, planner in (("previous", old), ("new", new)):
                ms = []
                found = 0
                for start, goal, obstacles in calls:
                    t, route = timed(lambda: planner.plan(start, goal, obstacles))
                    ms.append(t)
                    found += route is not None
                p50[name] = float(np.percentile(ms, 50))
                print(f"  {name:9s} {stats(ms)}   ({found}/{len(calls)} found a route)")
            print(f"  ratio previous / new (p50): {p50['previous'] / p50['new']:.1f}x")
            if "p50 < 3 ms" in target:
                verdict = "met" if p50["new"] < 3.0 else f"MISSED ({p50['new'] / 3.0:.1f} x the target)"
                print(f"  target p50 < 3 ms: {verdict}")

        new.plan(START, GOAL)  # the goal's field, as the first plan of a goto computes it
        case("plan, field kept (same goal, no new echoes)", [(s, GOAL, None) for s in starts], ", target p50 < 3 ms")
        clusters = []
        for k in range(args.plans):
            t = rng.uniform(0.1, 0.9)
            centre = np.array(START) + t * (np.array(GOAL) - np.array(START)) + rng.normal(0.0, 0.5, 2)
            clusters.append(centre + rng.normal(0.0, 0.15, (int(rng.integers(5, 40)), 2)))
        case("plan, new echoes every plan (a new cost grid)",
             [(starts[k], GOAL, clusters[k]) for k in range(args.plans)], ", target p50 < 3 ms")
        ring = np.array([[GOAL[0] + 0.8 * np.cos(a), GOAL[1] + 0.8 * np.sin(a)] for a in np.linspace(0, 2 * np.pi, 80)])
        gap = ring[np.abs(np.arctan2(ring[:, 1] - GOAL[1], ring[:, 0] - GOAL[0]) + np.pi / 2) > 0.6]
        n = min(args.plans, 50)
        case("unreachable goal (fenced in by echoes)", [(starts[k], GOAL, ring) for k in range(n)],
             ", target: no more than a reachable one")
        case("the same goal reachable (a gap in the fence)", [(starts[k], GOAL, gap) for k in range(n)], "")

        calls, kept, made = daemon_plans(FIG12)
        print(f"\nthe daemon's re-plans in one lock-step run of {FIG12.name} (this tree's daemon: {made} plans, "
              f"{kept} due re-plans kept), replayed, best of 3 each")
        p50 = {}
        for name, module in (("previous", old_mod), ("new", None)):
            cls = module.RoutePlanner if module is not None else RoutePlanner
            settings = module.RouteSettings() if module is not None else RouteSettings()
            doors = "entered" in inspect.signature(cls.plan).parameters  # the A* planner had no doors
            best = None
            for _ in range(3):
                planner = cls(segments, polygons, settings)  # a fresh planner: the goal's first plan included
                ms = []
                for start, goal, obstacles, entered in calls:
                    args = (start, goal, obstacles, entered) if doors else (start, goal, obstacles)
                    ms.append(timed(lambda: planner.plan(*args))[0])
                best = ms if best is None else list(np.minimum(best, ms))
            p50[name] = float(np.percentile(best, 50))
            print(f"  {name:9s} {stats(best)}   total {sum(best):7.1f} ms")
        print(f"  ratio previous / new (p50): {p50['previous'] / p50['new']:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
