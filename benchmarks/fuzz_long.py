"""The long fuzz run: every parser at the edges fed mutated valid input for a time budget, then the
hypothesis fuzz and stateful suites at a larger scale.

Run: .venv/bin/python benchmarks/fuzz_long.py [--seconds 20] [--scale 20] [--seed 1] [--no-hypothesis]

Part 1 is a plain mutation fuzzer (no coverage feedback; atheris would need a compiled
dependency, and hypothesis already shrinks what it finds): for each target it takes valid
seeds (the spec's test vectors and random frames, the shipped config, maps, scenarios, control
requests), applies 1..8 random byte or character edits (flip, set, insert, delete, duplicate)
and calls the parser. Anything but the target's documented errors is counted by exception type,
with the first input that raised it. Printed: executions, executions/s, unexpected exceptions.
Part 2 runs tests/fuzz and tests/stateful with WHEELCHAIR_FUZZ_SCALE=scale (examples x scale).
Exit status 1 when an unexpected exception showed that the CI tests do not already pin.
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from firmware_protocol.errors import ProtocolError  # noqa: E402
from firmware_protocol.frames import (  # noqa: E402
    ReadRequest,
    ReadResponse,
    RequestDecoder,
    ResponseDecoder,
    WriteMultipleRequest,
    WriteMultipleResponse,
    decode_request,
    decode_response,
    encode,
)
from sim_hw import mapfile as sim_mapfile  # noqa: E402
from sim_hw import scenario as sim_scenario  # noqa: E402
from tests.fuzz.mutate import apply_edits, apply_text_edits  # noqa: E402
from wheelchaird import mapfile  # noqa: E402
from wheelchaird.config import load_config  # noqa: E402
from wheelchaird.control import RequestError, parse_request  # noqa: E402
from wheelchaird.errors import ConfigError  # noqa: E402

# Leaks already pinned by strict xfails in tests/fuzz, as (target, exception type): reported, not new.
# (The six found so far are fixed: tests/fuzz keeps them as regression tests.)
KNOWN: set[tuple[str, str]] = set()

FRAME_SEEDS = [
    bytes.fromhex("01 04 00 00 00 0E 71 CE"),
    bytes.fromhex("02 04 00 00 00 20 F1 E1"),
    bytes.fromhex("01 10 01 00 00 03 06 FF 38 00 FA 00 07 36 45"),
    bytes.fromhex("01 10 01 00 00 03 81 F4"),
    bytes.fromhex("01 06 01 03 00 01 B9 F6"),
    bytes.fromhex("01 84 02 C2 C1"),
    bytes.fromhex("11 03 00 6B 00 03 76 87"),
    encode(ReadResponse(1, 4, tuple(range(14)))),
    encode(ReadResponse(2, 4, tuple(range(100, 132)))),
    encode(WriteMultipleResponse(1, 0x100, 3)),
    encode(WriteMultipleRequest(1, 0x104, (1500, 250, 100))),
]
CONTROL_SEEDS = [
    b'{"cmd": "status"}', b'{"cmd": "pose", "x": -6.0, "y": -5.0, "theta": 3.14159}',
    b'{"cmd": "goto", "x": 2.0, "y": 0.0}', b'{"cmd": "stop"}', b'{"cmd": "manual"}', b'{"cmd": "resume"}',
]


def _edits(rng: random.Random) -> list[tuple[str, float, int, int]]:
    kinds = ("flip", "set", "insert", "delete", "duplicate")
    return [(rng.choice(kinds), rng.random(), rng.randrange(256), rng.randrange(1, 17)) for _ in range(rng.randint(1, 8))]


class Target:
    """One parser: seeds, the call, the errors it documents."""

    def __init__(self, name: str, seeds: list[bytes], call: Callable[[bytes], object], allowed: tuple[type[BaseException], ...],
                 text: bool = False) -> None:
        self.name, self.seeds, self.call, self.allowed = name, seeds, call, allowed
        self.text = text  # half the inputs mutated as text (valid UTF-8), so decoding errors do not hide the rest
        self.execs = 0
        self.unexpected: dict[str, tuple[int, bytes, str]] = {}

    def run(self, rng: random.Random, seconds: float) -> float:
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            seed = rng.choice(self.seeds)
            if self.text and rng.random() < 0.5:
                data = apply_text_edits(seed.decode(), _edits(rng)).encode("utf-8", "surrogatepass")
            else:
                data = apply_edits(seed, _edits(rng))
            self.execs += 1
            try:
                self.call(data)
            except self.allowed:
                pass
            except Exception as exc:  # what the fuzzer is looking for
                key = type(exc).__name__
                count, first, message = self.unexpected.get(key, (0, data, str(exc)[:120]))
                self.unexpected[key] = (count + 1, first, message)
        return time.perf_counter() - t0


def _stream(decoder_cls: type, data: bytes, expect: object = None) -> None:
    decoder = decoder_cls(max_pending=4)
    for i in range(0, len(data), 7):
        decoder.receive_data(data[i : i + 7])
        while True:
            try:
                frame = decoder.next_frame(expect) if expect is not None else decoder.next_frame()
            except ProtocolError:
                continue
            if frame is None:
                break
    decoder.end_of_frame()


def _file_target(name: str, tmp: Path, seeds: list[Path], load: Callable[[Path], object], allowed: tuple[type[BaseException], ...]) -> Target:
    def call(data: bytes, seed_dir: Path = seeds[0].parent) -> object:
        path = seed_dir / "fuzz-long.toml"
        path.write_bytes(data)
        return load(path)

    # the copies live beside the originals' copies, so relative paths (maps, chair, rule bases) resolve
    return Target(name, [p.read_bytes() for p in seeds], call, allowed, text=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="budget per target (part 1)")
    parser.add_argument("--scale", type=int, default=20, help="hypothesis examples x scale (part 2)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-hypothesis", action="store_true")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory(prefix="wcd-fuzz-") as tmp_name:
        tmp = Path(tmp_name)
        import shutil

        shutil.copytree(ROOT / "config", tmp / "config")
        cfg = tmp / "config"
        chair = sim_scenario.load_chair(cfg / "chair.toml")
        targets = [
            Target("decode_request", FRAME_SEEDS, decode_request, (ProtocolError,)),
            Target("decode_response", FRAME_SEEDS, lambda d: decode_response(d, ReadRequest(1, 4, 0, 14)), (ProtocolError,)),
            Target("RequestDecoder", [b"".join(FRAME_SEEDS)], lambda d: _stream(RequestDecoder, d), ()),
            Target("ResponseDecoder", [b"".join(FRAME_SEEDS)], lambda d: _stream(ResponseDecoder, d, ReadRequest(1, 4, 0, 14)), ()),
            Target("control line", CONTROL_SEEDS, parse_request, (RequestError,)),
            _file_target("config", tmp, [cfg / "wheelchaird.toml"], load_config, (ConfigError,)),
            _file_target("daemon map", tmp, sorted((cfg / "maps").glob("*.toml")), mapfile.load_map, (ConfigError,)),
            _file_target("sim map", tmp, sorted((cfg / "maps").glob("*.toml")), sim_mapfile.load_map, (sim_mapfile.ScenarioError,)),
            _file_target("scenario", tmp, sorted((cfg / "scenarios").glob("*.toml")),
                         lambda p: sim_scenario.load_scenario(p, chair), (sim_scenario.ScenarioError,)),
        ]
        print(f"part 1: mutation fuzzing, {args.seconds:g} s per target, seed {args.seed}")
        print(f"{'target':16s} {'execs':>9s} {'execs/s':>9s}  unexpected")
        new = 0
        for target in targets:
            elapsed = target.run(rng, args.seconds)
            found = ", ".join(f"{k} x{c}" for k, (c, _, _) in sorted(target.unexpected.items())) or "none"
            print(f"{target.name:16s} {target.execs:9d} {target.execs / elapsed:9.0f}  {found}")
            for kind, (count, first, message) in sorted(target.unexpected.items()):
                known = (target.name, kind) in KNOWN
                new += not known
                print(f"    {kind} ({'pinned in tests/fuzz' if known else 'NEW'}): {message!r}")
                print(f"      first input: {first[:160]!r}{' ...' if len(first) > 160 else ''}")
    status = 0 if new == 0 else 1
    if not args.no_hypothesis:
        print(f"\npart 2: tests/fuzz and tests/stateful with WHEELCHAIR_FUZZ_SCALE={args.scale}")
        t0 = time.perf_counter()
        env = dict(os.environ, WHEELCHAIR_FUZZ_SCALE=str(args.scale))
        result = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--durations=0", "tests/fuzz", "tests/stateful"],
            cwd=ROOT, env=env, text=True, capture_output=True,
        )
        lines = [line for line in result.stdout.splitlines() if line.strip()]
        for line in lines:
            if "s call" in line or "passed" in line or "failed" in line or line.startswith(("FAILED", "XPASS")):
                print("  " + line)
        print(f"  wall {time.perf_counter() - t0:.1f} s, exit {result.returncode}")
        status = status or (result.returncode != 0)
    return status


if __name__ == "__main__":
    sys.exit(main())
