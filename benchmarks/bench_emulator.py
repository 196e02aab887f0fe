"""The emulator and its sim:// ports alone: a lock-step run's port traffic recorded, then replayed without the daemon.

Run: .venv/bin/python benchmarks/bench_emulator.py [SCENARIO] [--repeat N] [--method pf|ekf] [--against REV]

One lock-step run of the scenario (default config/scenarios/paper-fig12.toml)
through `wheelchaird.emulate.EmulatedRun` records every call the daemon and
the run make into the emulator: the sim:// ports' write / read / in_waiting /
reset_input_buffer / timeout, the emulated clock's now / sleep_until, and the
truth the telemetry and the outcome read (true_pose, collided, ...), each with
what it returned. The calls are then replayed, in order, on a fresh emulator
of the same scenario with the same two ports: the emulator's whole work (the
world, the boards, the lines, the bytes) with none of the daemon's. Printed:
CPU ms a control cycle, best of `--repeat` replays; every replay must return
what the run saw (same bytes, same truth), else it stops with an error, so
this is a determinism check too.

`--against REV` runs this same file on a temporary worktree of REV (its
sim_hw and firmware_protocol, its daemon to record with) and prints the ratio.
Figures, not asserts.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SCENARIO = ROOT / "config" / "scenarios" / "paper-fig12.toml"

# Emulator calls whose result the run reads (the telemetry's truth, the outcome).
TRUTH = ("true_pose", "min_clearance")
TRUTH_PROPERTIES = ("collided", "collision_at_s")


class Recorder:
    """Wraps the ports' and the clock's methods for a `with`: each outermost call is logged with its result."""

    def __init__(self) -> None:
        self.log: list[tuple[str, str, tuple[Any, ...], Any]] = []
        self._depth = 0
        self._saved: list[tuple[Any, str, Any]] = []

    def _logged(self, kind: str, board_of: Any, fn: Any) -> Any:
        rec = self

        def call(obj: Any, *args: Any) -> Any:
            rec._depth += 1
            try:
                result = fn(obj, *args)
            finally:
                rec._depth -= 1
            where = board_of(obj)
            if rec._depth == 0 and not (kind == "timeout=" and not where):  # not a port being made
                rec.log.append((kind, where, args, result))
            return result

        return call

    def _wrap(self, cls: Any, name: str, board_of: Any) -> None:
        original = cls.__dict__[name] if name in cls.__dict__ else getattr(cls, name)
        if isinstance(original, property):
            getter, setter = original.fget, original.fset
            new: Any = property(
                self._logged(name, board_of, getter),
                self._logged(name + "=", board_of, setter) if setter is not None else None,
            )
        else:
            new = self._logged(name, board_of, original)
        self._saved.append((cls, name, cls.__dict__.get(name)))
        setattr(cls, name, new)

    def __enter__(self) -> Recorder:
        from serial.serialutil import SerialBase

        from sim_hw.emulator import Emulator, EmulatorClock
        from sim_hw.urlhandler.protocol_sim import Serial

        def board(port: Any) -> str:
            return port._board

        def none(_: Any) -> str:
            return ""

        for name in ("read", "write", "reset_input_buffer", "in_waiting"):
            self._wrap(Serial, name, board)
        # the link sets a port's timeout before each read (the port's own property, else pyserial's)
        timeout = Serial.__dict__.get("timeout") or SerialBase.__dict__["timeout"]
        self._saved.append((Serial, "timeout", Serial.__dict__.get("timeout")))
        Serial.timeout = property(timeout.fget, self._logged("timeout=", board, timeout.fset))
        for name in ("now", "sleep_until"):
            self._wrap(EmulatorClock, name, none)
        for name in TRUTH + TRUTH_PROPERTIES:
            self._wrap(Emulator, name, none)
        return self

    def __exit__(self, *exc: object) -> None:
        for cls, name, original in reversed(self._saved):
            if original is None:
                delattr(cls, name)
            else:
                setattr(cls, name, original)
        self._saved.clear()


def record(scenario: Path, method: str) -> tuple[list[tuple[str, str, tuple[Any, ...], Any]], int]:
    """The calls of one lock-step run of `scenario` into its emulator (bench_lockstep's run, telemetry
    and all), and how many cycles it ran."""
    spec = importlib.util.spec_from_file_location("bench_lockstep", Path(__file__).with_name("bench_lockstep.py"))
    assert spec is not None and spec.loader is not None
    lockstep = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(lockstep)
    with tempfile.TemporaryDirectory(prefix="bench-emulator-") as tmp, Recorder() as recorder:
        cycles = lockstep.one_run(scenario, Path(tmp), method)[2]
    return recorder.log, cycles


def replay(scenario: Path, log: list[tuple[str, str, tuple[Any, ...], Any]], chair: Path) -> float:
    """CPU seconds to replay `log` on a fresh emulator of `scenario`; RuntimeError where it answers otherwise."""
    import serial

    from sim_hw.emulator import Emulator

    emulator = Emulator.from_scenario(scenario, chair)
    name = f"bench-emulator-{os.getpid()}-{id(log)}"
    emulator.register(name)
    try:
        ports = {
            board: serial.serial_for_url(f"sim://{board}?emulator={name}", baudrate=19200, parity="E", timeout=0.1)
            for board in ("cb405", "pic")
        }
        clock = emulator.daemon_clock()
        start = time.process_time()
        for i, (kind, board, args, result) in enumerate(log):
            if board:
                port = ports[board]
                if kind == "timeout=":
                    port.timeout = args[0]
                    got = None
                elif kind == "in_waiting":
                    got = port.in_waiting
                else:
                    got = getattr(port, kind)(*args)
            elif kind in ("now", "sleep_until"):
                got = getattr(clock, kind)(*args)
            elif kind in TRUTH_PROPERTIES:
                got = getattr(emulator, kind)
            else:
                got = getattr(emulator, kind)(*args)
            if got != result:
                raise RuntimeError(f"replay diverged at call {i} ({kind} {board}): the run saw {result!r}, the replay {got!r}")
        return time.process_time() - start
    finally:
        for port in ports.values():
            port.close()
        emulator.close()


def measure(scenario: Path, method: str, repeat: int) -> float:
    """Print the replay's figures; CPU ms a cycle, best of `repeat`."""
    from wheelchaird.config import DEFAULT_CONFIG, load_config
    from wheelchaird.logs import configure_logging

    configure_logging("error", sys.stderr)
    chair = load_config(DEFAULT_CONFIG).chair
    log, cycles = record(scenario, method)
    times = [replay(scenario, log, chair) for _ in range(max(1, repeat))]
    best = min(times) * 1e3 / max(cycles, 1)
    print(f"{scenario.stem} {method}: {cycles} cycles, {len(log)} emulator calls replayed identically; "
          f"emulator and its ports {best:.3f} ms a cycle (CPU, best of {len(times)}: "
          f"{', '.join(f'{t * 1e3 / max(cycles, 1):.3f}' for t in times)})")
    return best


