"""A supervised emulated run: the daemon and the emulator in lock-step, with everything a reliability check needs.

`Supervised` wraps wheelchaird.emulate.EmulatedRun and records, per cycle, the
daemon's telemetry record and what the emulated hardware did: every command the
daemon put on the CB405's wire (read at the master's end of the line, before
any line fault, by a recording ByteFilter placed first on the line), every
setpoint pair the CB405 firmware applied (its own log), its mode and wheel
output, and the true pose. Control requests go through the real control path:
a ControlServer on a temporary Unix socket, the daemon's `handle` as handler,
and wheelchaird.ctl.send_request as the client.
"""

from __future__ import annotations

import functools
import json
import math
import re
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_protocol.errors import ProtocolError
from firmware_protocol.frames import WriteMultipleRequest, decode_request
from firmware_protocol.registers import Mode
from sim_hw.line import ByteFilter
from wheelchaird.config import DEFAULT_CONFIG, DaemonConfig, load_config
from wheelchaird.control import ControlServer, ControlSettings
from wheelchaird.ctl import send_request
from wheelchaird.emulate import EmulatedRun
from wheelchaird.telemetry import TelemetryRun, TelemetryWriter, read_telemetry

ROOT = Path(__file__).resolve().parents[2]
FAULT_SCENARIOS = ROOT / "config" / "scenarios" / "faults"
HELD = frozenset({"manual", "stopped", "fault"})
DRIVING = frozenset({"seek", "avoid"})
CMD_START = 0x100  # CMD_LEFT, CMD_RIGHT, CMD_SEQ


def _signed(word: int) -> int:
    return word - 0x10000 if word & 0x8000 else word


@dataclass(frozen=True)
class SentCommand:
    """A wheel command as the daemon wrote it to the CB405's port (mm/s, before any line fault)."""

    t: float
    seq: int
    left_mm_s: int
    right_mm_s: int


@dataclass
class Step:
    """One cycle: the daemon's record and what the hardware did up to the end of it."""

    k: int
    t: float
    mode: str
    reason: str | None
    cmd: list[float] | None
    applied: list[tuple[float, int, int, int]]  # (t, seq, left, right) applied by the CB405 during this cycle
    board_mode: Mode
    wheel_m_s: tuple[float, float]  # the CB405's motor output at the end of the cycle
    truth: tuple[float, float, float]
    health: dict[str, str]  # link health per board, from the daemon's status


def daemon_config(cb405: dict[str, Any] | None = None, **faults: Any) -> DaemonConfig:
    """The shipped config, with [boards.cb405] and [faults] overrides."""
    config = load_config(DEFAULT_CONFIG)
    if faults:
        config = config.model_copy(update={"faults": config.faults.model_copy(update=faults)})
    if cb405:
        boards = config.boards.model_copy(update={"cb405": config.boards.cb405.model_copy(update=cb405)})
        config = config.model_copy(update={"boards": boards})
    return config


