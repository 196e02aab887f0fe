"""The route planner on the Fig. 12 hall: start-up and one plan, against the previous planner in the same run.

Run: .venv/bin/python benchmarks/bench_route.py [--base REV] [--plans N]

The previous planner (pure-Python A*) is `wheelchaird/route.py` as it was at
REV (default: the commit before the compiled planner came in), read with
`git show` into a temporary directory and imported from there: it lives only
in this benchmark. Both are timed in the same process on the same inputs:

- start-up: building the planner for the map (best and median of 5);
- plan, field kept: the daemon's common case, the same goal and no new
  echoes (a re-plan every `replan_every` cycles from where the chair is
  now): N start points on free cells of the hall, one goal;
- plan, new echoes: each plan with a different cluster of remembered echo
  points near the straight line (a new cost grid every time: the new
  planner searches its field again);
- unreachable: a goal fenced in by echoes, against the same goal with a
  gap in the fence (reachable).

Printed: p50 / p99 / max in ms for each planner and the ratio old / new of
the p50. Figures, no asserts; the targets (issue 13) are printed beside them.
"""

from __future__ import annotations

import argparse
import importlib.util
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


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True, text=True).stdout.strip()


def default_base() -> str:
    added = _git("log", "--diff-filter=A", "--format=%H", "--", "wheelchaird/route_field.py").splitlines()
    return f"{added[-1]}^" if added else "HEAD"


def load_old(rev: str, tmp: Path) -> Any:
    source = _git("show", f"{rev}:wheelchaird/route.py")
    path = tmp / "route_previous.py"
    path.write_text(source + "\n")
    spec = importlib.util.spec_from_file_location("route_previous", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["route_previous"] = module
    spec.loader.exec_module(module)
    return module


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return (time.perf_counter() - t0) * 1000.0, out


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

        new.plan(START, GOAL)  # the goal's field, as the first plan of a goto computes it
        case("plan, field kept (same goal, no new echoes)", [(s, GOAL, None) for s in starts], ", target p50 < 3 ms")
        clusters = []
        for k in range(args.plans):
            t = rng.uniform(0.1, 0.9)
            centre = np.array(START) + t * (np.array(GOAL) - np.array(START)) + rng.normal(0.0, 0.5, 2)
            clusters.append(centre + rng.normal(0.0, 0.15, (int(rng.integers(5, 40)), 2)))
        case("plan, new echoes every plan (a new cost grid)",
             [(starts[k], GOAL, clusters[k]) for k in range(args.plans)], "")
        ring = np.array([[GOAL[0] + 0.8 * np.cos(a), GOAL[1] + 0.8 * np.sin(a)] for a in np.linspace(0, 2 * np.pi, 80)])
        gap = ring[np.abs(np.arctan2(ring[:, 1] - GOAL[1], ring[:, 0] - GOAL[0]) + np.pi / 2) > 0.6]
        n = min(args.plans, 50)
        case("unreachable goal (fenced in by echoes)", [(starts[k], GOAL, ring) for k in range(n)],
             ", target: no more than a reachable one")
        case("the same goal reachable (a gap in the fence)", [(starts[k], GOAL, gap) for k in range(n)], "")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
