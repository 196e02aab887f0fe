"""`wheelchaird --emulate`: the same daemon with sim_hw in-process (the only daemon module importing it).

The emulator is built from a scenario (default config/scenarios/bench-straight.toml)
and registered under a name of its own; the daemon's config is the given one
with its two ports pointed at `sim://cb405?emulator=NAME` / `sim://pic?...`,
its map and goal tolerance taken from the scenario. The daemon's clock is the
emulator's: with --fast the world runs in lock-step, as fast as the machine
allows; otherwise in real time. The daemon is told where it stands (the truth
plus the scenario's initial_pose_error) and where to go (the goal), then runs
until it arrives, the time limit passes or the chair collides. A fault does not
end the run: the daemon goes on cycling as it would on the chair (zero, the
fault latched, nothing resumes by itself), so the bench shows what the boards
do next (the CB405's watchdog stopping the wheels, a board coming back); a run
that faulted and did not arrive ends at its time limit with result `fault`.
A bad scenario (file, field, a start or goal the daemon refuses) is a
`ConfigError` naming the file and the field.
"""

from __future__ import annotations

import itertools
import math
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from sim_hw.emulator import Emulator
from sim_hw.mapfile import ScenarioError
from wheelchaird.config import DaemonConfig
from wheelchaird.daemon import CycleRecord, Daemon
from wheelchaird.errors import ConfigError

DEFAULT_SCENARIO = Path(__file__).resolve().parent.parent / "config" / "scenarios" / "bench-straight.toml"
_names = itertools.count(1)
# The particle filter's map tables of emulated runs (built once per map and beam, kept between runs).
EMULATED_CACHE = Path(tempfile.gettempdir()) / f"wheelchaird-cache-{os.getuid()}"

# Exit codes of an emulated run.
EXIT_ARRIVED = 0
EXIT_NOT_ARRIVED = 1


@dataclass
class Outcome:
    """How an emulated run ended."""

    result: str  # arrived | timeout | collision | fault | stopped
    t: float  # when the run ended
    reason: str  # for a fault: the daemon's reason, then when it faulted
    record: CycleRecord | None

    @property
    def exit_code(self) -> int:
        return EXIT_ARRIVED if self.result == "arrived" else EXIT_NOT_ARRIVED


def emulated_config(config: DaemonConfig, emulator: Emulator, name: str, state_dir: Path | None = None) -> DaemonConfig:
    """The config with the boards on the emulator's sim:// ports and the scenario's map and tolerance.

    An emulated chair keeps its state (the learnt calibration) in `state_dir`, not the real
    chair's; the map tables go to a cache shared by the emulated runs of this user.
    """
    boards = config.boards.model_copy(
        update={
            "cb405": config.boards.cb405.model_copy(update={"port": f"sim://cb405?emulator={name}"}),
            "pic": config.boards.pic.model_copy(update={"port": f"sim://pic?emulator={name}"}),
        }
    )
    loc = config.localisation
    update: dict[str, Any] = {"boards": boards, "localisation": loc.model_copy(update={
        "state_dir": state_dir, "cache_dir": loc.cache_dir or EMULATED_CACHE})}
    scenario = emulator.scenario
    if scenario is not None:
        update["map"] = Path(scenario.map_path)
        update["fuzzy"] = config.fuzzy.model_copy(update={"goal_tolerance_m": float(scenario.spec.goal_tolerance)})
    return config.model_copy(update=update)