class Supervised:
    """An EmulatedRun stepped one cycle at a time, recorded; use as a context manager."""

    def __init__(self, scenario: Path | str, config: DaemonConfig | None = None, *, telemetry: bool = True,
                 emulator_kwargs: dict[str, Any] | None = None, keep_history: bool = True) -> None:
        self._tmp = tempfile.TemporaryDirectory(prefix="wcd-rel-")
        tmp = Path(self._tmp.name)
        self.telemetry_path = tmp / "telemetry.jsonl" if telemetry else None
        self.writer = TelemetryWriter(self.telemetry_path, keep_previous=0) if self.telemetry_path else None
        self.run = EmulatedRun(config or daemon_config(), scenario, fast=True, telemetry=self.writer,
                               emulator_kwargs=emulator_kwargs)
        self.emulator = self.run.emulator
        self.daemon = self.run.daemon
        self.board = self.emulator.cb405
        # keep_history=False (a soak): no per-cycle list, only the last step and a pruned index of commands
        self.keep_history = keep_history
        self.sent: list[SentCommand] = []
        self.sent_index: dict[tuple[int, int, int], float] = {}  # (seq, left, right) -> last time sent
        self.steps: list[Step] = []
        self.last_step: Step | None = None
        self.requests: list[tuple[float, str, dict[str, Any]]] = []  # (t, cmd, reply)
        self.identifies = {"cb405": 0, "pic": 0}
        self._applied_seen = 0
        # Placed first on the CB405 line, so it sees the bytes as the daemon wrote them (faults come after).
        self.emulator.line("cb405").faults.insert(0, ByteFilter(self._record_request))
        self.run.begin(goto=False)
        self._wrap_identify()
        self.server = ControlServer(ControlSettings(socket=str(tmp / "ctl.sock")), self.daemon.handle)
        self.server.start()
        self.goal = self.run.goal

    # ------------------------------------------------------------------ recording
    def _record_request(self, direction: str, data: bytes, t: float) -> bytes:
        if direction == "request":
            try:
                request = decode_request(data)
            except ProtocolError:
                return data
            if isinstance(request, WriteMultipleRequest) and request.start == CMD_START and len(request.values) == 3:
                left, right, seq = request.values
                command = SentCommand(t, seq, _signed(left), _signed(right))
                if self.keep_history:
                    self.sent.append(command)
                self.sent_index[(command.seq, command.left_mm_s, command.right_mm_s)] = t
        return data

    def _wrap_identify(self) -> None:
        """Count the daemon's identity checks of each board (a re-check after a loss shows here)."""
        for name, client in (("cb405", self.daemon.cb405), ("pic", self.daemon.pic)):
            original = client.identify

            def counted(original: Any = original, name: str = name) -> Any:
                self.identifies[name] += 1
                return original()

            client.identify = counted  # type: ignore[method-assign]

    # ------------------------------------------------------------------ driving it
    def control(self, cmd: str, **args: Any) -> dict[str, Any]:
        """A request through the control socket (as wheelchairctl sends it); the reply."""
        reply = send_request(str(self.server.path), {"cmd": cmd, **args})
        self.requests.append((self.emulator.now(), cmd, reply))
        return reply

    def step(self) -> Step:
        """One cycle on its deadline (lock-step: sleeping is what runs the world)."""
        daemon = self.daemon
        assert daemon.timer is not None
        daemon.clock.sleep_until(daemon.timer.deadline())
        record = daemon.run_cycle()
        daemon.timer.advance(daemon.clock.now())
        total = self.board.commands_applied
        log = self.board.applied_commands
        fresh = min(total - self._applied_seen, len(log))
        applied = list(log)[len(log) - fresh:] if fresh else []
        self._applied_seen = total
        if not self.keep_history:
            log.clear()  # read: a soak keeps nothing per cycle, not even the firmware's (bounded) log
        boards = daemon.status().get("boards", {})
        step = Step(
            k=record.k, t=record.t, mode=record.mode, reason=record.reason, cmd=record.cmd,
            applied=[(a.t, a.seq, a.left_mm_s, a.right_mm_s) for a in applied],
            board_mode=self.board.mode, wheel_m_s=tuple(self.board.wheel_output()),  # type: ignore[arg-type]
            truth=self.emulator.true_pose(),
            health={name: str(info.get("health")) for name, info in boards.items()},
        )
        if self.keep_history:
            self.steps.append(step)
        self.last_step = step
        return step

    def steps_until(self, t: float) -> list[Step]:
        """Every cycle whose deadline comes before `t` (the next one then starts at or after `t`)."""
        assert self.daemon.timer is not None
        out = []
        while self.daemon.timer.deadline() < t:
            out.append(self.step())
        return out

    def distance_to_goal(self) -> float:
        x, y, _ = self.emulator.true_pose()
        return math.hypot(x - self.goal[0], y - self.goal[1])

    def drive_to_goal(self, limit_s: float) -> Step:
        """Cycle until arrived (or a hold, a collision, or limit_s); the last step."""
        step = self.last_step or self.step()
        while self.emulator.now() < limit_s and not self.emulator.collided:
            step = self.step()
            if step.mode == "arrived" or step.mode in HELD:
                break
        return step

    # ------------------------------------------------------------------ after the run
    def telemetry(self) -> TelemetryRun:
        assert self.telemetry_path is not None and self.writer is not None
        if not self.writer.ended:
            last = self.last_step
            result = "collision" if self.emulator.collided else "arrived" if last and last.mode == "arrived" else "stopped"
            self.writer.end(result, self.emulator.now(), "")
        self.writer.close()
        return read_telemetry(self.telemetry_path)

    def sent_set(self) -> set[tuple[int, int, int]]:
        return set(self.sent_index)

    def prune_sent(self, older_than_s: float) -> None:
        """Forget commands sent before `older_than_s` (CMD_SEQ wraps at 2^16: keep the window short)."""
        self.sent_index = {key: t for key, t in self.sent_index.items() if t >= older_than_s}

    def close(self) -> None:
        self.server.close()
        try:
            self.run.finish()
        finally:
            if self.writer is not None:
                self.writer.close()
            self._tmp.cleanup()

    def __enter__(self) -> Supervised:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class Verdict:
    """How one fault was answered (for the campaign's table and the soak's counts)."""

    kind: str
    at: float
    detected_k: int | None = None
    detect_cycles: int | None = None
    zero_in_time: bool = False
    problems: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------- the campaign's moments

