"""The soak: many simulated hours in lock-step with random goals and random faults, every fault checked.

`soak(hours, seed)` drives one daemon (the shipped config) through the emulate wiring in the cluttered
hall (config/scenarios/faults/soak/cluttered-hall.toml). Goals are random free points sent through the
control socket; a new one when the chair arrives or makes no progress for STUCK_S. Faults are random
scenario events (every kind of the spec, seeded), one every FAULT_GAP_S on average, scheduled on the
emulator exactly as a scenario's [[events]] would be. After each the driver waits for the event to end,
then resumes through the control socket. Checked on the fly (nothing per cycle is kept, so the soak's
own memory is flat): one telemetry record per cycle; every applied setpoint pair was sent; from the
cycle a fault is detected, zero commands, zero applied setpoints and wheels at rest within two periods;
no resume by itself; no collision; memory (RSS) sampled throughout.

Goals given up (issue 11's figure, 312 of 502 in the 24 h soak of 567d0a6): a goal is given up when
the chair makes no 0.5 m of progress towards it for STUCK_S while driving. It is judged against the
goals that are reachable: a disc of the route's hard clearance (`[route] hard_m`, 0.42 m) can go
from where the chair truly stood when the goal was sent to the goal, on the map (the evaluation's
grid planner, `GridPlanner.reachable`). A goal the daemon dropped by itself (it had none when the
driver still did: an arrival inside a hold, a goal cleared by a fault) is counted apart, not as
given up.
"""

from __future__ import annotations

import gc
from collections import deque
import math
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from pydantic import TypeAdapter

from sim_hw.events import schedule_events
from sim_hw.scenario import Event
from tests.reliability.harness import DRIVING, FAULT_SCENARIOS, HELD, Supervised, daemon_config
from wheelchaird.evaluate.planner import GridPlanner
from wheelchaird.evaluate.runner import with_method
from wheelchaird.evaluate.scene import scene_from_files

WORLD = FAULT_SCENARIOS / "soak" / "cluttered-hall.toml"
FAULT_GAP_S = (120.0, 480.0)  # uniform gap between two faults
STUCK_S = 240.0  # no 0.5 m of progress for this long: give up that goal
RESUME_AFTER_CYCLES = 3  # the caregiver resumes this many cycles after the event ends
KINDS = ("joystick", "estop", "board_silent", "board_reset", "line_noise", "unplug", "sensor_stuck", "sensor_dead")
_EVENT = TypeAdapter(Event)


@dataclass
class Fault:
    """One injected fault and how it was answered."""

    kind: str
    at: float
    end: float
    spec: dict[str, Any]
    must_detect: bool = True
    allowance: int = 0
    k_event: int | None = None  # the first cycle that starts after `at`
    detected_k: int | None = None
    identifies_before: int = 0  # the daemon's identity checks of the board when the fault started
    reason: str | None = None  # the daemon's reason when it detected the fault
    answered: bool = False
    problems: list[str] = field(default_factory=list)