def against(rev: str, args: argparse.Namespace) -> float | None:
    """This benchmark's figure on a temporary worktree of `rev` (this file, that tree's packages)."""
    with tempfile.TemporaryDirectory(prefix="bench-emulator-base-") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(tree), rev], check=True)
        try:
            scenario = tree / args.scenario.resolve().relative_to(ROOT)
            out = subprocess.run(
                [sys.executable, __file__, str(scenario), "--repeat", str(args.repeat), "--method", args.method],
                cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)}, capture_output=True, text=True,
            )
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False)
    print(f"--- {rev}, from a worktree of it:")
    print(out.stdout.rstrip())
    if out.returncode:  # a revision this benchmark cannot drive: say so, with its error
        print(f"--- {rev} failed (exit {out.returncode}):\n{out.stderr.rstrip()[-2000:]}")
    for line in out.stdout.splitlines():
        if "emulator and its ports" in line:
            return float(line.split("emulator and its ports ")[1].split(" ms")[0])
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", type=Path, default=DEFAULT_SCENARIO)
    parser.add_argument("--repeat", type=int, default=5, help="replays, the best is printed (default 5)")
    parser.add_argument("--method", choices=["ekf", "pf"], default="pf", help="[localisation] method of the recorded run")
    parser.add_argument("--against", default=None, metavar="REV", help="first run this benchmark at git revision REV")
    args = parser.parse_args()
    print(f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    base = against(args.against, args) if args.against else None
    if args.against:
        print("--- this tree:")
    now = measure(args.scenario.resolve(), args.method, args.repeat)
    if base is not None:
        print(f"  against {args.against}: {base:.3f} -> {now:.3f} ms a cycle ({base / now:.2f}x faster)")
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
