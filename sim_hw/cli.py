"""`wheelchair-sim`: the emulator's command line (`serve`: both boards on ptys in real time)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sim_hw.line import LineSettings

DEFAULT_CHAIR = Path(__file__).resolve().parent.parent / "config" / "chair.toml"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wheelchair-sim", description="The wheelchair's emulated hardware.")
    commands = parser.add_subparsers(dest="command", required=True)
    serve = commands.add_parser(
        "serve",
        help="run the emulator in real time, each board behind a pseudo-terminal",
        description="Run both emulated boards behind ptys, symlinked at --cb405 and --pic, until SIGINT/SIGTERM.",
    )
    serve.add_argument("--cb405", type=Path, required=True, help="symlink to create for the CB405 motion board")
    serve.add_argument("--pic", type=Path, required=True, help="symlink to create for the PIC sonar board")
    serve.add_argument("--scenario", type=Path, help="scenario TOML (default: an empty room, the chair at the origin)")
    serve.add_argument("--chair", type=Path, default=DEFAULT_CHAIR, help="chair TOML (default: %(default)s)")
    serve.add_argument("--baudrate", type=int, default=19200, help="wire time of the lines (default 19200)")
    serve.add_argument("--turnaround-ms", type=float, default=5.0, help="board reply turnaround (default 5 ms)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from sim_hw.emulator import Emulator
    from sim_hw.mapfile import ScenarioError
    from sim_hw.serve import serve

    # A pty carries no parity (firmware-interface.md, Line): the lines are timed as 8N1.
    settings = LineSettings(baudrate=args.baudrate, parity="N", turnaround_s=args.turnaround_ms / 1000.0)
    try:
        if args.scenario is not None:
            emulator = Emulator.from_scenario(args.scenario, args.chair, realtime=True, line_settings=settings)
        else:
            emulator = Emulator.empty_room(args.chair, realtime=True, line_settings=settings)
        return serve(emulator, {"cb405": args.cb405, "pic": args.pic}, announce=sys.stdout)
    except (ScenarioError, FileExistsError, OSError, ValueError) as exc:
        print(f"wheelchair-sim: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
