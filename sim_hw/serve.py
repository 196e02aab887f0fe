"""`wheelchair-sim serve`: the emulator in real time, each board behind a pseudo-terminal.

Any Modbus RTU master (the daemon, a third-party tool) opens the symlinked
pty as it would open /dev/ttyUSB0. A pty carries no parity and no wire time,
so the line's timing is modelled here (19200 baud, 8N1 by default) and bytes
are handed to the pty as they arrive on the emulated line. One select loop,
no threads; SIGINT/SIGTERM end it and the links are removed.
"""

from __future__ import annotations

import math
import os
import select
import signal
import termios
import tty
from dataclasses import dataclass
from pathlib import Path

import serial

from sim_hw.emulator import Emulator

# The longest the loop sleeps, so the world keeps moving even with no traffic.
_MAX_IDLE_S = 0.02


@dataclass
class _Pty:
    board: str
    link: Path
    master_fd: int
    slave_fd: int


def _open_pty(board: str, link: Path) -> _Pty:
    master_fd, slave_fd = os.openpty()
    tty.setraw(slave_fd, termios.TCSANOW)  # no echo, no line discipline: bytes as they are
    os.set_blocking(master_fd, False)
    if link.is_symlink() or link.exists():
        if not link.is_symlink():
            os.close(master_fd)
            os.close(slave_fd)
            raise FileExistsError(f"serve: {link} exists and is not a symlink; not replacing it")
        link.unlink()
    link.parent.mkdir(parents=True, exist_ok=True)
    link.symlink_to(os.ttyname(slave_fd))
    return _Pty(board, link, master_fd, slave_fd)


class PtyServer:
    """The emulator's two boards on two ptys; `run()` until `stop()` (or a signal)."""

    def __init__(self, emulator: Emulator, links: dict[str, Path]) -> None:
        if not emulator.clock.realtime:
            raise ValueError("serve: the emulator must run on a RealtimeClock")
        self.emulator = emulator
        self.ptys: list[_Pty] = []
        try:
            for board, link in links.items():
                self.ptys.append(_open_pty(board, Path(link)))
        except BaseException:
            self.close()
            raise
        self._stopping = False

    def stop(self, *_: object) -> None:
        self._stopping = True

    def close(self) -> None:
        """Remove the links and close the ptys (idempotent)."""
        for pty in self.ptys:
            try:
                if pty.link.is_symlink():
                    pty.link.unlink()
            except OSError:
                pass
            for fd in (pty.master_fd, pty.slave_fd):
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.ptys.clear()

    def _flush_replies(self) -> None:
        for pty in self.ptys:
            line = self.emulator.line(pty.board)
            if line.in_waiting:
                data = line.master_read(line.in_waiting)
                try:
                    os.write(pty.master_fd, data)
                except BlockingIOError:
                    line.stats.overruns += len(data)  # the master is not reading: its tty buffer is full

    def _wait_s(self) -> float:
        emulator = self.emulator
        upcoming = emulator.next_event_time()
        for pty in self.ptys:
            upcoming = min(upcoming, emulator.line(pty.board).next_event_time())
        if math.isinf(upcoming):
            return _MAX_IDLE_S
        return min(_MAX_IDLE_S, max(0.0, upcoming - emulator.clock.wall_now()))

    def run_once(self) -> None:
        """One pass: catch up with the wall clock, hand over replies, wait for requests or the next event."""
        self.emulator.sync()
        self._flush_replies()
        fds = {pty.master_fd: pty for pty in self.ptys}
        ready, _, _ = select.select(list(fds), [], [], self._wait_s())
        for fd in ready:
            try:
                data = os.read(fd, 4096)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:  # no master has the pty open (EIO): nothing to hear
                continue
            if data:
                try:
                    self.emulator.port_write(fds[fd].board, data)
                except serial.SerialException:
                    pass  # unplugged: the bytes go nowhere
        self.emulator.sync()
        self._flush_replies()

    def run(self) -> None:
        try:
            while not self._stopping:
                self.run_once()
        finally:
            self.close()


def serve(emulator: Emulator, links: dict[str, Path]) -> int:
    """Run until SIGINT/SIGTERM; returns the exit status."""
    server = PtyServer(emulator, links)
    previous = {sig: signal.signal(sig, lambda s, f: server.stop()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        server.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
