"""The daemon: start checks, the control cycle (poll, localise, decide, govern, command, record), stop.

One `Daemon` owns both board links and runs every cycle on the injected
clock. Control requests (from the socket's thread, or from the emulate wiring
in this thread) go through `handle(request)`: `status` is answered from a
snapshot at once; the others are queued and executed by the cycle thread
between two steps of its work, waking its sleep, so a `stop` acts at once.

Default to stop: every state but seek and avoid commands zero; any exception
inside a cycle sends a zero command (if the CB405 still answers) and faults;
a board that stops answering gets the zero command from the board's own
watchdog (it is in AUTO only while driving, WATCHDOG_MS <= 1.5 periods).

Beyond the paper's reactive loop (docs/navigation.md section 11, docs/safety.md):
with `[route] enabled` the seeker steers along a route on the map round the
remembered echoes (wheelchaird/route.py); with `[route] escape` a parked chair
tries governor-checked slow motions (wheelchaird/escape.py).
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import structlog

from firmware_protocol.registers import (
    SENSOR_MISSING,
    Cb405Inputs,
    Cb405Status,
    Mode,
    PicInputs,
    range_m,
)
from wheelchaird.boards import BoardIdentity, Cb405Client, PicClient
from wheelchaird.chairconfig import load_chair
from wheelchaird.clock import Clock
from wheelchaird.config import DaemonConfig
from wheelchaird.controllers import AvoidController, SeekController, goal_polar
from wheelchaird.control import MAX_SD_XY_M
from wheelchaird.cycle import CycleTimer, wait_until
from wheelchaird.errors import ConfigError
from wheelchaird.escape import Escape
from wheelchaird.gather import GatherTurn
from wheelchaird.governor import (
    EchoMemory,
    Footprint,
    Governor,
    GovernorSettings,
    SonarMount,
)
from wheelchaird.link import BoardLink, LinkError, transact_all
from wheelchaird.localisation import Estimator, make_estimator
from wheelchaird.localisation.calibration import save_calibration
from wheelchaird.localisation.odometry import Odometry
from wheelchaird.mapfile import load_map
from wheelchaird.mapwalls import MapWalls, within
from wheelchaird.modes import (
    DRIVING,
    FaultMonitor,
    FaultSettings,
    ModeMachine,
    Observation,
)
from wheelchaird.record import CycleRecord
from wheelchaird.route import RouteFollower, RoutePlanner
from wheelchaird.scene import describe, echo_points, map_picture
from wheelchaird.sonar_age import fired_from, to_present
from wheelchaird.stages import (
    Decided,
    Governed,
    Localised,
    Perceived,
    Planned,
    Polled,
    Sensed,
    StageTimer,
)
from wheelchaird.switch import HysteresisSwitch

log = structlog.get_logger(module="wheelchaird.daemon")

Pose = tuple[float, float, float]
TruthSource = Callable[[], Pose]
# How long a control request waits for the cycle thread before it is answered "busy".
REQUEST_TIMEOUT_S = 5.0
# Longest gap between two encoder readings whose travel odometry still takes (s).
MAX_ODOMETRY_GAP_S = 600.0
# An echo within this of the range the map predicts for its sensor is the map's wall (m),
# while the estimate is sure (localisation.base.SURE_SD_M).
MAP_EXPLAINS_M = 0.10
# Spacing of the map's wall points the governor checks (m): below the lateral margin.
WALL_SAMPLE_M = 0.02
# How much longer systemd waits for READY while the particle filter's map table is built (us).
START_EXTENSION_US = 120_000_000
# Cycles between two writes of the learnt odometry calibration to the state directory.
CALIBRATION_SAVE_CYCLES = 60
# The fault of a chair whose estimate the map keeps contradicting (Localiser.suspect).
LOST_FAULT = "localisation lost: most sonar readings disagree with the map at the estimate"
# Walls this near the chair may explain an echo the memory would keep (the sensors sit
# up to 0.8 m ahead of the axle, and the memory keeps echoes up to 1.5 m).
EXPLAIN_RADIUS_M = 2.5
# ... and those this near are what the governor checks the swept footprint against (m).
GOVERNOR_WALLS_M = 2.0
# The CB405 STATUS bits the cycle reads, as plain ints (a bit test on the IntFlag costs 0.6 us).
_MANUAL_ACTIVE = int(Cb405Status.MANUAL_ACTIVE)
_JOYSTICK_DEFLECTED = int(Cb405Status.JOYSTICK_DEFLECTED)
_ESTOP = int(Cb405Status.ESTOP)
_BATTERY_LOW = int(Cb405Status.BATTERY_LOW)


class StartError(RuntimeError):
    """The start checks failed (a port does not open, a board is not the one expected)."""


def _default_cpu_clock() -> Callable[[], float]:
    """A real-time stopwatch for compute_ms, from wheelchaird.clock (the only module that reads time.*).

    Not the daemon's clock: under lock-step emulation that one is virtual and
    stands still while the cycle computes.
    """
    from wheelchaird import clock as clock_module

    perf = getattr(clock_module, "perf_counter", None)
    if callable(perf):
        return perf
    return clock_module.MonotonicClock().now


@dataclass
class Request:
    """A control request queued for the cycle thread, and where its reply goes."""

    cmd: str
    args: dict[str, Any]
    reply: dict[str, Any] | None = None
    done: threading.Event = field(default_factory=threading.Event)


class Daemon:
    """The chair's controller. `start()`, then `run()` (or `run_cycle()` per step), then `shutdown()`."""

    def __init__(
        self,
        config: DaemonConfig,
        clock: Clock,
        *,
        cpu_clock: Callable[[], float] | None = None,
        truth: TruthSource | None = None,
        telemetry: Any = None,
        notifier: Any = None,
        on_cycle: Callable[[CycleRecord], None] | None = None,
    ) -> None:
        # Everything read from files happens here, before a port is opened.
        self.config = config
        self.clock = clock
        self.cpu_clock = cpu_clock or _default_cpu_clock()
        self.truth = truth
        self.telemetry = telemetry
        self.notifier = notifier
        self.on_cycle = on_cycle
        self.chair = load_chair(config.chair)
        self.building = load_map(config.map)
        self.avoid = AvoidController.from_config(config.fuzzy.avoid)
        self.seek = SeekController.from_config(config.fuzzy.seek, config.fuzzy.goal_tolerance_m)
        self.period_s = config.cycle.period_s
        names = [s.name for s in self.chair.sensors]
        try:
            self.avoid_sensors = [names.index(n) for n in ("left", "front", "right")]
        except ValueError as exc:
            raise ConfigError(f"{config.chair}: sensors: need sensors named left, front and right ({exc})") from exc
        fp = self.chair.footprint
        limits = self.chair.limits
        g = config.governor
        self.max_accel_m_s2 = g.max_accel_m_s2 or limits.accel_limit_m_s2
        self.governor = Governor(
            GovernorSettings(
                max_wheel_speed_m_s=g.max_wheel_speed_m_s or limits.max_wheel_speed_m_s,
                max_accel_m_s2=self.max_accel_m_s2,
                stop_distance_m=g.stop_distance_m,
                lateral_margin_m=g.lateral_margin_m,
                period_s=self.period_s,
            ),
            Footprint(fp.length, fp.width, fp.axle_to_back),
            self.chair.drive.track_m,
            [SonarMount(s.x, s.y, s.theta, s.half_angle) for s in self.chair.sensors],
        )
        self.memory = EchoMemory(self.governor.sonars)
        self.walls = MapWalls(self.building.segments(), WALL_SAMPLE_M)
        self.router: RouteFollower | None = None
        self.escape = Escape(self.governor, enabled=config.route.escape)
        self._was_suspect = False
        self._sure_now = False
        # the planner also answers whether a goal can be reached at all (goto), route on or off
        polygons = [np.asarray(p.points, dtype=float) for p in self.building.polygons]
        self.planner = RoutePlanner(self.building.segments(), polygons, config.route,
                                    footprint=Footprint(fp.length, fp.width, fp.axle_to_back))
        if config.route.enabled:
            self.router = RouteFollower(self.planner, config.fuzzy.goal_tolerance_m + 0.05)
        self.modes = ModeMachine(HysteresisSwitch(config.switch.low_m, config.switch.high_m))
        f = config.faults
        self.monitor = FaultMonitor(
            FaultSettings(f.max_consecutive_failures, f.sonar_max_age_s, f.sweep_stall_cycles),
            sensor_count=len(self.chair.sensors),
        )
        # A CB405 that was silent for a while but not reset still counted the wheels:
        # keep that travel (a reset shows as TICK_MS going back, a delta of ~2^32 ms).
        self.odometry = Odometry(self.chair.counts_per_m, self.chair.drive.track_m, max_dt_s=MAX_ODOMETRY_GAP_S)
        if notifier is not None and config.localisation.method == "pf":
            # the first start on a map builds the filter's table (seconds; more on a slow computer):
            # systemd's start timeout must not run out meanwhile
            notifier.notify(EXTEND_TIMEOUT_USEC=START_EXTENSION_US, STATUS="preparing the map for localisation")
        self.localiser: Estimator = make_estimator(config, self.chair, self.building)
        # what a screen draws once (the control socket's `map`), and who gets each status frame
        self.picture = map_picture(self.building, self.chair)
        self.on_publish: Callable[[dict[str, Any]], None] | None = None
        self._route_drawn: tuple[Any, list[list[float]]] = (None, [])
        self.gather = GatherTurn(self.governor, self.chair.drive.track_m, enabled=config.localisation.gather_turn)
        self._calib_saved: tuple[float, ...] | None = None
        self._calib_due = CALIBRATION_SAVE_CYCLES
        self.pose_known = False
        self.odom_pose: np.ndarray | None = None
        self.cb405: Cb405Client | None = None
        self.pic: PicClient | None = None
        self.identities: dict[str, BoardIdentity] = {}
        self.timer: CycleTimer | None = None
        self.seq = 0
        self.last_cb405: Cb405Inputs | None = None
        self.last_pic: PicInputs | None = None
        self.last_ranges: list[float | None] = [None] * len(self.chair.sensors)
        self.last_wheel = [0.0, 0.0]
        self.last_cmd = (0.0, 0.0)
        self.last_record: CycleRecord | None = None
        self.commands_sent = 0
        self._requests: queue.Queue[Request] = queue.Queue()
        self._wake = threading.Event()
        self._stop_requested = threading.Event()
        self._lock = threading.Lock()
        self._snapshot: dict[str, Any] = {"mode": "idle"}
        self._cycle_thread: int | None = None
        # Held while anything talks to the boards: start, a cycle, a request, shutdown.
        self._busy = threading.RLock()
        self._loop_running = False
        self._needs_recheck: set[str] = set()
        self._last_tick: dict[str, int] = {}
        self.shutdown_done = False

    # ------------------------------------------------------------------ start
    def _link(self, name: str) -> BoardLink:
        b = getattr(self.config.boards, name)
        return BoardLink(
            b.port, baudrate=b.baudrate, parity=b.parity, clock=self.clock,
            timeout_s=b.timeout_s, retries=b.retries, name=name,
            # the link calls itself lost when the daemon faults the board, not a transaction later
            lost_after=self.config.faults.max_consecutive_failures,
        )

    def start(self) -> None:
        """Open both ports, check the boards, put the CB405 in STOP with zero setpoints, configure it."""
        with self._busy:
            self._start()

    def _start(self) -> None:
        try:
            self.cb405 = Cb405Client(self._link("cb405"))
            self.pic = PicClient(self._link("pic"))
            for name, client in (("cb405", self.cb405), ("pic", self.pic)):
                self.identities[name] = client.identify()
                log.info("board_identified", board=name, board_id=hex(self.identities[name].board_id),
                         fw_version=self.identities[name].version)
            self._board_stop()
            self._configure_cb405()
            self._configure_pic()
        except LinkError as exc:
            self.close_ports()
            board = getattr(exc, "board", None) or (exc.args[0] if exc.args else "?")
            port = getattr(self.config.boards, str(board)).port if board in ("cb405", "pic") else "?"
            raise StartError(f"{exc} (board {board} on port {port}: is it the right port, powered, plugged in?)") from exc
        self._await_first_sweep()
        inputs = self.cb405.read_inputs()
        self.last_cb405 = inputs
        start_pose = self.config.start.pose
        if start_pose is not None:
            self.set_pose(start_pose.x, start_pose.y, start_pose.theta)
        else:
            self.odometry.reset((0.0, 0.0, 0.0), inputs.enc_left, inputs.enc_right, inputs.tick_ms)
        self.timer = CycleTimer(self.clock.now(), self.period_s)
        self._publish(None)
        log.info("ready", period_s=self.period_s, watchdog_ms=self.config.boards.cb405.watchdog_ms)
        if self.notifier is not None:
            self.notifier.ready("boards checked, MODE=STOP")

    def _await_first_sweep(self, limit_s: float = 2.0) -> None:
        """After a reset the PIC reads 0xFFFF until each sensor has fired once: wait for a sweep.

        If none comes within `limit_s`, start anyway: the first cycle's fault
        monitor reports the sensors, so a dead ranger is a fault, not a hang.
        """
        assert self.pic is not None
        n = len(self.chair.sensors)
        deadline = self.clock.now() + limit_s
        while True:
            try:
                inputs = self.pic.read_inputs()
                if inputs.sweep_seq != 0 and all(r != 0xFFFF for r in inputs.ranges_mm[:n]):
                    return
            except LinkError as exc:
                log.warning("pic_first_sweep", error=str(exc))
            now = self.clock.now()
            if now >= deadline:
                log.warning("pic_no_sweep", waited_s=limit_s)
                return
            self.clock.sleep_until(min(deadline, now + 0.1))

    def _configure_cb405(self) -> None:
        assert self.cb405 is not None
        b = self.config.boards.cb405
        self.cb405.configure(b.watchdog_ms, round(self.max_accel_m_s2 * 1000.0), b.joy_deadband_permille)

    def _configure_pic(self) -> None:
        assert self.pic is not None
        max_range_mm = round(max(s.max_range for s in self.chair.sensors) * 1000.0)
        mask = (1 << len(self.chair.sensors)) - 1
        self.pic.configure(mask, min(max(max_range_mm, 430), 11000))

    def _board_stop(self) -> None:
        """Zero setpoints, then MODE = STOP (both tried; errors logged, not raised)."""
        if self.cb405 is None:
            return
        try:
            self._send_command(0.0, 0.0)
        except LinkError as exc:
            log.warning("stop_command_failed", error=str(exc))
        try:
            self.cb405.set_mode(Mode.STOP)
        except LinkError as exc:
            log.warning("stop_mode_failed", error=str(exc))

    def _send_command(self, left_m_s: float, right_m_s: float) -> None:
        assert self.cb405 is not None
        self.seq = (self.seq + 1) & 0xFFFF
        self.cb405.send_command(left_m_s, right_m_s, self.seq)
        self.last_cmd = (left_m_s, right_m_s)
        self.commands_sent += 1

    # ------------------------------------------------------------------ requests
    def handle(self, request: Any) -> dict[str, Any]:
        """The control socket's handler (thread-safe): a request model; a refusal raises Refused."""
        from wheelchaird.control import Refused

        args = {k: v for k, v in request.model_dump().items() if k != "cmd"}
        reply = self.submit(str(request.cmd), **args)
        if not reply.get("ok", False):
            raise Refused(str(reply.get("error", "refused")))
        return reply

    def submit(self, cmd: str, **args: Any) -> dict[str, Any]:
        """Run a control request on the cycle thread (at once if called from it); returns the reply."""
        if cmd == "status":
            return self.status()
        if cmd == "map":
            return {"ok": True, **self.picture}
        item = Request(cmd, args)
        me = threading.get_ident()
        if not self._loop_running or me == self._cycle_thread:
            # nobody cycles (a test or the emulate wiring steps the daemon itself): run it
            # here, serialised with start, the cycles and shutdown by the links' lock
            with self._busy:
                self._execute(item)
        else:
            self._requests.put(item)
            self._wake.set()
            if not item.done.wait(REQUEST_TIMEOUT_S):
                return _refuse("the daemon is busy: request not executed")
        assert item.reply is not None
        return item.reply

    def _drain_requests(self) -> None:
        if self._requests.empty():  # the usual cycle: nothing asked (one put later is taken next time)
            return
        with self._busy:
            self._drain()

    def _drain(self) -> None:
        while True:
            try:
                item = self._requests.get_nowait()
            except queue.Empty:
                return
            self._execute(item)

    def _execute(self, item: Request) -> None:
        try:
            reply = self._dispatch(item.cmd, item.args)
        except Exception as exc:  # a request must never kill the cycle
            log.exception("control_handler_error", cmd=item.cmd)
            reply = _refuse(f"{type(exc).__name__}: {exc}")
        item.reply = reply
        try:
            # the status a client asks for right after this reply must already show its effect
            self._publish(self.last_record)
        finally:
            item.done.set()

    def _dispatch(self, cmd: str, args: dict[str, Any]) -> dict[str, Any]:
        if cmd == "pose":
            return self.set_pose(float(args["x"]), float(args["y"]), float(args["theta"]),
                                 sd_xy_m=args.get("sd_xy"), sd_theta_rad=args.get("sd_theta"))
        if cmd == "goto":
            return self.goto(float(args["x"]), float(args["y"]))
        if cmd == "stop":
            return self.stop()
        if cmd == "manual":
            return self.manual()
        if cmd == "resume":
            return self.resume()
        return _refuse(f"unknown cmd {cmd!r}")

    def set_pose(self, x: float, y: float, theta: float, *, sd_xy_m: float | None = None,
                 sd_theta_rad: float | None = None) -> dict[str, Any]:
        """Where the chair stands now, and how unsure that is (SDs; None: the configured P0):
        the estimator and the odometry restart from it."""
        if not all(math.isfinite(v) for v in (x, y, theta)):
            return _refuse("pose must be finite")
        for name, sd, most in (("sd_xy", sd_xy_m, MAX_SD_XY_M), ("sd_theta", sd_theta_rad, math.pi)):
            if sd is not None and not (math.isfinite(sd) and 0.0 < sd <= most):
                return _refuse(f"{name} must be a finite number > 0 and at most {most:g}")
        if not self.building.contains_free(x, y, 0.0):
            return _refuse(f"pose ({x:.2f}, {y:.2f}) is outside the map or inside a known obstacle")
        if self.last_cb405 is None:
            return _refuse("the CB405 has not been read yet")
        c = self.last_cb405
        self.odometry.reset((x, y, theta), c.enc_left, c.enc_right, c.tick_ms)
        self.odom_pose = np.array([x, y, theta])
        self.localiser.reset((x, y, theta), sd_xy_m, sd_theta_rad)
        self.memory.reset()  # its frame is the odometry's, which just jumped
        if self.router is not None:
            self.router.reset()
        self._new_episode()
        self.pose_known = True
        log.info("pose_set", x=x, y=y, theta=theta, sd_xy_m=sd_xy_m, sd_theta_rad=sd_theta_rad)
        return {"ok": True, "pose": [x, y, theta]}

    def goto(self, x: float, y: float) -> dict[str, Any]:
        """Drive to (x, y): refused outside the map, inside an obstacle, or without a pose."""
        clearance = self.chair.footprint.width / 2.0
        if not self.building.contains_free(x, y, clearance):
            log.info("goal_refused", x=x, y=y, reason="not free")
            return _refuse(
                f"goal ({x:.2f}, {y:.2f}) is outside the map or within {clearance:.2f} m of a wall or obstacle"
            )
        if not self.pose_known:
            return _refuse("no pose yet: send `pose X Y THETA` first")
        here = self.localiser.pose
        if not self.planner.reachable((float(here[0]), float(here[1])), (x, y)):
            log.info("goal_refused", x=x, y=y, reason="no route")
            return _refuse(f"no route: the map has no way from ({here[0]:.2f}, {here[1]:.2f}) to ({x:.2f}, {y:.2f})")
        was_driving = self.modes.driving
        ok, why = self.modes.request_goto(x, y)
        if not ok:
            return _refuse(why)
        log.info("goal_set", x=x, y=y)
        if not was_driving:
            self._enter_driving()
        return {"ok": True, "mode": self.modes.mode, "goal": [x, y]}

    def stop(self, reason: str = "user stop") -> dict[str, Any]:
        """Stop at once: zero command and MODE = STOP (refused only while the joystick drives)."""
        ok, why = self.modes.request_stop(reason)
        if not ok:
            return _refuse(why)
        self._leave_driving()
        return {"ok": True, "mode": self.modes.mode, "t": self.clock.now()}

    def manual(self) -> dict[str, Any]:
        """Hand the chair to the joystick: MODE = MANUAL."""
        ok, why = self.modes.request_manual()
        if not ok:
            return _refuse(why)
        self.governor.reset()
        if self.cb405 is not None:
            try:
                self._send_command(0.0, 0.0)
                self.cb405.set_mode(Mode.MANUAL)
            except LinkError as exc:
                log.warning("manual_mode_failed", error=str(exc))
        return {"ok": True, "mode": self.modes.mode}

    def resume(self) -> dict[str, Any]:
        """Back to automatic after manual, stopped or fault: guarded by fresh board data."""
        obs = self._fresh_observation()
        ok, why = self.modes.request_resume(obs)
        if not ok:
            return _refuse(why)
        if self.modes.driving:
            if not self._enter_driving():
                return _refuse(f"resume: {self.modes.reason}")
        else:
            self._leave_driving()
        log.info("resumed", mode=self.modes.mode)
        return {"ok": True, "mode": self.modes.mode}

    def _fresh_observation(self) -> Observation:
        """Read both boards now and judge them as a cycle would (without counting a cycle)."""
        cb_in, pic_in = self._poll()
        faults, _ = self.monitor.check(cb_in, pic_in, driving=False, count_sweep=False)
        status = cb_in.status if cb_in is not None else Cb405Status(0)
        if not self.pose_known:
            faults.append("no pose")
        elif self.localiser.suspect:
            faults.append(LOST_FAULT + " (tell the chair where it stands: pose X Y THETA)")
        return Observation(
            cb405_read=cb_in is not None,
            manual_active=bool(status & Cb405Status.MANUAL_ACTIVE),
            joystick_deflected=bool(status & Cb405Status.JOYSTICK_DEFLECTED),
            estop=bool(status & Cb405Status.ESTOP),
            faults=faults,
        )

    def _enter_driving(self) -> bool:
        """MODE = AUTO (re-arms a tripped watchdog); the wheels start from rest."""
        assert self.cb405 is not None
        self.governor.reset(*self.last_wheel)
        try:
            self._configure_cb405()  # whatever happened to the board since (a reset), drive with our limits
            self.cb405.set_mode(Mode.AUTO)
        except LinkError as exc:
            self.modes.fail(f"cannot set MODE = AUTO: {exc}")
            self._leave_driving()
            return False
        return True

    def _leave_driving(self) -> None:
        self.governor.reset()
        self._new_episode()  # a resume starts a new episode: no turn carried over from before the stop
        self._board_stop()

    def _new_episode(self) -> None:
        """Forget the gather turn's and the escape's episode (their counts, side and last move): after a
        re-pose, a stop or a fault they belong to a chair that is no longer there."""
        self.gather.reset()
        self.escape.reset()

    # ------------------------------------------------------------------ the cycle
    def _poll(self) -> tuple[Cb405Inputs | None, PicInputs | None]:
        assert self.cb405 is not None and self.pic is not None
        pairs = []
        clients = []
        for name, client in (("cb405", self.cb405), ("pic", self.pic)):
            if client.link.is_open and name not in self._needs_recheck:
                pairs.append((client.link, client.inputs_request()))
                clients.append((name, client))
        results = transact_all(pairs) if pairs else []
        out: dict[str, Any] = {"cb405": None, "pic": None}
        for (name, client), result in zip(clients, results):
            if isinstance(result, LinkError):
                continue
            try:
                out[name] = client.decode_inputs(result)
            except Exception as exc:  # a reply that decodes to nonsense is a failed transaction
                log.warning("bad_inputs", board=name, error=str(exc))
        return out["cb405"], out["pic"]

    def _recover(self) -> None:
        """Re-open and re-check a board that failed N in a row or was lost (one try a cycle)."""
        for name, client in (("cb405", self.cb405), ("pic", self.pic)):
            assert client is not None
            if not (self.monitor.failed_out(name) or not client.link.is_open or name in self._needs_recheck):
                continue
            try:
                client.link.reopen()
                identity = client.identify()
            except LinkError as exc:
                self._needs_recheck.add(name)
                log.debug("board_still_lost", board=name, error=str(exc))
                continue
            self.identities[name] = identity
            try:
                if name == "cb405":
                    # as at start: zero setpoints, MODE = STOP, then the limits
                    self._send_command(0.0, 0.0)
                    self.cb405.set_mode(Mode.STOP)  # type: ignore[union-attr]
                    self._configure_cb405()
                else:
                    self._configure_pic()
                    self.monitor.reset_sonar()
            except LinkError as exc:
                self._needs_recheck.add(name)
                log.debug("board_reconfigure_failed", board=name, error=str(exc))
                continue
            self._needs_recheck.discard(name)
            self.monitor.failures[name] = 0
            log.info("board_recovered", board=name)

    def _check_reset(self, board: str, tick_ms: int) -> None:
        """A board whose TICK_MS went back was reset: its holding registers are the reset values."""
        last = self._last_tick.get(board)
        self._last_tick[board] = tick_ms
        if last is None or tick_ms >= last or last - tick_ms > 0x80000000:  # forward, or a wrap of the u32
            return
        log.warning("board_reset_seen", board=board, tick_ms=tick_ms, before_ms=last)
        try:
            if board == "cb405":
                if not self.modes.driving:
                    self._board_stop()
                self._configure_cb405()
            else:
                self._configure_pic()
                self.monitor.reset_sonar()
        except LinkError as exc:
            self._needs_recheck.add(board)
            log.warning("board_reconfigure_failed", board=board, error=str(exc))

    def run_cycle(self) -> CycleRecord:
        """One control period's work (without the wait). Never raises for a fault: it records it."""
        with self._busy:
            return self._run_cycle()

    def _run_cycle(self) -> CycleRecord:
        assert self.timer is not None and self.cb405 is not None
        k = self.timer.k
        t_start = self.clock.now()
        self._drain_requests()
        try:
            record = self._cycle(k, t_start)
        except Exception as exc:  # never a dead loop: zero, fault, carry on
            log.exception("cycle_error", k=k)
            self.modes.fail(f"cycle raised {type(exc).__name__}: {exc}")
            self.governor.reset()
            self._new_episode()
            try:
                self._board_stop()  # zero, then MODE = STOP: the board as in every other non-driving mode
            except Exception:  # the link's own errors are logged inside; anything else must not stop the loop
                log.exception("stop_after_cycle_error_failed", k=k)
            record = self._record(k, t_start, None, None, 0.0)
        self._publish(record)
        if self.telemetry is not None:
            try:
                self.telemetry.cycle(record.telemetry())
            except (OSError, ValueError, RuntimeError) as exc:  # a full disk must not stop the chair's safety
                log.error("telemetry_failed", error=str(exc))
                self.telemetry = None
        if self.on_cycle is not None:
            self.on_cycle(record)
        return record

    def _cycle(self, k: int, t_start: float) -> CycleRecord:
        """One period as its stages (wheelchaird/stages.py), each timed into `stage_ms`."""
        st = StageTimer(self.cpu_clock)
        polled = st.run("poll", self._stage_poll)
        sensed = st.run("sense", self._stage_sense, polled)
        loc = st.run("localise", self._stage_localise, polled, sensed)
        seen = st.run("perceive", self._stage_perceive, polled, sensed, loc)
        plan = st.run("plan", self._stage_plan, loc, seen)
        decided = st.run("decide", self._stage_decide, polled, sensed, loc, seen, plan)
        wish = st.run("control", self._stage_control, decided, plan, seen)
        governed = st.run("govern", self._stage_govern, decided, wish, sensed, loc, seen, plan)
        sent = st.run("actuate", self._stage_actuate, polled, decided, governed)
        latency_ms = (self.clock.now() - t_start) * 1000.0 if sent is not None else None
        if latency_ms is not None:  # the next command's ramp starts about as late after its poll
            self.governor.command_delay_s = latency_ms / 1000.0
        rec = st.run("record", self._stage_record, k, t_start, loc, st.compute_ms, sent, latency_ms, governed)
        rec.stage_ms = dict(st.ms)
        if self.notifier is not None and not sensed.faults and not loc.faults and not sensed.degraded \
                and governed.decision.mode != "fault":
            self.notifier.watchdog()
        return rec

    def _stage_poll(self) -> Polled:
        """Re-open a lost board, then read both boards' input blocks together."""
        self._recover()
        cb_in, pic_in = self._poll()
        return Polled(cb_in, pic_in)

    def _stage_sense(self, polled: Polled) -> Sensed:
        """Judge the boards, take the wheel step, and the ranges as read and as of now."""
        cb_in, pic_in = polled.cb405, polled.pic
        self.monitor.link_result("cb405", cb_in is not None)
        self.monitor.link_result("pic", pic_in is not None)
        if cb_in is not None:
            self._check_reset("cb405", cb_in.tick_ms)
            self.last_cb405 = cb_in
        if pic_in is not None:
            self._check_reset("pic", pic_in.tick_ms)
        ranges = self.last_ranges
        if pic_in is not None:
            self.last_pic = pic_in
            ranges = []
            for raw in pic_in.ranges_mm[: len(self.chair.sensors)]:
                value = range_m(raw)
                ranges.append(None if value is SENSOR_MISSING else value)  # type: ignore[arg-type]
            self.last_ranges = ranges
        faults, degraded = self.monitor.check(cb_in, pic_in, driving=self.modes.driving)
        if cb_in is not None and self.modes.driving and cb_in.mode_active != Mode.AUTO and not (
            int(cb_in.status) & _MANUAL_ACTIVE
        ):
            faults.append(f"cb405 left AUTO by itself (MODE_ACTIVE {cb_in.mode_active.name})")
        step = None
        if cb_in is not None:
            step = self.odometry.update(cb_in.enc_left, cb_in.enc_right, cb_in.tick_ms)
            self.last_wheel = [step.v_left_m_s, step.v_right_m_s]
            if self.pose_known:
                self.odom_pose = np.asarray(step.pose, dtype=float)
        # The sweep is up to 0.4 s old: the estimator and the avoidance read each range as its sensor
        # would take it now; the safety checks draw each echo from where its sensor fired.
        present: list[float | None] = list(ranges)
        fired: list[SonarMount] | None = None
        ages = [a / 1000.0 for a in pic_in.ages_ms[: len(ranges)]] if pic_in is not None else None
        if step is not None and ages is not None and step.valid:
            v = (step.v_left_m_s + step.v_right_m_s) / 2.0
            omega = (step.v_right_m_s - step.v_left_m_s) / self.chair.drive.track_m
            present = to_present(ranges, ages, self.governor.sonars, v, omega)
            fired = fired_from(self.governor.sonars, ages, v, omega)
        return Sensed(faults, degraded, step, ranges, present, fired, ages)

    def _stage_localise(self, polled: Polled, sensed: Sensed) -> Localised:
        """The estimator: predict from the wheel step, correct from the sweep; is it sure, is it lost?"""
        if not self.pose_known:
            self._sure_now = False
            return Localised(None, None, False)
        step = sensed.step
        if step is not None and step.valid:
            self.localiser.predict(step.v_left_m_s, step.v_right_m_s, step.dt_s)
        if polled.pic is not None:
            self.localiser.update(list(sensed.present), sensed.ages_s)
        self._sure_now = self._sure()
        self._calib_due -= 1
        if self._calib_due <= 0:
            self._calib_due = CALIBRATION_SAVE_CYCLES
            self.save_calibration()
        faults = []
        if self.modes.driving and self.localiser.suspect:
            faults.append(LOST_FAULT)  # the goal and the map's walls are placed by a wrong pose
        pose, cov = self.localiser.pose, self.localiser.cov
        if not (np.isfinite(pose).all() and np.isfinite(cov).all()):
            faults.append("non-finite pose estimate")
        return Localised(pose, cov, self._sure_now, faults)

    def _stage_perceive(self, polled: Polled, sensed: Sensed, loc: Localised) -> Perceived:
        """The map's walls near the chair, the echoes they explain, the echo memory, the avoidance's view."""
        walls = self.walls.near(loc.pose, EXPLAIN_RADIUS_M) if loc.pose is not None else None
        explained: list[bool] | None = None
        explained_at = np.zeros((0, 2))
        if loc.sure and polled.pic is not None and walls is not None:
            # an echo where the map has a surface (a wall, a jamb, a corner): the wall
            # check covers it, and its arc (most of which is empty) need not be remembered
            explained, explained_at = self.walls.explains_at(
                walls, sensed.fired or self.governor.sonars, sensed.ranges, MAP_EXPLAINS_M)
        odom_now = tuple(self.odometry.pose.tolist())  # Python floats (a float64 array's tolist)
        if polled.pic is not None:
            self.memory.update(self.clock.now(), odom_now, sensed.ranges, explained, sensed.fired)
        # what the switch and the avoidance see: the live ranges, or nearer remembered echoes.
        # With the route on, a wall the map explains is the route's to steer round (it plans
        # through the door with clearance); the switch and the avoidance react to what the map
        # does not know. The governor checks both either way.
        heard = self.memory.points_body(odom_now)
        remembered = self.memory.sector_ranges(odom_now, self.avoid_sensors, body=heard)
        present = sensed.present
        mapped = explained if (explained is not None and self.router is not None) else [False] * len(present)
        avoid_ranges = [_nearer(None if mapped[i] else present[i], m)
                        for i, m in zip(self.avoid_sensors, remembered)]
        return Perceived(walls, explained, explained_at, odom_now, heard, avoid_ranges)  # type: ignore[arg-type]

    def _stage_plan(self, loc: Localised, seen: Perceived) -> Planned:
        """The goal in polar form; with the route on, the route's carrot point instead."""
        distance, phi = math.inf, 0.0
        goal, pose = self.modes.goal, loc.pose
        if goal is not None and pose is not None and np.all(np.isfinite(pose)):
            distance, phi = goal_polar((float(pose[0]), float(pose[1]), float(pose[2])), goal)
        seek_d, seek_phi = distance, phi
        no_route = None
        turn = False
        if self.router is not None and goal is not None and math.isfinite(distance) and self.modes.driving:
            # intermediate target points: steer along a route on the map, round what was heard
            pose_t = (float(pose[0]), float(pose[1]), float(pose[2]))  # type: ignore[index]
            heard = seen.heard
            now = self.clock.now()
            steer = self.router.steer(pose_t, goal, EchoMemory._to_world(pose_t, heard) if len(heard) else None, now)
            if steer is not None:
                seek_d, seek_phi = steer
            no_route = self.router.no_route(now)
            turn = self.router.aligning
        return Planned(distance, phi, seek_d, seek_phi, no_route, turn)

    def _stage_decide(self, polled: Polled, sensed: Sensed, loc: Localised, seen: Perceived, plan: Planned) -> Decided:
        """The mode machine: joystick, ESTOP, faults, the hysteresis switch, arrival."""
        cb_in = polled.cb405
        status = int(cb_in.status) if cb_in is not None else 0  # the bits as a plain int: & on the flag is slow
        obs = Observation(
            cb405_read=cb_in is not None,
            cb405_failed_out=self.monitor.failed_out("cb405"),
            manual_active=bool(status & _MANUAL_ACTIVE),
            joystick_deflected=bool(status & _JOYSTICK_DEFLECTED),
            estop=bool(status & _ESTOP),
            faults=sensed.faults + loc.faults,
            distances_m=[math.inf if r is None else r for r in seen.avoid_ranges],
            arrived=self.seek.arrived(plan.distance_m),
            degraded=sensed.degraded or loc.pose is None,
        )
        before = self.modes.mode
        goal = self.modes.goal
        if plan.no_route is not None and self.modes.driving:
            # blocked past the retry time: stopped, not a fault (the user may move or take the joystick)
            self.modes.request_stop(plan.no_route)
            log.warning("no_route", reason=plan.no_route)
            if self.router is not None:
                self.router.reset()
        decision = self.modes.observe(obs)
        if decision.mode != before:
            log.info("mode_changed", old=before, new=decision.mode, reason=decision.reason)
            if decision.mode == "arrived" and goal is not None:
                log.info("arrived", x=goal[0], y=goal[1], distance_m=plan.distance_m)
            if decision.mode == "fault":
                log.warning("fault", reason=decision.reason)
            if self.notifier is not None:
                self.notifier.status(f"{decision.mode}" + (f": {decision.reason}" if decision.reason else ""))
        return Decided(before, decision)

    def _stage_control(self, decided: Decided, plan: Planned, seen: Perceived) -> tuple[float, float]:
        """The fuzzy controller the switch chose: seek (at the carrot) or avoid (Table 1)."""
        if not decided.decision.drive:
            return (0.0, 0.0)
        if decided.decision.mode == "seek":
            if plan.turn:
                return self.seek.turn(plan.seek_phi_rad)  # onto a door's axis before it goes on
            return self.seek.command(plan.seek_d_m, plan.seek_phi_rad)
        return self.avoid.command(*seen.avoid_ranges)

    def _stage_govern(self, decided: Decided, wish: tuple[float, float], sensed: Sensed, loc: Localised,
                      seen: Perceived, plan: Planned) -> Governed:
        """The safety governor (and the escape of a parked chair) between the wish and the wheels."""
        decision = decided.decision
        if not decision.drive:
            self.governor.reset()
            return Governed((0.0, 0.0), None, decision)
        known = [seen.heard, seen.explained_at]  # an explained echo: its mapped surface, and where it was heard
        walls = seen.walls
        if walls is not None and len(walls):
            known.append(walls[within(walls[:, 0], walls[:, 1], GOVERNOR_WALLS_M)])
        points = np.concatenate(known)
        moving = self.governor.previous  # what the wheels are ramping to: the last command passed
        result = self.governor.apply(wish[0], wish[1], sensed.ranges, points, seen.explained, sensed.fired)
        result, escaped = self.escape.apply(
            result, sensed.ranges, points, plan.seek_phi_rad, loc.sure, seen.explained, sensed.fired, moving
        )
        if escaped and self.router is not None:
            self.router.replan()
        # an unsure chair standing still turns on the spot to hear more walls (never when suspect)
        unsure = loc.pose is not None and not loc.sure and not self.localiser.suspect
        dt_s = sensed.step.dt_s if sensed.step is not None else 0.0
        result, _ = self.gather.apply(result, unsure and not escaped, self.last_wheel, dt_s, sensed.ranges, points,
                                      plan.seek_phi_rad, seen.explained, sensed.fired, moving)
        if result.reason is not None and result.reason.startswith("non-finite"):
            decision = self.modes.fail(result.reason)  # a NaN anywhere: zero and fault
            log.warning("fault", reason=result.reason)
        return Governed((result.left_m_s, result.right_m_s), result.reason, decision)

    def _stage_actuate(self, polled: Polled, decided: Decided, governed: Governed) -> tuple[float, float] | None:
        """The wire: the command (or zero and MODE = STOP on leaving a driving mode); None: nothing sent."""
        mode = governed.decision.mode
        sent: tuple[float, float] | None = None
        if mode != "manual" and polled.cb405 is not None:
            if decided.before in DRIVING and mode not in DRIVING:
                self._leave_driving()  # zero + MODE = STOP
                sent = (0.0, 0.0)
            else:
                try:
                    self._send_command(*governed.command)
                    sent = governed.command
                except LinkError as exc:
                    self.monitor.link_result("cb405", False)
                    log.warning("command_failed", error=str(exc))
        elif mode == "manual" and decided.before != "manual":
            self.governor.reset()
        return sent

    def _stage_record(self, k: int, t_start: float, loc: Localised, compute_ms: float,
                      sent: tuple[float, float] | None, latency_ms: float | None, governed: Governed) -> CycleRecord:
        """What this cycle did, for the telemetry, the status snapshot and the tests."""
        rec = self._record(k, t_start, loc.pose, loc.cov, compute_ms)
        rec.cmd = list(sent) if sent is not None else None
        rec.latency_ms = latency_ms
        rec.governor = governed.reason
        return rec

    def _sure(self) -> bool:
        """Whether the estimate is sure enough to place the map's walls by (`Estimator.confidence`):
        its position SD is small and the map has not kept disagreeing with the sonars.
        Called once a cycle: it also logs the watch turning suspect or consistent again."""
        confidence = self.localiser.confidence()
        suspect = confidence == "suspect"
        if suspect != self._was_suspect:
            self._was_suspect = suspect
            if suspect:
                log.warning("localisation_suspect", reason="most sonar readings disagree with the map at the estimate")
            else:
                log.info("localisation_consistent")
        return confidence == "sure"

    def _record(self, k: int, t: float, pose: Any, cov: Any, compute_ms: float) -> CycleRecord:
        goal = self.modes.goal
        calib = self.localiser.calibration
        record = CycleRecord(
            k=k, t=t, mode=self.modes.mode, reason=self.modes.reason,
            pose=None if pose is None else _floats(pose),
            cov=None if cov is None else _rows(cov),
            odom=None if self.odom_pose is None else _floats(self.odom_pose),
            truth=None if self.truth is None else _floats(self.truth()),
            ranges=list(self.last_ranges), wheel=list(self.last_wheel), cmd=None,
            goal=None if goal is None else [goal[0], goal[1]], compute_ms=compute_ms, latency_ms=None,
            calib=None if calib is None or not self.pose_known else calib.as_dict(),
        )
        return record

    def _publish(self, record: CycleRecord | None) -> None:
        snap: dict[str, Any] = {"ok": True, **self.modes.snapshot()}
        if record is not None:
            snap.update(t=record.t, k=record.k, pose=record.pose, cov=record.cov, odom=record.odom)
            goal = self.modes.goal
            if goal is not None and record.pose is not None:
                snap["distance_to_goal"] = math.hypot(goal[0] - record.pose[0], goal[1] - record.pose[1])
        boards = {}
        for name, client in (("cb405", self.cb405), ("pic", self.pic)):
            if client is not None:
                boards[name] = {**client.link.summary(), "failures_in_a_row": self.monitor.failures[name]}
        snap["boards"] = boards
        snap["localisation"] = "suspect" if self._was_suspect else ("sure" if self._sure_now else "unsure")
        snap["method"] = self.localiser.method
        calib = self.localiser.calibration  # the estimator's now (cached by it; a reset shows at once)
        if calib is not None:
            snap["calibration"] = {**_fields(calib), "state": getattr(self.localiser, "calibration_state", "estimated")}
        if self.timer is not None:
            snap["overruns"] = self.timer.stats.overruns
        self._screen_fields(snap, record)
        with self._lock:
            self._snapshot = snap
        self.last_record = record if record is not None else self.last_record
        if self.on_publish is not None:
            self.on_publish(snap)  # ControlServer.publish: stores a reference, never blocks

    def _screen_fields(self, snap: dict[str, Any], record: CycleRecord | None) -> None:
        """What a screen draws each cycle beyond the status: the mode in words, the echoes as world
        points, the route, the battery, the calibration. A few dozen float operations: the route's
        points are converted only when the planner made a new route."""
        snap["words"] = describe(self.modes.mode, self.modes.reason, self.modes.goal)
        snap["echoes"] = echo_points(record.pose if record is not None else None, self.chair, self.last_ranges)
        route = self.router.route if self.router is not None and self.modes.goal is not None else None
        if route is not self._route_drawn[0]:
            self._route_drawn = (route, [] if route is None else route.points.tolist())
        snap["route"] = self._route_drawn[1]
        cb = self.last_cb405
        if cb is not None:
            snap["battery_v"] = cb.battery_mv / 1000.0
            snap["battery_low"] = bool(int(cb.status) & _BATTERY_LOW)
        # the estimator's calibration with its SDs and state (set above), else the record's scale factors
        snap.setdefault("calibration", record.calib if record is not None else None)
        snap["cmd"] = list(self.last_cmd)  # the wheel speeds last written to the CB405 (a stop writes zero at once)

    def status(self) -> dict[str, Any]:
        with self._lock:
            return dict(self._snapshot)

    # ------------------------------------------------------------------ the loop
    def request_shutdown(self, signal_name: str = "") -> None:
        """From a signal handler or another thread: finish the cycle in flight, then stop."""
        self._stop_requested.set()
        self._wake.set()

    def run(self, until: Callable[[CycleRecord], bool] | None = None, max_cycles: int | None = None) -> CycleRecord | None:
        """Cycle until shutdown is requested, `until(record)` holds, or max_cycles ran."""
        assert self.timer is not None
        self._cycle_thread = threading.get_ident()
        self._loop_running = True
        record: CycleRecord | None = None
        count = 0
        try:
            while not self._stop_requested.is_set():
                record = self.run_cycle()
                count += 1
                if until is not None and until(record):
                    break
                if max_cycles is not None and count >= max_cycles:
                    break
                k, skipped = self.timer.advance(self.clock.now())
                if skipped:
                    log.warning("cycle_overrun", k=k, skipped=skipped, overruns=self.timer.stats.overruns)
                while not self._stop_requested.is_set():
                    woken = wait_until(self.clock, self.timer.deadline(), self._wake)
                    if not woken:
                        break
                    self._wake.clear()
                    self._drain_requests()
        finally:
            self._drain_requests()
            self._loop_running = False
        return record

    def shutdown(self) -> None:
        """Zero command, MODE = STOP, ports closed. Idempotent."""
        with self._busy:
            self._shutdown()

    def _shutdown(self) -> None:
        if self.shutdown_done:
            return
        self.shutdown_done = True
        if self.notifier is not None:
            self.notifier.stopping("stopping")
        self._drain_requests()
        self._board_stop()
        self.close_ports()
        self.save_calibration()
        log.info("stopped", mode=self.modes.mode)

    def save_calibration(self) -> bool:
        """Keep the estimator's learnt odometry calibration in the state directory (if it changed),
        only while the estimate is sure: scale factors learnt against a wrong pose are not kept."""
        calib = self.localiser.calibration
        if calib is None or not self.pose_known or not self._sure_now:
            return False
        values = (calib.left, calib.right, calib.track, calib.sd_left, calib.sd_right, calib.sd_track)
        if self._calib_saved is not None and max(abs(a - b) for a, b in zip(values, self._calib_saved)) < 1e-4:
            return False
        if save_calibration(self.config.localisation.state_dir, calib):
            self._calib_saved = values
            return True
        return False

    def close_ports(self) -> None:
        for client in (self.cb405, self.pic):
            if client is not None:
                client.link.close()