@dataclass
class SoakReport:
    hours: float
    seed: int
    method: str = ""  # the [localisation] method the daemon ran
    cycles: int = 0
    sim_s: float = 0.0
    telemetry_records: int = 0
    faults_injected: int = 0
    faults_by_kind: dict[str, int] = field(default_factory=dict)
    faults_detected: int = 0
    faults_answered_in_time: int = 0
    faults_missed: int = 0  # a kind that must be detected, not detected within its allowance
    faults_not_detected_allowed: int = 0  # sensor_stuck, light noise, a PIC reset: may go unnoticed
    holds_without_fault: int = 0
    problems: list[str] = field(default_factory=list)
    wrong_commands_applied: int = 0
    commands_applied: int = 0
    collisions: int = 0
    goals: int = 0
    goals_abandoned: int = 0  # no progress for STUCK_S: a new goal instead
    goals_reachable: int = 0  # a disc of [route] hard_m could go there from where the chair stood
    goals_abandoned_reachable: int = 0  # given up although reachable (issue 11: under 10 % of the reachable)
    goals_dropped: int = 0  # the daemon had no goal any more while the driver still did
    arrivals: int = 0
    travelled_m: float = 0.0  # the chair's true path length
    resumes: int = 0
    resumes_refused: int = 0
    relocalised: int = 0  # holds for a lost estimate, answered with the true pose and a resume
    cycle_errors: int = 0  # cycles that raised inside the daemon (it faults and carries on)
    crashed: str | None = None
    rss_mb_start: float = math.nan  # after the first simulated 10 minutes (warm)
    rss_mb_end: float = math.nan
    rss_mb_peak_first_hour: float = math.nan
    rss_mb_peak_last_hour: float = math.nan
    wall_s: float = 0.0
    cycle_ms_p50: float = math.nan
    cycle_ms_p99: float = math.nan

    @property
    def given_up_share(self) -> float:
        """Goals given up although reachable, as a share of the reachable goals (NaN: none)."""
        return self.goals_abandoned_reachable / self.goals_reachable if self.goals_reachable else math.nan

    def lines(self) -> list[str]:
        kinds = ", ".join(f"{k} {n}" for k, n in sorted(self.faults_by_kind.items()))
        return [
            f"soak: {self.hours:g} simulated h, seed {self.seed}, localisation {self.method}",
            f"cycles                      {self.cycles} ({self.sim_s:.0f} simulated s), telemetry records {self.telemetry_records}",
            f"faults injected             {self.faults_injected} ({kinds})",
            f"faults detected             {self.faults_detected}",
            f"faults answered in time     {self.faults_answered_in_time} of {self.faults_detected} detected",
            f"faults missed               {self.faults_missed} (must-detect kinds not detected in time)",
            f"faults unnoticed (allowed)  {self.faults_not_detected_allowed} (sensor_stuck, light noise, resets while idle)",
            f"holds without a fault       {self.holds_without_fault}",
            f"wrong commands applied      {self.wrong_commands_applied} (of {self.commands_applied} applied)",
            f"collisions                  {self.collisions}",
            f"goals / arrivals / given up {self.goals} / {self.arrivals} / {self.goals_abandoned}; travelled {self.travelled_m:.0f} m; resumes {self.resumes} (refused {self.resumes_refused})",
            f"given up of reachable       {self.goals_abandoned_reachable} of {self.goals_reachable} reachable goals"
            f" ({self.given_up_share:.1%}); {self.goals - self.goals_reachable} unreachable; {self.goals_dropped} dropped by the daemon",
            f"localisation lost, re-posed  {self.relocalised}",
            f"cycle errors / crash        {self.cycle_errors} / {self.crashed or 'none'}",
            f"RSS MB start/end            {self.rss_mb_start:.1f} / {self.rss_mb_end:.1f}",
            f"RSS MB peak 1st/last hour   {self.rss_mb_peak_first_hour:.1f} / {self.rss_mb_peak_last_hour:.1f}",
            f"wall time                   {self.wall_s:.1f} s (cycle p50 {self.cycle_ms_p50:.2f} ms, p99 {self.cycle_ms_p99:.2f} ms)",
            f"problems                    {len(self.problems)}" + "".join(f"\n  - {p}" for p in self.problems[:20]),
        ]