class EmulatedRun:
    """An emulator and a daemon wired together; `begin()`, then `run()` or step with `daemon.run_cycle()`."""

    def __init__(
        self,
        config: DaemonConfig,
        scenario: Path | str | None = None,
        *,
        fast: bool = True,
        telemetry: Any = None,
        status_out: TextIO | None = None,
        emulator_kwargs: dict[str, Any] | None = None,
        state_dir: Path | None = None,
    ) -> None:
        self.scenario_path = Path(scenario) if scenario is not None else DEFAULT_SCENARIO
        try:
            self.emulator = Emulator.from_scenario(
                self.scenario_path, config.chair, realtime=not fast, **(emulator_kwargs or {})
            )
        except ScenarioError as exc:  # names the file and the field: bad input, not a crash
            raise ConfigError(str(exc)) from None
        self.name = f"wheelchaird-{next(_names)}"
        self.emulator.register(self.name)
        # a run's own state directory (fresh unless given: one run's calibration is not the next's)
        self._own_state = state_dir is None
        self.state_dir = Path(tempfile.mkdtemp(prefix="wheelchaird-state-")) if state_dir is None else Path(state_dir)
        self.config = emulated_config(config, self.emulator, self.name, self.state_dir)
        self.telemetry = telemetry
        self.status_out = status_out
        self.daemon = Daemon(
            self.config,
            self.emulator.daemon_clock(),
            truth=self.emulator.true_pose,
            telemetry=telemetry,
            on_cycle=self._show if status_out is not None else None,
        )
        spec = self.emulator.scenario.spec
        self.goal = (float(spec.goal.x), float(spec.goal.y))
        self.time_limit_s = float(spec.time_limit)
        self.outcome: Outcome | None = None
        self.first_fault: tuple[float, str] | None = None  # when the daemon first faulted, and why
        self._status_shown = False  # a live status line is on the terminal (log lines clear it first)

    def header(self) -> dict[str, Any]:
        chair = self.daemon.chair
        return {
            "period": self.config.cycle.period_s,
            "map": str(self.config.map),
            "scenario": str(self.scenario_path.resolve()),
            "footprint": chair.footprint.model_dump(),
            "sensors": [{"name": s.name, "x": s.x, "y": s.y, "theta": s.theta} for s in chair.sensors],
            "goal": list(self.goal),
            "method": self.config.localisation.method,
            "max_speed_m_s": self.daemon.governor.settings.max_wheel_speed_m_s,
        }

    def begin(self, goto: bool = True) -> None:
        """Start checks, the believed start pose (truth + initial_pose_error), the goal."""
        if self.telemetry is not None:
            self.telemetry.start(self.header())
        self.daemon.start()
        x, y, theta = self.emulator.true_pose()
        err = self.emulator.scenario.spec.noise.initial_pose_error
        reply = self.daemon.set_pose(x + err.x, y + err.y, theta + err.theta)
        if not reply["ok"]:
            raise ConfigError(f"{self.scenario_path}: start: refused by the daemon: {reply['error']}")
        if goto:
            reply = self.daemon.goto(*self.goal)
            if not reply["ok"] and str(reply["error"]).startswith("no route"):
                # the telemetry spec: a goal that has no route ends the run at once, stopped
                self.outcome = Outcome("stopped", self.emulator.now(), str(reply["error"]), None)
            elif not reply["ok"]:
                raise ConfigError(f"{self.scenario_path}: goal: refused by the daemon: {reply['error']}")

    def _ended(self, record: CycleRecord) -> bool:
        if record.mode == "fault" and self.first_fault is None:
            self.first_fault = (record.t, record.reason or "fault")
        if self.emulator.collided:
            self.outcome = Outcome("collision", record.t, f"collision at t = {self.emulator.collision_at_s:.2f} s", record)
        elif record.mode == "arrived":
            self.outcome = Outcome("arrived", record.t, "", record)
        elif record.t >= self.time_limit_s:
            if self.first_fault is not None:
                at, why = self.first_fault
                self.outcome = Outcome("fault", record.t, f"{why} (at t = {at:.1f} s)", record)
            else:
                self.outcome = Outcome("timeout", record.t, f"time limit {self.time_limit_s:g} s", record)
        return self.outcome is not None

    def run(self, stay: bool = False) -> Outcome:
        """Cycle to the end of the scenario (or a shutdown request: stopped); with `stay`, until the
        shutdown request only (a bench with a screen: goal after goal, whatever happens)."""
        if self.outcome is not None and not stay:
            return self.outcome  # ended before the first cycle (a goal with no route)
        record = self.daemon.run(until=None if stay else self._ended)
        if self.outcome is None:
            t = record.t if record is not None else self.emulator.now()
            self.outcome = Outcome("stopped", t, "shutdown requested", record)
        return self.outcome

    def finish(self) -> Outcome:
        """Zero command, MODE = STOP, ports closed; the end telemetry line; the emulator unregistered."""
        outcome = self.outcome or Outcome("stopped", self.emulator.now(), "not run to the end", None)
        self.daemon.shutdown()
        if self.telemetry is not None and not self.telemetry.ended:
            self.telemetry.end(outcome.result, outcome.t, outcome.reason, collided=self.emulator.collided)
        if self._status_shown and self.status_out is not None:
            self.status_out.write("\n")
            self._status_shown = False
        self.emulator.close()
        if self._own_state:
            shutil.rmtree(self.state_dir, ignore_errors=True)
        return outcome

    def boards_summary(self) -> str:
        """What the emulated boards hold now: the CB405's mode, setpoints, watchdog and wheels."""
        cb405 = self.emulator.cb405
        left, right = cb405.wheel_output()
        text = (
            f"cb405 MODE={cb405.mode.name} setpoints {cb405.holding('CMD_LEFT')}/{cb405.holding('CMD_RIGHT')} mm/s"
        )
        if cb405.watchdog_tripped:
            text += ", watchdog tripped"
        if self.first_fault is not None or abs(left) > 1e-9 or abs(right) > 1e-9:
            text += f", wheels {left * 1000:.0f}/{right * 1000:.0f} mm/s"
        if self.first_fault is not None:
            mode = self.daemon.modes.mode
            text += f"; daemon {mode}" + (" (latched, waits for resume)" if mode == "fault" else "")
        return text

    def summary(self) -> str:
        o = self.outcome
        if o is None:
            return f"{self.emulator.scenario.spec.name}: not run"
        pose = self.emulator.true_pose()
        miss = math.hypot(pose[0] - self.goal[0], pose[1] - self.goal[1])
        text = (
            f"{self.emulator.scenario.spec.name}: {o.result} at t = {o.t:.1f} s, "
            f"true pose ({pose[0]:.2f}, {pose[1]:.2f}, {pose[2]:.2f}), {miss:.2f} m from the goal, "
            f"min clearance {self.emulator.min_clearance():.2f} m"
        )
        return text + (f" ({o.reason})" if o.reason else "")

    def _show(self, record: CycleRecord) -> None:
        out = self.status_out
        if out is None or not out.isatty():
            return
        pose = record.pose or [math.nan] * 3
        goal = record.goal  # the daemon's goal now (a `wheelchairctl goto` changes it), not the scenario's
        to_go = f"to go {math.hypot(goal[0] - pose[0], goal[1] - pose[1]):5.2f} m" if goal else "no goal"
        out.write(
            f"\r\x1b[K t {record.t:7.1f} s  {record.mode:8s} pose ({pose[0]:6.2f}, {pose[1]:6.2f}, {pose[2]:5.2f})"
            f"  {to_go} "
        )
        out.flush()
        self._status_shown = True

    def clear_status(self) -> None:
        """Wipe the live status line (before a log line is written to the same terminal)."""
        out = self.status_out
        if self._status_shown and out is not None:
            out.write("\r\x1b[K")
            out.flush()
            self._status_shown = False


def run_scenario(
    config: DaemonConfig,
    scenario: Path | str | None = None,
    *,
    fast: bool = True,
    telemetry: Any = None,
    out: TextIO | None = None,
    emulated: list[EmulatedRun] | None = None,
) -> Outcome:
    """Run one scenario end to end, print the one-line summary to `out`; the Outcome."""
    out = sys.stdout if out is None else out
    run = EmulatedRun(config, scenario, fast=fast, telemetry=telemetry, status_out=out)
    if emulated is not None:
        emulated.append(run)
    try:
        run.begin()
        run.run()
    finally:
        run.finish()
    out.write(run.summary() + "\n")
    out.flush()
    assert run.outcome is not None
    return run.outcome
