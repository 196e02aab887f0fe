"""`wheelchaird fuzzy ...`: evaluate the two fuzzy controllers by hand and export them as fuzzylite FLL."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from wheelchaird.controllers import DEFAULT_FUZZY_DIR, AvoidController, SeekController
from wheelchaird.errors import ConfigError
from wheelchaird.fuzzy import load_rulebase, to_fll

__all__ = ["main"]


def _range(text: str) -> float | None:
    """A sonar range in metres, or 'none' for no echo."""
    if text.strip().lower() in ("none", "null", "-"):
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a range must be a number of metres or 'none', not {text!r}") from None
    if not math.isfinite(value) or value < 0.0:
        raise argparse.ArgumentTypeError(f"a range must be a finite number >= 0 or 'none', not {text!r}")
    return value


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wheelchaird fuzzy", description="Look inside the fuzzy controllers.")
    sub = p.add_subparsers(dest="command", required=True)
    ev = sub.add_parser("eval", help="evaluate a controller, print Vd (right) and Vg (left) in mm/s")
    evsub = ev.add_subparsers(dest="controller", required=True)
    av = evsub.add_parser("avoid", help="obstacle avoidance (Table 1)")
    av.add_argument("--dl", type=_range, required=True, metavar="M", help="left range, m ('none': no echo)")
    av.add_argument("--df", type=_range, required=True, metavar="M", help="front range, m ('none': no echo)")
    av.add_argument("--dr", type=_range, required=True, metavar="M", help="right range, m ('none': no echo)")
    av.add_argument("--rules", type=Path, default=DEFAULT_FUZZY_DIR / "avoid.toml", help="rule base TOML")
    sk = evsub.add_parser("seek", help="goal seeking")
    sk.add_argument("--d", type=_finite, required=True, metavar="M", help="distance to the goal, m")
    sk.add_argument("--phi", type=_finite, required=True, metavar="RAD", help="goal bearing, rad, + = left")
    sk.add_argument("--tolerance", type=_finite, default=0.25, metavar="M", help="goal tolerance, m (0.25)")
    sk.add_argument("--rules", type=Path, default=DEFAULT_FUZZY_DIR / "seek.toml", help="rule base TOML")
    ex = sub.add_parser("export", help="write a rule base as fuzzylite FLL")
    ex.add_argument("which", choices=["avoid", "seek"])
    ex.add_argument("--rules", type=Path, default=None, help="rule base TOML (default: the shipped one)")
    ex.add_argument("-o", "--output", type=Path, default=None, help="write here instead of stdout")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the fuzzy sub-command; returns the exit status (0 ok, 2 usage or config error)."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list[:1] == ["fuzzy"]:
        args_list = args_list[1:]
    try:
        args = _parser().parse_args(args_list)
    except SystemExit as exc:  # argparse prints its own message
        return int(exc.code or 0)
    try:
        if args.command == "eval":
            if args.controller == "avoid":
                left, right = AvoidController.from_config(args.rules).command(args.dl, args.df, args.dr)
                print(f"Vd = {right * 1000.0:.1f} mm/s (right)  Vg = {left * 1000.0:.1f} mm/s (left)")
            else:
                seek = SeekController.from_config(args.rules, goal_tolerance_m=args.tolerance)
                left, right = seek.command(args.d, args.phi)
                note = "  arrived" if seek.arrived(args.d) else ""
                print(f"Vd = {right * 1000.0:.1f} mm/s (right)  Vg = {left * 1000.0:.1f} mm/s (left){note}")
            return 0
        path = args.rules or DEFAULT_FUZZY_DIR / f"{args.which}.toml"
        text = to_fll(load_rulebase(path))
        if args.output is None:
            sys.stdout.write(text)
        else:
            try:
                args.output.write_text(text)
            except OSError as exc:
                print(f"wheelchaird fuzzy: cannot write {args.output}: {exc.strerror or exc}", file=sys.stderr)
                return 2
        return 0
    except (ConfigError, ValueError) as exc:
        print(f"wheelchaird fuzzy: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