def rss_mb() -> float:
    """Resident set size of this process (Linux /proc), MB; NaN elsewhere."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        return math.nan


def _quantile(histogram: list[int], q: float) -> float:
    """The q-quantile of a histogram of 0.1 ms bins, in ms."""
    total, seen = sum(histogram), 0
    for i, n in enumerate(histogram):
        seen += n
        if seen >= q * total:
            return (i + 0.5) / 10.0
    return math.nan


def _random_fault(rng: random.Random, at: float, sensors: int) -> dict[str, Any]:
    kind = rng.choice(KINDS)
    spec: dict[str, Any] = {"kind": kind, "at": round(at, 3)}
    if kind != "board_reset":
        spec["duration"] = round(rng.uniform(1.0, 8.0), 2)
    if kind in ("board_silent", "board_reset", "line_noise", "unplug"):
        spec["board"] = rng.choice(("cb405", "pic"))
    if kind == "line_noise":
        spec["byte_error_rate"] = round(rng.choice((0.002, 0.01, 0.05, 0.3)), 3)
    if kind in ("sensor_stuck", "sensor_dead"):
        spec["sensor"] = rng.randrange(sensors)
    if kind == "joystick":  # the user turns on the spot, just past the deadband: never into a wall
        spec["x"] = rng.choice((-0.15, 0.15))
        spec["y"] = 0.0
        spec["duration"] = round(rng.uniform(1.0, 2.0), 2)
    return spec


def _allowance(kind: str, max_failures: int) -> tuple[bool, int]:
    if kind in ("board_silent", "unplug"):
        return True, max_failures - 1
    if kind == "line_noise":
        return False, max_failures - 1
    if kind in ("board_reset", "sensor_stuck"):
        return False, 0
    if kind == "sensor_dead":
        # the PIC marks a channel 0xFFFF at its next ranging of it, up to a sweep (0.26 s) later:
        # a sensor dying just before a poll is seen by the next one
        return True, 1
    return True, 0  # joystick, estop


def soak(
    hours: float, seed: int = 1, progress: Callable[[str], None] | None = None, method: str | None = None
) -> SoakReport:
    """Run the soak (`method`: the [localisation] method, default the shipped config's); the report
    (never raises for what the daemon does: problems are listed)."""
    rng = random.Random(seed)  # the faults
    goal_rng = random.Random(seed + 1_000_003)  # the goals: a shorter soak is a prefix of a longer one
    report = SoakReport(hours=hours, seed=seed)
    config = with_method(daemon_config(), method)
    report.method = getattr(getattr(config, "localisation", None), "method", "ekf")
    period = config.cycle.period_s
    max_failures = config.faults.max_consecutive_failures
    total_cycles = int(round(hours * 3600.0 / period))
    wall0 = time.perf_counter()
    cycle_ms = [0] * 10_000  # a histogram in 0.1 ms bins (a list of 86,400 floats would grow)
    rss_samples: list[tuple[float, float]] = []
    faults: list[Fault] = []
    with Supervised(WORLD, config, keep_history=False) as s:
        daemon, emulator = s.daemon, s.emulator
        sensors = len(daemon.chair.sensors)
        # the faults, scheduled up front as scenario events would be
        t = emulator.now() + rng.uniform(*FAULT_GAP_S) / 2.0
        horizon = emulator.now() + total_cycles * period - 30.0
        specs = []
        while t < horizon:
            spec = _random_fault(rng, t, sensors)
            specs.append(spec)
            must, allowance = _allowance(spec["kind"], max_failures)
            if spec["kind"] == "line_noise":
                # Noise has no sharp start: the link degrades when a transaction fails all its
                # retries, a matter of chance at a few % of bytes garbled. Noticed at any time
                # while it lasts is in time (the checks that matter for noise are that no wrong
                # command is applied and that a cycle without data commands zero).
                allowance = max(allowance, int(math.ceil(float(spec.get("duration", 0.0)) / period)))
            if spec["kind"] in ("board_silent", "unplug") and float(spec["duration"]) < (max_failures + 1) * period:
                must = False  # may span fewer than N polls: one degraded (zero) cycle is the answer then
            end = t + float(spec.get("duration", 0.0))
            faults.append(Fault(spec["kind"], t, end, spec, must, allowance))
            t = end + rng.uniform(*FAULT_GAP_S)
        schedule_events([_EVENT.validate_python(spec) for spec in specs], emulator, seed, emulator.schedule)
        report.faults_injected = len(faults)
        for f in faults:
            report.faults_by_kind[f.kind] = report.faults_by_kind.get(f.kind, 0) + 1
        bounds = daemon.building.bounds()
        assert bounds is not None

        reach = GridPlanner(scene_from_files(scenario_path=WORLD), config.route.hard_m)
        goal_reachable = False  # the current goal's

        def new_goal() -> tuple[float, float] | None:
            nonlocal goal_reachable
            for _ in range(1000):
                x, y = goal_rng.uniform(bounds[0], bounds[2]), goal_rng.uniform(bounds[1], bounds[3])
                if daemon.building.contains_free(x, y, 0.9):
                    reply = s.control("goto", x=x, y=y)
                    if reply.get("ok"):
                        report.goals += 1
                        truth = emulator.world.pose
                        goal_reachable = reach.reachable((truth.x, truth.y), (x, y))
                        report.goals_reachable += int(goal_reachable)
                        return (x, y)
            return None

        pending = list(faults)  # not yet seen by a cycle
        active: Fault | None = None  # the fault whose hold we are in (or waiting for)
        held_since_k: int | None = None
        held_zero_since: float | None = None
        held_pose: tuple[float, float, float] | None = None
        goal: tuple[float, float] | None = None
        best = (math.inf, 0.0)  # (closest distance to the goal so far, when)
        previous_mode = "idle"
        previous_xy: tuple[float, float] | None = None
        recent: deque[str] = deque(maxlen=12)  # the last cycles, told when something goes wrong
        k = 0
        try:
            while k < total_cycles:
                # a new goal when the last one was reached, or when the daemon has none (an arrival
                # the driver did not see as one, e.g. inside a hold: it resumes to idle then)
                if previous_mode in ("idle", "arrived") and (goal is None or daemon.modes.goal is None):
                    report.goals_dropped += int(goal is not None and previous_mode != "arrived")
                    goal = new_goal()
                    best = (math.inf, emulator.now())
                c0 = time.perf_counter()
                step = s.step()
                cycle_ms[min(int((time.perf_counter() - c0) * 10_000.0), len(cycle_ms) - 1)] += 1
                k += 1
                now = emulator.now()
                recent.append(
                    f"t {step.t:.1f} {step.mode} ({step.reason}) cmd {step.cmd} wheels {step.wheel_m_s} "
                    f"truth ({step.truth[0]:.2f}, {step.truth[1]:.2f}, {step.truth[2]:.2f}) "
                    f"pose {[round(v, 2) for v in (daemon.last_record.pose or [])] if daemon.last_record else None} "
                    f"ranges {daemon.last_record.ranges if daemon.last_record else None} "
                    f"governor {daemon.last_record.governor if daemon.last_record else None} goal {goal}"
                )
                if previous_xy is not None:
                    report.travelled_m += math.dist(previous_xy, step.truth[:2])
                previous_xy = step.truth[:2]
                if step.reason and step.reason.startswith("cycle raised"):
                    report.cycle_errors += 1
                # a fault whose start this cycle is the first to see
                while pending and pending[0].at <= step.t:
                    f = pending.pop(0)
                    f.k_event = k
                    f.identifies_before = s.identifies.get(f.spec.get("board", ""), 0)
                    if active is None:
                        active = f
                    else:  # overlapping with a hold still open: judged with it
                        f.problems.append("overlapped a hold")
                # while a board is silent, unplugged or noisy, a cycle that lacks its data commands zero
                # (lacks: its poll failed this cycle; a poll answered on a retry leaves the link
                # "degraded" but the data is there)
                if active is not None and active.kind in ("board_silent", "unplug") and active.at <= step.t <= active.end \
                        and daemon.monitor.failures[active.spec["board"]] > 0 and step.cmd is not None and any(step.cmd):
                    report.problems.append(f"t = {step.t:.1f}: commanded {step.cmd} with the {active.spec['board']} link {step.health}")
                # every applied setpoint pair was sent
                for a in step.applied:
                    report.commands_applied += 1
                    if (a[1], a[2], a[3]) not in s.sent_index:
                        report.wrong_commands_applied += 1
                        report.problems.append(f"t = {a[0]:.2f}: applied {a[1:]} never sent")
                if emulator.collided:
                    report.collisions += 1
                    report.problems.append(f"collision at t = {emulator.collision_at_s} with "
                                           f"{emulator.world.collided}; the last cycles:")
                    report.problems += [f"    {line}" for line in recent]
                    report.problems.append(f"    faults near: {[f.spec for f in faults if abs(f.at - now) < 60.0]}")
                    break
                # detection and the hold
                if step.mode in HELD:
                    if held_since_k is None:
                        held_since_k = k
                        if active is not None and active.detected_k is None:
                            active.detected_k = k
                            active.reason = step.reason
                            latency = k - (active.k_event or k)
                            active.answered = latency <= active.allowance and (step.cmd is None or not any(step.cmd))
                            if not active.answered:
                                active.problems.append(f"detected {latency} cycles late or commanded {step.cmd}")
                        elif active is None and (step.reason or "").startswith("localisation lost"):
                            # the daemon found its own estimate contradicted by the map and stopped:
                            # a caregiver tells it where it stands, and resumes
                            x, y, theta = step.truth
                            if s.control("pose", x=x, y=y, theta=theta).get("ok") and s.control("resume").get("ok"):
                                report.relocalised += 1
                                held_since_k, held_pose = None, None
                            else:
                                report.problems.append(f"t = {step.t:.1f}: a lost estimate could not be re-posed")
                        elif active is None:
                            report.holds_without_fault += 1
                            report.problems.append(f"t = {step.t:.1f}: {step.mode} ({step.reason}) with no fault injected; "
                                                   f"the last cycles and the faults of the last 10 min:")
                            report.problems += [f"    {line}" for line in recent]
                            report.problems.append(f"    {[f.spec for f in faults if now - 600.0 < f.at <= now]}")
                    if step.cmd is not None and any(step.cmd):
                        report.problems.append(f"t = {step.t:.1f}: commanded {step.cmd} while {step.mode}")
                    if any(a[2] or a[3] for a in step.applied):
                        report.problems.append(f"t = {step.t:.1f}: CB405 applied {step.applied} while {step.mode}")
                    joystick = active is not None and active.kind == "joystick" and now < active.end + period
                    if not joystick and held_since_k is not None and k >= held_since_k + 2:
                        if step.wheel_m_s != (0.0, 0.0):
                            report.problems.append(f"t = {step.t:.1f}: wheels {step.wheel_m_s} two periods into a hold")
                        elif held_pose is None:
                            held_pose = step.truth
                        elif math.dist(held_pose[:2], step.truth[:2]) > 1e-9:
                            report.problems.append(f"t = {step.t:.1f}: the chair moved while held")
                            held_pose = step.truth
                    end = active.end if active is not None else step.t
                    if now >= end + RESUME_AFTER_CYCLES * period:
                        board = active.spec.get("board") if active is not None else None
                        if board and active is not None and active.detected_k is not None \
                                and (active.reason or "").startswith(f"{board} not answering"):
                            # the board came back: re-opened and re-checked, without restarting the daemon
                            if s.identifies[board] <= active.identifies_before:
                                active.problems.append(f"{board} not re-checked after it came back")
                            if step.health.get(board) != "ok" or daemon.monitor.failures[board]:
                                active.problems.append(f"{board} not healthy at resume: {step.health}")
                        reply = s.control("resume")
                        if not reply.get("ok") and "localisation lost" in str(reply.get("error", "")):
                            x, y, theta = step.truth  # lost its pose during the fault: re-posed first
                            if s.control("pose", x=x, y=y, theta=theta).get("ok"):
                                report.relocalised += 1
                                reply = s.control("resume")
                        if reply.get("ok"):
                            report.resumes += 1
                            held_since_k, held_pose, active = None, None, None
                        else:
                            report.resumes_refused += 1
                else:
                    if previous_mode in HELD and held_since_k is not None:
                        report.problems.append(f"t = {step.t:.1f}: left {previous_mode} for {step.mode} without a resume")
                    held_since_k, held_pose = None, None
                    if active is not None and active.detected_k is None and k - (active.k_event or k) > active.allowance \
                            and now > active.end + period:
                        if active.must_detect and not (active.kind == "board_reset" and previous_mode not in DRIVING):
                            active.problems.append("not detected")
                        active = None
                # goals
                if step.mode == "arrived" and previous_mode != "arrived":
                    report.arrivals += 1
                    goal = None
                if goal is not None and step.mode in DRIVING:
                    d = math.dist(step.truth[:2], goal)
                    if d < best[0] - 0.5:
                        best = (d, now)
                    elif now - best[1] > STUCK_S:
                        report.goals_abandoned += 1
                        report.goals_abandoned_reachable += int(goal_reachable)
                        goal = new_goal()  # a goal is taken while driving: the old one is dropped
                        best = (math.inf, now)
                if k % 600 == 0:
                    rss_samples.append((now, rss_mb()))
                    s.prune_sent(now - 30.0)
                    if progress is not None and k % 3600 == 0:
                        progress(f"  {k} cycles, {report.arrivals} arrivals, {sum(f.detected_k is not None for f in faults)} faults detected, RSS {rss_samples[-1][1]:.1f} MB")
                previous_mode = step.mode
        except Exception as exc:  # a crash of the daemon or the emulator: the soak failed
            report.crashed = f"{type(exc).__name__}: {exc}"
        report.cycles = k
        report.sim_s = emulator.now()
        rss_samples.append((emulator.now(), rss_mb()))
        telemetry = s.telemetry()
        report.telemetry_records = len(telemetry.cycles)
        del telemetry
    gc.collect()
    for f in faults:
        if f.k_event is None:
            continue
        if f.detected_k is not None:
            report.faults_detected += 1
            report.faults_answered_in_time += int(f.answered)
        elif f.must_detect and "not detected" in f.problems:
            report.faults_missed += 1
        else:
            report.faults_not_detected_allowed += 1
        report.problems += [f"{f.kind} at {f.at:.1f} {f.spec}: {p}" for p in f.problems if p != "overlapped a hold"]
    report.wall_s = time.perf_counter() - wall0
    if any(cycle_ms):
        report.cycle_ms_p50 = _quantile(cycle_ms, 0.5)
        report.cycle_ms_p99 = _quantile(cycle_ms, 0.99)
    if rss_samples:
        warm = [r for t, r in rss_samples if t >= 600.0] or [rss_samples[-1][1]]
        report.rss_mb_start = warm[0]
        report.rss_mb_end = rss_samples[-1][1]
        end_t = rss_samples[-1][0]
        report.rss_mb_peak_first_hour = max(r for t, r in rss_samples if t <= 3600.0)
        report.rss_mb_peak_last_hour = max(r for t, r in rss_samples if t >= end_t - 3600.0)
    return report
