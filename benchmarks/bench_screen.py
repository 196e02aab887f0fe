"""What the chair's screen costs the cycle: the status frame's extras and the stream, with and without subscribers.

Run: .venv/bin/python benchmarks/bench_screen.py [--calls N] [--subscribers K]

A daemon on the emulator (lock-step, bench scenario, seeking) is stepped a few
cycles, then its `_publish` (the status snapshot, the screen's fields and the
hand-over to the control server) is timed N times in each setting, all in the
same run:

- no control server at all (as before the stream existed),
- a control server with no subscriber,
- K subscribers that read every line,
- K subscribers that never read (their frames are skipped once 64 KiB wait).

Printed: p50 / p99 / max in microseconds per call, each setting's p50 as a
ratio of the first, the screen fields' own share, and the cycle's compute
time p50 for scale; then the frames skipped and the bytes left waiting per
non-reading subscriber (the bound). Figures, not asserts.
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from wheelchaird.config import DEFAULT_CONFIG, load_config  # noqa: E402
from wheelchaird.control import ControlServer  # noqa: E402
from wheelchaird.emulate import EmulatedRun  # noqa: E402
from wheelchaird.logs import configure_logging  # noqa: E402

SCENARIO = ROOT / "config" / "scenarios" / "bench-straight.toml"


def _timed(fn: Any, calls: int) -> list[float]:
    out = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e6)
    return out


def _row(name: str, us: list[float], base: float | None) -> str:
    q = statistics.quantiles(us, n=100)
    p50 = statistics.median(us)
    ratio = f"{p50 / base:5.2f}x" if base else "  1.00x"
    return f"  {name:<34s} p50 {p50:7.1f}  p99 {q[98]:7.1f}  max {max(us):8.1f} us   {ratio}"


def _subscriber(path: str, read: bool) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    if not read:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(path)
    sock.sendall(b'{"cmd": "subscribe"}\n')
    if read:
        def drain() -> None:
            try:
                while sock.recv(65536):
                    pass
            except OSError:
                pass

        threading.Thread(target=drain, daemon=True).start()
    return sock


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--calls", type=int, default=5000)
    p.add_argument("--subscribers", type=int, default=3)
    args = p.parse_args()
    configure_logging("error")
    tmp = Path(tempfile.mkdtemp(prefix="bench-screen-"))
    config = load_config(DEFAULT_CONFIG)
    config = config.model_copy(update={"control": config.control.model_copy(update={"socket": str(tmp / "c.sock")})})
    run = EmulatedRun(config, SCENARIO, fast=True)
    run.begin()
    daemon = run.daemon
    assert daemon.timer is not None
    computes = []
    for _ in range(6):  # seeking, with a route
        daemon.clock.sleep_until(daemon.timer.deadline())
        computes.append(daemon.run_cycle().compute_ms)
        daemon.timer.advance(daemon.clock.now())
    record = daemon.last_record
    snap: dict[str, Any] = {}
    print(f"bench_screen: {args.calls} calls per setting, mode {daemon.modes.mode}, route {len(daemon.status().get('route') or [])} points, "
          f"cycle compute p50 {statistics.median(computes) * 1000:.0f} us (for scale)")
    results: list[tuple[str, list[float]]] = []
    results.append(("no control server", _timed(lambda: daemon._publish(record), args.calls)))
    fields = _timed(lambda: daemon._screen_fields(snap, record), args.calls)
    server = ControlServer(config.control, daemon.handle)
    server.start()
    daemon.on_publish = server.publish
    results.append(("server, no subscriber", _timed(lambda: daemon._publish(record), args.calls)))
    readers = [_subscriber(server.settings.socket, read=True) for _ in range(args.subscribers)]
    results.append((f"{args.subscribers} subscribers reading", _timed(lambda: daemon._publish(record), args.calls)))
    for s in readers:
        s.close()
    stuck = [_subscriber(server.settings.socket, read=False) for _ in range(args.subscribers)]
    results.append((f"{args.subscribers} subscribers not reading", _timed(lambda: daemon._publish(record), args.calls)))
    base = statistics.median(results[0][1])
    for name, us in results:
        print(_row(name, us, base if name != results[0][0] else None))
    print(_row("of which the screen's fields", fields, base))
    # let the server thread catch up, then look at what waits for the stuck subscribers
    threading.Event().wait(0.5)  # real time for the server thread (the daemon's clock is the emulator's)
    waiting = [len(c.outbuf) for c in list(server._clients.values()) if c.subscribed]
    print(f"  frames skipped for slow subscribers: {server.frames_dropped}; "
          f"bytes waiting per stuck subscriber: max {max(waiting) if waiting else 0} (bound 64 KiB + one frame)")
    for s in stuck:
        s.close()
    server.close()
    run.finish()
    if not any(tmp.iterdir()):
        os.rmdir(tmp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
