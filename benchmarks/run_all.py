"""Run every benchmarks/bench_*.py, one after another, and print their figures.

    .venv/bin/python benchmarks/run_all.py            # all of them
    .venv/bin/python benchmarks/run_all.py stack core # only bench_stack.py and bench_core.py

Each benchmark is its own process (run from the repository root, with this
interpreter), so one cannot warm or disturb the next; its output is printed
as it comes, and a summary of wall times and exit codes ends the run. The
figures are distributions to read, not asserts: the exit status is non-zero
only when a benchmark crashed or timed out.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _selected(names: list[str]) -> list[Path]:
    found = sorted(HERE.glob("bench_*.py"))
    if not names:
        return found
    wanted = {n.removeprefix("bench_").removesuffix(".py") for n in names}
    chosen = [p for p in found if p.stem.removeprefix("bench_") in wanted]
    missing = wanted - {p.stem.removeprefix("bench_") for p in chosen}
    if missing:
        raise SystemExit(f"run_all: no benchmark {sorted(missing)}; have {[p.stem for p in found]}")
    return chosen


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="benchmarks to run (bench_NAME.py), default all")
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds per benchmark (default 900)")
    args = parser.parse_args(argv)
    summary = []
    for path in _selected(args.names):
        print(f"\n=== {path.name} ===", flush=True)
        t0 = time.perf_counter()
        try:
            code = subprocess.run([sys.executable, str(path)], cwd=ROOT, timeout=args.timeout, check=False).returncode
        except subprocess.TimeoutExpired:
            code = "timeout"
        summary.append((path.name, code, time.perf_counter() - t0))
    print("\n=== summary ===")
    for name, code, seconds in summary:
        status = "ok" if code == 0 else f"FAILED ({code})"
        print(f"  {name:28s} {seconds:7.1f} s  {status}")
    return 0 if all(code == 0 for _, code, _ in summary) else 1


if __name__ == "__main__":
    sys.exit(main())
