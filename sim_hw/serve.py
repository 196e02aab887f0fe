"""`wheelchair-sim serve`: the emulator in real time, each board behind a pseudo-terminal.

Any Modbus RTU master (the daemon, a third-party tool) opens the symlinked
pty as it would open /dev/ttyUSB0. A pty carries no parity and no wire time,
so the line's timing is modelled here (19200 baud, 8N1 by default) and bytes
are handed to the pty as they arrive on the emulated line. An `unplug` makes
the device vanish as a USB adapter does: the pty is closed (an open master
gets an error) and the link removed; when it is plugged back, a new pty
appears at the same path. One select loop, no threads; SIGINT/SIGTERM end it
and the links are removed.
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
from typing import TextIO

import serial

from sim_hw.emulator import Emulator

# The longest the loop sleeps, so the world keeps moving even with no traffic.
_MAX_IDLE_S = 0.02


@dataclass
class _Pty:
    board: str
    link: Path
    master_fd: int = -1
    slave_fd: int = -1

    @property
    def present(self) -> bool:
        return self.master_fd >= 0


def _check_link(link: Path) -> None:
    if link.exists() and not link.is_symlink():
        raise FileExistsError(f"serve: {link} exists and is not a symlink; not replacing it")
    if not link.parent.is_dir():  # a typo in the path should not grow folders
        raise FileNotFoundError(f"serve: {link}: the directory {link.parent} does not exist")


def _plug(pty: _Pty) -> None:
    """Make the device appear: a new pty in raw mode, symlinked at the board's path."""
    master_fd, slave_fd = os.openpty()
    tty.setraw(slave_fd, termios.TCSANOW)  # no echo, no line discipline: bytes as they are
    os.set_blocking(master_fd, False)
    pty.master_fd, pty.slave_fd = master_fd, slave_fd
    if pty.link.is_symlink():
        pty.link.unlink()
    pty.link.symlink_to(os.ttyname(slave_fd))


def _unplug(pty: _Pty) -> None:
    """Make the device vanish: the link goes, the pty closes (an open master sees EIO / hangup)."""
    try:
        if pty.link.is_symlink():
            pty.link.unlink()
    except OSError:
        pass
    for fd in (pty.master_fd, pty.slave_fd):
        if fd >= 0:
            try:
                os.close(fd)
            except OSError:
                pass
    pty.master_fd = pty.slave_fd = -1


class PtyServer:
    """The emulator's two boards on two ptys; `run()` until `stop()` (or a signal)."""

    def __init__(self, emulator: Emulator, links: dict[str, Path]) -> None:
        if not emulator.clock.realtime:
            raise ValueError("serve: the emulator must run on a RealtimeClock")
        self.emulator = emulator
        self.ptys = [_Pty(board, Path(link)) for board, link in links.items()]
        for pty in self.ptys:
            _check_link(pty.link)
        try:
            for pty in self.ptys:
                _plug(pty)
        except BaseException:
            self.close()
            raise
        self._stopping = False

    def stop(self, *_: object) -> None:
        self._stopping = True

    def close(self) -> None:
        """Remove the links and close the ptys (idempotent)."""
        for pty in self.ptys:
            _unplug(pty)

    def _follow_the_cables(self) -> None:
        t = self.emulator.now()
        for pty in self.ptys:
            out = self.emulator.line(pty.board).unplugged(t)
            if out and pty.present:
                _unplug(pty)
            elif not out and not pty.present:
                _plug(pty)

    def _flush_replies(self) -> None:
        for pty in self.ptys:
            line = self.emulator.line(pty.board)
            if line.in_waiting and pty.present:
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
        self._follow_the_cables()
        self._flush_replies()
        fds = {pty.master_fd: pty for pty in self.ptys if pty.present}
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
                    pass  # unplugged this very instant: the bytes go nowhere
        self.emulator.sync()
        self._flush_replies()

    def run(self) -> None:
        try:
            while not self._stopping:
                self.run_once()
        finally:
            self.close()


def serve(emulator: Emulator, links: dict[str, Path], announce: TextIO | None = None) -> int:
    """Run until SIGINT/SIGTERM; returns the exit status. `announce`: where to say what it serves."""
    server = PtyServer(emulator, links)
    if announce is not None:
        for pty in server.ptys:
            announce.write(f"wheelchair-sim serve: {pty.board} on {pty.link} -> {os.readlink(pty.link)}\n")
        announce.write("wheelchair-sim serve: 8N1, real time; Ctrl-C or SIGTERM stops it and removes the links\n")
        announce.flush()
    previous = {sig: signal.signal(sig, server.stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        server.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
