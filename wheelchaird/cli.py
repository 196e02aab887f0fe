"""The `wheelchaird` command: the daemon on the chair, `--emulate` on a bench, `fuzzy ...` to inspect the rules.

    wheelchaird [--config FILE] [--socket PATH] [--emulate] [--fast] [--scenario FILE] [--telemetry FILE]
    wheelchaird --emulate --view [HOST:PORT]   the emulated chair with its screen (wheelchair-view), until Ctrl-C
    wheelchaird fuzzy ...            (the navigation core's rule-base tools)

Exit codes: 0 a clean stop (SIGTERM/SIGINT) or, emulated, arrival; 1 a
failed run (start checks: a board that does not answer or is not the one
expected; emulated: timeout, collision, fault); 2 bad input (a config, chair,
map, rule base or scenario file, a port that does not exist, an emulated
run's telemetry path that cannot be written; nothing was opened).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import structlog

from wheelchaird.config import DEFAULT_CONFIG, DaemonConfig, load_config
from wheelchaird.errors import ConfigError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_CONFIG = 2

log = structlog.get_logger(module="wheelchaird.cli")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="wheelchaird",
        usage=(
            "wheelchaird [-h] [--config FILE] [--emulate [--fast] [--scenario FILE] [--view [HOST:PORT]]]\n"
            "                   [--telemetry FILE] [--socket PATH] [--log-level LEVEL]\n"
            "       wheelchaird fuzzy {eval,export} ...   (`wheelchaird fuzzy --help`)"
        ),
        description="Controller daemon of an intelligent electric wheelchair (fuzzy-EKF navigation).",
        epilog="`wheelchaird fuzzy --help`: evaluate and export the fuzzy rule bases. Exit status: 0 a clean "
        "stop (SIGTERM/SIGINT) or, emulated, arrival; 1 a failed run (start checks; emulated: timeout, "
        "collision, fault); 2 bad input (a config, chair, map, rule or scenario file, a port that does not exist).",
    )
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, metavar="FILE", help="daemon config (default: %(default)s)")
    p.add_argument("--emulate", action="store_true", help="run against the in-process emulated boards (sim://)")
    p.add_argument("--fast", action="store_true", help="with --emulate: lock-step, as fast as the machine allows")
    p.add_argument("--scenario", type=Path, metavar="FILE", help="with --emulate: the scenario to drive (default bench-straight)")
    p.add_argument("--telemetry", type=Path, metavar="FILE", help="write JSON Lines telemetry here (overrides [telemetry] path)")
    p.add_argument("--socket", metavar="PATH", help="the control socket (overrides [control] socket)")
    p.add_argument("--view", nargs="?", const="127.0.0.1:8405", metavar="HOST:PORT",
                   help="with --emulate: start wheelchair-view beside the daemon (default 127.0.0.1:8405) and "
                        "keep driving, goal after goal, until Ctrl-C")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"), metavar="LEVEL",
                   help="debug, info (default), warning or error")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list[:1] == ["fuzzy"]:
        from wheelchaird import fuzzy_cli

        return int(fuzzy_cli.main(args_list[1:]) or 0)
    args = _parser().parse_args(args_list)
    if (args.fast or args.scenario or args.view) and not args.emulate:
        print("wheelchaird: --fast, --scenario and --view need --emulate", file=sys.stderr)
        return EXIT_CONFIG
    if args.view and args.fast:
        print("wheelchaird: --view runs in real time: leave out --fast", file=sys.stderr)
        return EXIT_CONFIG
    # The config first: a bad one stops here, before any port, socket or file is opened.
    try:
        config = load_config(args.config)
        if args.scenario is not None and not args.scenario.is_file():
            raise ConfigError(f"{args.scenario}: scenario file not found")
    except ConfigError as exc:
        print(f"wheelchaird: bad configuration: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    from wheelchaird.logs import configure_logging

    if args.socket:
        config = config.model_copy(update={"control": config.control.model_copy(update={"socket": args.socket})})
    configure_logging(args.log_level)
    log.info("daemon_starting", config=str(args.config))
    try:
        if args.emulate:
            return _emulate(config, args)
        return _serve(config, args)
    except ConfigError as exc:  # a chair, map, rule or scenario file named by the config or the command
        print(f"wheelchaird: bad configuration: {exc}", file=sys.stderr)
        return EXIT_CONFIG


def _telemetry(config: DaemonConfig, path: Path | None) -> Any:
    from wheelchaird.telemetry import TelemetryWriter

    settings = config.telemetry if path is None else config.telemetry.model_copy(update={"path": str(path)})
    if settings.path is not None:
        Path(settings.path).parent.mkdir(parents=True, exist_ok=True)  # `--telemetry out/run.jsonl` on a fresh clone
    writer = TelemetryWriter.from_settings(settings)
    if writer is not None:
        log.info("telemetry_opened", path=str(writer.path))
    return writer


def _install_signals(daemon: Any) -> None:
    def stop(signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        log.info("stopping", signal=name)
        daemon.request_shutdown(name)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)


def _control(config: DaemonConfig, daemon: Any, required: bool) -> Any:
    from wheelchaird.control import ControlError, ControlServer

    server = ControlServer(config.control, daemon.handle)
    try:
        server.start()
    except (ControlError, OSError) as exc:
        if required:
            raise
        log.warning("control_unavailable", socket=config.control.socket, error=str(exc))
        return None
    daemon.on_publish = server.publish  # the `subscribe` stream: one status line a cycle
    return server


def _serve(config: DaemonConfig, args: argparse.Namespace) -> int:
    """The chair: real ports, the monotonic clock, the control socket, until a signal."""
    from wheelchaird.clock import MonotonicClock
    from wheelchaird.control import ControlError
    from wheelchaird.daemon import Daemon, StartError
    from wheelchaird.notify import Notifier

    missing = _missing_port(config, args.config)
    if missing is not None:  # a port path that is not there: bad input, before anything is opened
        print(f"wheelchaird: bad configuration: {missing}", file=sys.stderr)
        return EXIT_CONFIG
    telemetry = None
    daemon = Daemon(config, MonotonicClock(), notifier=Notifier())
    server = None
    try:
        try:
            server = _control(config, daemon, required=True)
        except (ControlError, OSError) as exc:
            print(f"wheelchaird: control socket: {exc}", file=sys.stderr)
            return EXIT_FAILED
        _install_signals(daemon)
        try:
            daemon.start()
        except StartError as exc:
            print(f"wheelchaird: start checks failed: {exc}", file=sys.stderr)
            return EXIT_FAILED
        try:
            telemetry = _telemetry(config, args.telemetry)
        except OSError as exc:  # the chair drives without a record rather than not at all
            log.error("telemetry_failed", error=str(exc))
            telemetry = None
        daemon.telemetry = telemetry
        if telemetry is not None:
            telemetry.start({"period": config.cycle.period_s, "map": str(config.map), **_chair_header(daemon),
                             "method": config.localisation.method})
        daemon.run()
        return EXIT_OK
    finally:
        daemon.shutdown()
        if server is not None:
            server.close()
        if telemetry is not None:
            if not telemetry.ended:
                telemetry.end("stopped", daemon.clock.now(), "signal")
            telemetry.close()


def _missing_port(config: DaemonConfig, path: Path) -> str | None:
    """The first board whose port is a device path that does not exist, as a message; or None."""
    for name in ("cb405", "pic"):
        port = getattr(config.boards, name).port
        if "://" in port:  # a pyserial URL (rfc2217://, socket://, sim://): not a path to check
            continue
        if not os.path.exists(port):
            return (f"{path}: boards.{name}.port: {port} does not exist "
                    "(is the adapter plugged in? see the udev rule in docs/deploy.md)")
    return None


def _chair_header(daemon: Any) -> dict[str, Any]:
    chair = daemon.chair
    return {
        "footprint": chair.footprint.model_dump(),
        "sensors": [{"name": s.name, "x": s.x, "y": s.y, "theta": s.theta} for s in chair.sensors],
    }


def _emulate(config: DaemonConfig, args: argparse.Namespace) -> int:
    """The bench: the emulator in-process, a scenario driven to its end; exit 0 on arrival."""
    from wheelchaird.emulate import EmulatedRun

    view = None
    made: list[Path] = []  # temporary directories of the bench with a screen, removed at the end
    if args.view:
        from wheelchaird.view.beside import socket_for_bench, start_view

        socket = socket_for_bench(config.control.socket, args.socket, made)
        config = config.model_copy(update={"control": config.control.model_copy(update={"socket": socket})})
    # a bad scenario stops here; with a screen the terminal gets its URL, not a live status line
    run = EmulatedRun(config, args.scenario, fast=args.fast, status_out=None if args.view else sys.stdout)
    try:
        telemetry = _telemetry(config, args.telemetry)
    except OSError as exc:
        run.emulator.close()
        print(f"wheelchaird: cannot write telemetry {args.telemetry or config.telemetry.path}: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    run.telemetry = run.daemon.telemetry = telemetry
    if sys.stdout.isatty() and not args.view:  # log lines (stderr, the same terminal) wipe the live status line first
        from wheelchaird.logs import BeforeEachWrite, configure_logging

        configure_logging(args.log_level, BeforeEachWrite(sys.stderr, run.clear_status))
    try:
        server = _control(config, run.daemon, required=bool(args.view))
    except OSError as exc:
        print(f"wheelchaird: control socket: {exc}", file=sys.stderr)
        run.emulator.close()
        return EXIT_FAILED
    _install_signals(run.daemon)
    try:
        run.begin()
        if args.view:
            view = start_view(config.control.socket, args.view, made)
        outcome = run.run(stay=bool(args.view))
    finally:
        run.finish()
        if args.view:
            from wheelchaird.view.beside import stop_view

            stop_view(view, made)
        if server is not None:
            server.close()
        if telemetry is not None:
            telemetry.close()
    print(f"{run.summary()}; {run.boards_summary()}")
    if outcome.result == "stopped":
        return EXIT_OK  # stopped on request (a signal): a clean stop
    return outcome.exit_code


if __name__ == "__main__":
    sys.exit(main())