BASE_SCENARIO = ROOT / "config" / "scenarios" / "paper-fig11.toml"
WALL_CLEARANCE_M = 0.6  # "wall": the footprint's clearance first falls below this (after the start turn)
DOOR_RADIUS_M = 0.35  # "door": the chair's axle first comes this close to the doorway's centre


def doorway_centre() -> tuple[float, float]:
    """The middle of the bedroom's door: between the partition's two inner ends (walls[3] and walls[4])."""
    walls = tomllib.loads((ROOT / "config" / "maps" / "bedroom.toml").read_text())["walls"]
    (x1, y1), (x2, y2) = walls[3][1], walls[4][0]
    return ((x1 + x2) / 2.0, (y1 + y2) / 2.0)


@functools.lru_cache(maxsize=4)
def base_moments(config_key: str = "default") -> dict[str, float]:
    """When the base run (paper-fig11, no events) is at each moment: cycle start times, seconds."""
    door = doorway_centre()
    config = daemon_config() if config_key == "default" else daemon_config(**json.loads(config_key))
    moments: dict[str, float] = {}
    with Supervised(BASE_SCENARIO, config, telemetry=False) as s:
        assert s.control("goto", x=s.goal[0], y=s.goal[1])["ok"]
        while len(moments) < 2 and s.emulator.now() < 200.0:
            step = s.step()
            if "wall" not in moments and step.t > 5.0 and s.emulator.world.min_clearance() < WALL_CLEARANCE_M:
                moments["wall"] = step.t
            if "door" not in moments and math.dist(step.truth[:2], door) < DOOR_RADIUS_M:
                moments["door"] = step.t
    missing = {"wall", "door"} - set(moments)
    if missing:
        raise RuntimeError(f"the base run never reached {sorted(missing)}: the campaign's moments need re-defining")
    return moments


def retimed_scenario(path: Path, dest_dir: Path) -> tuple[Path, float]:
    """A copy of a campaign scenario with its event's `at` moved to its [campaign] moment + offset_s
    in today's base run (the map made absolute); the new `at`."""
    text = path.read_text()
    campaign = tomllib.loads(text).get("campaign", {})
    at = base_moments()[campaign["moment"]] + float(campaign.get("offset_s", 0.0))
    at = round(max(at, 0.01), 3)
    text = re.sub(r"^at = .*$", f"at = {at}", text, count=1, flags=re.M)
    text = text.replace('map = "../../maps/', f'map = "{ROOT}/config/maps/')
    dest = dest_dir / path.name
    dest.write_text(text)
    return dest, at