def _floats(values: Any) -> list[float]:
    """`[float(v) for v in values]`; a float64 array's own `tolist` (the same floats) when it is one."""
    if type(values) is np.ndarray and values.dtype == np.float64 and values.ndim == 1:
        return values.tolist()  # type: ignore[no-any-return]
    return [float(v) for v in values]


def _rows(matrix: Any) -> list[list[float]]:
    """`[_floats(row) for row in matrix]`; a 2-D float64 array's own `tolist` (the same floats)."""
    if type(matrix) is np.ndarray and matrix.dtype == np.float64 and matrix.ndim == 2:
        return matrix.tolist()  # type: ignore[no-any-return]
    return [_floats(row) for row in matrix]


_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def _fields(obj: Any) -> dict[str, Any]:
    """`dataclasses.asdict` of a flat dataclass (its fields are numbers: no copy to make)."""
    names = _FIELD_NAMES.get(type(obj))
    if names is None:
        names = _FIELD_NAMES[type(obj)] = tuple(f.name for f in dataclasses.fields(obj))
    return {name: getattr(obj, name) for name in names}


def _nearer(a: float | None, b: float | None) -> float | None:
    if a is None:
        return b
    if b is None:
        return a
    return min(a, b)


def _refuse(reason: str) -> dict[str, Any]:
    return {"ok": False, "error": reason}
