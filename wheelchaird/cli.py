"""The `wheelchaird` command: the daemon on the chair, `--emulate` on a bench, `fuzzy ...` to inspect the rules.

    wheelchaird [--config FILE] [--emulate] [--fast] [--scenario FILE] [--telemetry FILE]
    wheelchaird fuzzy ...            (the navigation core's rule-base tools)

Exit codes: 0 a clean stop (SIGTERM/SIGINT) or, emulated, arrival; 1 a
failed run (start checks, timeout, collision, fault); 2 a bad config (nothing
was opened).
"""

from __future__ import annotations

import argparse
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
        description="Controller daemon of an intelligent electric wheelchair (fuzzy-EKF navigation).",
        epilog="`wheelchaird fuzzy --help`: evaluate and export the fuzzy rule bases.",
    )
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="daemon config (default: %(default)s)")
    p.add_argument("--emulate", action="store_true", help="run against the in-process emulated boards (sim://)")
    p.add_argument("--fast", action="store_true", help="with --emulate: lock-step, as fast as the machine allows")
    p.add_argument("--scenario", type=Path, help="with --emulate: the scenario to drive (default bench-straight)")
    p.add_argument("--telemetry", type=Path, help="write JSON Lines telemetry here (overrides [telemetry] path)")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list[:1] == ["fuzzy"]:
        from wheelchaird import fuzzy_cli

        return int(fuzzy_cli.main(args_list[1:]) or 0)
    args = _parser().parse_args(args_list)
    if (args.fast or args.scenario) and not args.emulate:
        print("wheelchaird: --fast and --scenario need --emulate", file=sys.stderr)
        return EXIT_CONFIG
    # The config first: a bad one stops here, before any port, socket or file is opened.
    try:
        config = load_config(args.config)
        if args.scenario is not None and not args.scenario.is_file():
            raise ConfigError(f"{args.scenario}: scenario file not found")
    except ConfigError as exc:
        print(f"wheelchaird: bad configuration:\n{exc}", file=sys.stderr)
        return EXIT_CONFIG
    from wheelchaird.logs import configure_logging

    configure_logging(args.log_level)
    log.info("daemon_starting", config=str(args.config))
    try:
        if args.emulate:
            return _emulate(config, args)
        return _serve(config, args)
    except ConfigError as exc:  # a chair, map or rule file named by the config
        print(f"wheelchaird: bad configuration:\n{exc}", file=sys.stderr)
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
            telemetry.start({"period": config.cycle.period_s, "map": str(config.map), **_chair_header(daemon)})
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


def _chair_header(daemon: Any) -> dict[str, Any]:
    chair = daemon.chair
    return {
        "footprint": chair.footprint.model_dump(),
        "sensors": [{"name": s.name, "x": s.x, "y": s.y, "theta": s.theta} for s in chair.sensors],
    }


def _emulate(config: DaemonConfig, args: argparse.Namespace) -> int:
    """The bench: the emulator in-process, a scenario driven to its end; exit 0 on arrival."""
    from wheelchaird.emulate import EmulatedRun

    try:
        telemetry = _telemetry(config, args.telemetry)
    except OSError as exc:
        print(f"wheelchaird: cannot write telemetry: {exc}", file=sys.stderr)
        return EXIT_FAILED
    run = EmulatedRun(config, args.scenario, fast=args.fast, telemetry=telemetry, status_out=sys.stdout)
    server = _control(config, run.daemon, required=False)
    _install_signals(run.daemon)
    try:
        run.begin()
        outcome = run.run()
    finally:
        run.finish()
        if server is not None:
            server.close()
        if telemetry is not None:
            telemetry.close()
    cb405 = run.emulator.cb405
    print(
        f"{run.summary()}; cb405 MODE={cb405.mode.name} "
        f"setpoints {cb405.holding('CMD_LEFT')}/{cb405.holding('CMD_RIGHT')} mm/s"
    )
    if outcome.result == "stopped":
        return EXIT_OK  # stopped on request (a signal): a clean stop
    return outcome.exit_code


if __name__ == "__main__":
    sys.exit(main())
