"""The emulator: the world, both boards' firmware, their two lines and one clock, advanced event by event.

`advance_to(t)` runs everything up to `t` in time order: frames ending on a
line (3.5 characters of silence), the boards' own timers (ramp, watchdog,
sonar firings), scenario events, and physics steps in between: at most
`ramp_step_s` while a wheel speed is changing, `motion_step_s` (the collision
check interval) while the chair moves at constant speed, one step to the next
event when it stands still. In lock-step nothing reads the wall clock: the
same scenario and seed give the same bytes on the wire. With a RealtimeClock
each step first waits for the wall clock. `register(name)` makes the boards
reachable as `sim://cb405?emulator=NAME` / `sim://pic` (pyserial).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import serial

from firmware_protocol.registers import CB405_ADDRESS, PIC_ADDRESS
from sim_hw import registry
from sim_hw.cb405 import Cb405Firmware
from sim_hw.clock import LockstepClock, RealtimeClock
from sim_hw.events import BOARDS, EventSchedule, schedule_events
from sim_hw.line import Line, LineSettings
from sim_hw.mapfile import MapSpec
from sim_hw.pic import PicFirmware
from sim_hw.scenario import load_chair, load_scenario
from sim_hw.slave import ModbusSlave
from sim_hw.world import World

# The sim:// scheme: pyserial finds sim_hw/urlhandler/protocol_sim.py once this package is on its list.
if "sim_hw.urlhandler" not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append("sim_hw.urlhandler")

# One SRF08 ranging (firmware-interface.md, PIC behaviour).
SRF08_RANGING_S = 0.065

# The smallest clearance seen while moving is exact to within this (m, and a fraction of itself).
CLEARANCE_TOLERANCE_M = 0.02
CLEARANCE_TOLERANCE_FRACTION = 0.05

# A guard against a component that keeps asking to run at the same instant.
_MAX_EVENTS_AT_ONE_INSTANT = 10_000


class EmulatorError(RuntimeError):
    """The emulator cannot go on (time asked to run backwards, a component that never settles)."""


class Emulator:
    """World + CB405 + PIC + their lines + clock. Build from a scenario, or from parts for tests."""

    def __init__(
        self,
        world: World,
        *,
        cb405: Any | None = None,
        pic: Any | None = None,
        sensor_count: int | None = None,
        ranging_time_s: float = SRF08_RANGING_S,
        clock: LockstepClock | None = None,
        line_settings: LineSettings | None = None,
        events: Iterable[Any] = (),
        seed: int = 0,
        ramp_step_s: float = 0.02,
        motion_step_s: float = 0.05,
        record_wire: bool = False,
        track_clearance: bool = True,
    ) -> None:
        if not (ramp_step_s > 0.0 and motion_step_s > 0.0):
            raise ValueError("emulator: ramp_step_s and motion_step_s must be > 0")
        self._world = world
        self.clock = clock or LockstepClock()
        if cb405 is None:
            cb405 = Cb405Firmware(world)
        if pic is None:
            if sensor_count is None:
                raise ValueError("emulator: give sensor_count (or a PicFirmware)")
            pic = PicFirmware(world, sensor_count, ranging_time_s)
        self._cb405 = cb405
        self._pic = pic
        self._ramping = getattr(cb405, "ramping", None)  # whether its wheel outputs are changing
        self.boards: dict[str, Any] = {"cb405": cb405, "pic": pic}
        self.seed = seed
        self.ramp_step_s = float(ramp_step_s)
        self.motion_step_s = float(motion_step_s)
        # Every chunk put on either wire, (t_start, line, direction, bytes), when record_wire.
        self.wire_log: list[tuple[float, str, str, bytes]] | None = [] if record_wire else None
        settings = line_settings or LineSettings()
        self.lines: dict[str, Line] = {
            "cb405": Line(
                ModbusSlave(CB405_ADDRESS, cb405), settings, name="cb405",
                on_board_reset=cb405.reset, wire_log=self.wire_log,
            ),
            "pic": Line(
                ModbusSlave(PIC_ADDRESS, pic), settings, name="pic",
                on_board_reset=pic.reset, wire_log=self.wire_log,
            ),
        }
        self._line_list = list(self.lines.values())
        self.schedule = EventSchedule()
        schedule_events(events, self, seed, schedule=self.schedule)
        self._world_t = self.clock.now()
        self._speeds_may_change = True
        self._collision_at_s: float | None = None
        # The smallest footprint clearance seen while moving (see _after_motion for its cost and accuracy).
        self.track_clearance = track_clearance
        self.min_clearance_m = math.inf
        self._clearance_m = -math.inf  # at the last exact query (none yet)
        self._moved_m = 0.0  # footprint travel since then
        self._clearance_pose = tuple(world.pose)
        self._reach_m = float(getattr(getattr(world, "footprint", None), "reach", 2.0))
        self._names: list[str] = []
        self.scenario: Any = None
        self.time_limit_s = math.inf

    # ------------------------------------------------------------ construction
    @classmethod
    def from_scenario(
        cls,
        scenario_path: str | Path,
        chair_path: str | Path,
        *,
        realtime: bool = False,
        line_settings: LineSettings | None = None,
        record_wire: bool = False,
        **kwargs: Any,
    ) -> Emulator:
        """The emulator of a scenario file and a chair file: its world, events and seed."""
        chair = load_chair(chair_path)
        scenario = load_scenario(scenario_path, chair)
        world = World.from_scenario(scenario, chair)
        emulator = cls(
            world,
            sensor_count=len(chair.sensors),
            clock=RealtimeClock() if realtime else LockstepClock(),
            line_settings=line_settings,
            events=scenario.spec.events,
            seed=scenario.spec.seed,
            record_wire=record_wire,
            **kwargs,
        )
        emulator.scenario = scenario
        emulator.time_limit_s = float(scenario.spec.time_limit)
        return emulator

    @classmethod
    def empty_room(
        cls,
        chair_path: str | Path,
        *,
        realtime: bool = False,
        line_settings: LineSettings | None = None,
        **kwargs: Any,
    ) -> Emulator:
        """The chair at the origin in a world with nothing in it (for serving without a scenario)."""
        chair = load_chair(chair_path)
        world = World(MapSpec(name="empty"), chair)
        return cls(
            world,
            sensor_count=len(chair.sensors),
            clock=RealtimeClock() if realtime else LockstepClock(),
            line_settings=line_settings,
            **kwargs,
        )

    # ------------------------------------------------------------ the registry
    def register(self, name: str = registry.DEFAULT_NAME, *, replace: bool = False) -> Emulator:
        """Open to pyserial as sim://cb405?emulator=NAME (NAME "default" needs no query)."""
        registry.register(name, self, replace=replace)
        self._names.append(name)
        return self

    def close(self) -> None:
        """Leave the registry (ports already open raise on their next use)."""
        for name in self._names:
            registry.unregister(name, self)
        self._names.clear()

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return not self._names

    # ------------------------------------------------------------ time
    def now(self) -> float:
        return self.clock.now()

    def line(self, board: str) -> Line:
        try:
            return self.lines[board]
        except KeyError:
            raise ValueError(f"no board {board!r} (boards: {', '.join(BOARDS)})") from None

    # ------------------------------------------------------------ what outsiders see
    # Between the instants where something happens the world and the boards may lag behind the
    # clock (see advance_to); whoever looks at them from outside sees them caught up to now.
    @property
    def world(self) -> World:
        """The world, moved to now."""
        self._catch_up()
        return self._world

    @property
    def cb405(self) -> Any:
        """The CB405's firmware, advanced to now."""
        self._catch_up()
        return self._cb405

    @property
    def pic(self) -> Any:
        """The PIC's firmware, advanced to now."""
        self._catch_up()
        return self._pic

    def _catch_up(self) -> None:
        """Bring the world and the boards to the clock's now (nothing is due before it)."""
        now = self.clock.now()
        if self._world_t < now:
            self._move_world_to(now)
            self._cb405.advance(now)
            self._pic.advance(now)

    def next_event_time(self) -> float:
        """The next instant anything but a byte in flight changes state."""
        return min(
            self.lines["cb405"].next_board_event_time(),
            self.lines["pic"].next_board_event_time(),
            self._cb405.next_event_time(),
            self._pic.next_event_time(),
            self.schedule.next_time(),
        )

    def sync(self) -> float:
        """Real time: catch up with the wall clock. Lock-step: nothing. Returns now."""
        clock = self.clock
        if clock.realtime:
            wall = clock.wall_now()
            if wall > clock.now():
                self.advance_to(wall)
        return clock.now()

    def advance_to(self, t: float) -> None:
        """Run the world, the boards, the events and both lines up to `t`.

        An instant where nothing but bytes arrive (`t` itself, before any
        event) moves the clock and the lines only: the world and the boards
        are moved when something next happens, or when they are looked at
        (`world`, `cb405`, `pic`, `true_pose()`, ...), in the same steps as
        if they had been moved at once. A look is itself such an instant:
        the world's physics step ends there, so looking at other instants
        moves it in other steps (the same pose to a few ulps, not the bit).
        """
        if not math.isfinite(t):
            raise EmulatorError(f"emulator: cannot advance to {t!r}")
        clock = self.clock
        now = clock.now()
        if t < now:
            return
        cb405, pic, schedule = self._cb405, self._pic, self.schedule
        line_a, line_b = self._line_list
        realtime = clock.realtime
        repeats = 0
        # The next instant each part acts. The lines' and the schedule's change only when they run (or
        # bytes are written, between calls), so a round that runs neither keeps them.
        t_lines = min(line_a.next_board_event_time(), line_b.next_board_event_time(), schedule.next_time())
        while True:
            t_cb405 = cb405.next_event_time()
            t_other = t_lines if t_lines < t_cb405 else t_cb405
            t_pic = pic.next_event_time()
            t_event = t_pic if t_pic < t_other else t_other
            t_next = t_event if t_event < t else t
            if t_next < now:
                t_next = now
            repeats = repeats + 1 if t_next == now else 0
            if repeats > _MAX_EVENTS_AT_ONE_INSTANT:
                raise EmulatorError(f"emulator: components keep asking to run at t = {now!r} s")
            if realtime:
                clock.wait_until(t_next)
            if t_event > t_next:
                # nothing is due: only bytes move (they change nothing outside their line)
                clock.advance_to(t_next)
                line_a.advance(t_next)
                line_b.advance(t_next)
                return
            self._move_world_to(t_next)
            if t_pic < t_other and t_next < t:
                # Only a ranging ends here: the CB405 is already at t_next (the world's last step took it
                # there), no event is due, and the lines' bytes can wait for the next advance (their
                # arrival times are fixed; no frame ends before it).
                pic.advance(t_next)
                clock.advance_to(t_next)
                self._speeds_may_change = True
                now = t_next
                continue
            cb405.advance(t_next)
            pic.advance(t_next)
            clock.advance_to(t_next)
            if schedule.run_due(t_next):
                # an event changed the plant (joystick, estop, sensors): the boards see it at once
                cb405.advance(t_next)
                pic.advance(t_next)
            line_a.advance(t_next)
            line_b.advance(t_next)
            # whatever ran at this instant may have changed a setpoint, a mode or the joystick
            self._speeds_may_change = True
            now = t_next
            if t_next >= t:
                return
            t_lines = min(line_a.next_board_event_time(), line_b.next_board_event_time(), schedule.next_time())

    def _move_world_to(self, t: float) -> None:
        """Physics from the world's time to `t`, in steps short enough for ramps and collision checks.

        The board is advanced first over each step, so the world moves with the
        mean of the wheel speeds at both ends: exact for a linear ramp. Once
        the wheel speeds are known to hold until `t` (the last step did not
        change them, or the board says it is not ramping: nothing changes them
        before the next event, and `t` is at most that), the steps to `t` are
        the same `motion_step_s` steps at those speeds and the board is moved
        to `t` once, after them.
        """
        cb405, step, after_motion, ramping = self._cb405, self._world.step, self._after_motion, self._ramping
        world_t = self._world_t
        while world_t < t:
            before = tuple(cb405.wheel_output())
            moving = before != (0.0, 0.0)
            if self._speeds_may_change and (ramping is None or ramping()):
                t_step = min(t, world_t + self.ramp_step_s)
                cb405.advance(t_step)
                after = tuple(cb405.wheel_output())
                motion = step(t_step - world_t, ((before[0] + after[0]) / 2.0, (before[1] + after[1]) / 2.0))
                world_t = self._world_t = t_step
                self._speeds_may_change = after != before
                if moving or after != (0.0, 0.0):
                    after_motion(t_step, motion)
                continue
            # The speeds hold until t: (x + x) / 2 is x, so `before` is the mean over each step.
            if moving:
                step_s = self.motion_step_s
                while world_t < t:
                    t_step = min(t, world_t + step_s)
                    motion = step(t_step - world_t, before)
                    world_t = self._world_t = t_step
                    after_motion(t_step, motion)
            else:
                step(t - world_t, before)
                world_t = self._world_t = t
            cb405.advance(t)
            self._speeds_may_change = tuple(cb405.wheel_output()) != before

    def _after_motion(self, t: float, motion: tuple[Any, Any, float] | None) -> None:
        """After a physics step (`motion`: what World.step returned): latch the first collision's time, and
        keep the smallest clearance seen, to within its tolerance."""
        world = self._world
        if self._collision_at_s is None and world.collided is not None:
            self._collision_at_s = t
        if not self.track_clearance:
            return
        # The clearance shrinks at most by how far the footprint moved since the last exact query, so
        # query again only when that bound says a new minimum (within tolerance) is possible.
        last = self._clearance_pose
        if motion is not None and motion[0] is last:
            self._moved_m += motion[2]  # the world's step worked it out (the same expression)
            self._clearance_pose = motion[1]
        else:
            pose = world.pose  # moved by something other than this step (a re-pose), or the first call
            if pose is not last:
                self._moved_m += math.hypot(pose[0] - last[0], pose[1] - last[1]) + self._reach_m * abs(
                    math.remainder(pose[2] - last[2], math.tau)
                )
                self._clearance_pose = pose
        tolerance_m = CLEARANCE_TOLERANCE_M + CLEARANCE_TOLERANCE_FRACTION * self.min_clearance_m
        if self._clearance_m - self._moved_m >= self.min_clearance_m - tolerance_m:
            return
        self._clearance_m = float(world.min_clearance())
        self._moved_m = 0.0
        self.min_clearance_m = min(self.min_clearance_m, self._clearance_m)

    @property
    def collision_at_s(self) -> float | None:
        """When the chair first touched something (the end of the physics step that found it), or None."""
        self._catch_up()
        return self._collision_at_s

    @property
    def collided(self) -> bool:
        """Whether the chair has touched anything so far (latched)."""
        return self.world.collided is not None  # caught up: a touch since the last event counts

    # ------------------------------------------------------------ what events do
    def reset_board(self, board: str, t: float) -> None:
        """Power-cycle one board: its firmware resets, its line forgets what was in flight."""
        self._catch_up()
        self.line(board).reset_board(t)

    def set_joystick(self, x: float, y: float) -> None:
        self.world.set_joystick(x, y)

    def set_estop(self, pressed: bool) -> None:
        self.world.set_estop(pressed)

    def set_sensor_stuck(self, sensor: int, stuck: bool) -> None:
        self.world.set_sensor_stuck(sensor, stuck)

    def set_sensor_dead(self, sensor: int, dead: bool) -> None:
        self.world.set_sensor_dead(sensor, dead)

    # ------------------------------------------------------------ the master's ports
    def port_write(self, board: str, data: bytes) -> int:
        """The master writes to `board`'s port now; SerialException while unplugged."""
        line = self.lines.get(board) or self.line(board)
        t = self.sync()
        if line.faults and line.unplugged(t):
            raise serial.SerialException(f"sim://{board}: unplugged")
        return line.master_write(bytes(data), t)

    def port_read(self, board: str, size: int, timeout_s: float | None) -> bytes:
        """Up to `size` bytes from `board`'s line, advancing time until they are there or `timeout_s` passed.

        Lock-step: time jumps; with no timeout the read ends when nothing more
        is on its way (so a lock-step read never hangs). Real time: waits.
        """
        line = self.lines.get(board) or self.line(board)
        now = self.sync()
        deadline = math.inf if timeout_s is None else now + max(0.0, timeout_s)
        stalls = 0  # rounds in a row that did not move time
        while True:  # each instant the read reaches: unplugged raises, enough bytes end it
            if line.faults and line.unplugged(now):
                raise serial.SerialException(f"sim://{board}: unplugged")
            if line.in_waiting >= size:
                break
            target = line.arrival_time_of(size - line.in_waiting)
            if math.isinf(target):
                if line.next_event_time() == math.inf and math.isinf(deadline):
                    break  # nothing in flight and nothing to wait for
                target = self.next_event_time()
            target = min(target, deadline)
            if target <= now:
                if now >= deadline:
                    break  # the timeout has passed
                # Something is due at this very instant (a scenario event at t = 0, a board timer):
                # run it, then look again; what it does may put bytes on the way.
                stalls += 1
                if stalls > _MAX_EVENTS_AT_ONE_INSTANT:
                    raise EmulatorError(f"emulator: a read of sim://{board} cannot move time past t = {now!r} s")
                target = now
            else:
                stalls = 0
            self.advance_to(target)
            now = self.clock.now()
        return line.master_read(size)

    def port_in_waiting(self, board: str) -> int:
        line = self.lines.get(board) or self.line(board)
        t = self.sync()
        if line.faults and line.unplugged(t):
            raise serial.SerialException(f"sim://{board}: unplugged")
        return line.in_waiting

    # ------------------------------------------------------------ truth
    def min_clearance(self) -> float:
        """Smallest footprint clearance so far (m): exact now, and along the way to within
        CLEARANCE_TOLERANCE_M + CLEARANCE_TOLERANCE_FRACTION of itself (0 once it touched)."""
        world = self.world  # caught up first: that may lower min_clearance_m
        return min(self.min_clearance_m, float(world.min_clearance()))

    def true_pose(self) -> tuple[float, float, float]:
        """The chair's true pose (x, y, theta), for telemetry's `truth` and the evaluation."""
        pose = self.world.pose
        return (float(pose[0]), float(pose[1]), float(pose[2]))

    def daemon_clock(self) -> EmulatorClock:
        """A clock for the daemon (now / sleep_until) that is this emulator's time."""
        return EmulatorClock(self)


class EmulatorClock:
    """The daemon's Clock under emulation: now() is the emulator's time; sleep_until(t) runs the world to t."""

    def __init__(self, emulator: Emulator) -> None:
        self.emulator = emulator

    def now(self) -> float:
        clock = self.emulator.clock
        return self.emulator.sync() if clock.realtime else clock.now()  # sync() is now() in lock-step

    def sleep_until(self, t: float) -> None:
        emulator = self.emulator
        if t > emulator.clock.now():
            emulator.advance_to(t)
