"""pyserial's sim:// ports: `serial.serial_for_url("sim://cb405")` opens an emulated board's line.

URL: `sim://cb405` or `sim://pic`, optionally `?emulator=NAME` (default
"default") to pick one of the emulators registered in this process. The
port's baud rate, parity, byte size and stop bits are the line's wire timing.
`write()` puts bytes on the line at the emulator's now; `read(n)` advances the
emulator (lock-step: virtual time jumps; real time: it waits) until n bytes
are there or the port's timeout has passed. While the line is unplugged, and
after it was (until the port is closed and opened again), every call raises
`serial.SerialException`, as a vanished USB adapter does.
"""

from __future__ import annotations

import urllib.parse
from typing import Any

from serial.serialutil import PortNotOpenError, SerialBase, SerialException, to_bytes

from sim_hw import registry

_USAGE = 'expected "sim://cb405" or "sim://pic", optionally "?emulator=NAME"'


def _reset_input(emulator: Any, line: Any) -> None:
    emulator.sync()
    line.reset_input()


def parse_url(url: str) -> tuple[str, str]:
    """(board, emulator name) of a sim:// URL; SerialException if it is not one."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme != "sim":
        raise SerialException(f"{_USAGE}, got {url!r}")
    board = (parts.netloc or parts.path).strip("/")
    if board not in ("cb405", "pic"):
        raise SerialException(f"{_USAGE}: unknown board {board!r} in {url!r}")
    name = registry.DEFAULT_NAME
    for option, values in urllib.parse.parse_qs(parts.query, keep_blank_values=True).items():
        if option == "emulator" and values and values[0]:
            name = values[0]
        else:
            raise SerialException(f"{_USAGE}: unknown option {option!r} in {url!r}")
    return board, name


class Serial(SerialBase):
    """One emulated board's port."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._emulator: Any = None
        self._board = ""
        self._line: Any = None  # the emulator's line of this board (the same object while the emulator lives)
        self._dead: str | None = None
        self._checked_s = 0.0
        super().__init__(*args, **kwargs)

    # ----- open / close / settings
    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        board, name = parse_url(self.portstr)
        try:
            emulator = registry.lookup(name)
        except registry.EmulatorNotRunning as exc:
            raise SerialException(f"{self.portstr}: {exc}") from None
        t = emulator.sync()
        if emulator.line(board).unplugged(t):
            raise SerialException(f"could not open port {self.portstr}: unplugged")
        self._emulator, self._board, self._dead, self._checked_s = emulator, board, None, t
        self._line = emulator.line(board)
        self.is_open = True
        self._reconfigure_port()
        emulator.line(board).reset_input()

    def close(self) -> None:
        self.is_open = False
        self._emulator = None
        self._line = None
        self._dead = None

    def _reconfigure_port(self) -> None:
        if self._emulator is None:
            return
        try:
            line = self._emulator.line(self._board)
            wanted = (int(self._baudrate), str(self._parity), int(self._bytesize), float(self._stopbits))
            now = line.settings
            if (now.baudrate, now.parity, now.bytesize, float(now.stopbits)) != wanted:
                line.configure(baudrate=wanted[0], parity=wanted[1], bytesize=wanted[2], stopbits=wanted[3])
        except ValueError as exc:
            raise SerialException(f"{self.portstr}: {exc}") from exc

    # A timeout is no line setting: SerialBase's setter would reconfigure the port at every read the link
    # makes; this one checks the value the same way and only keeps it.
    @property
    def timeout(self) -> float | None:
        return self._timeout

    @timeout.setter
    def timeout(self, timeout: float | None) -> None:
        if timeout is not None:
            try:
                timeout + 1
            except TypeError:
                raise ValueError(f"Not a valid timeout: {timeout!r}") from None
            if timeout < 0:
                raise ValueError(f"Not a valid timeout: {timeout!r}")
        self._timeout = timeout

    def from_url(self, url: str) -> str:
        parse_url(url)
        return url

    # ----- the checks every call makes
    def _alive(self) -> Any:
        if not self.is_open:
            raise PortNotOpenError()
        if self._dead is not None:
            raise SerialException(self._dead)
        emulator = self._emulator
        if emulator.closed:
            self._dead = f"{self.portstr}: the emulator has shut down"
            raise SerialException(self._dead)
        return emulator

    def _call(self, fn: Any, *args: Any) -> Any:
        """`fn(emulator, *args)` after the checks (`fn` a function, or the name of an emulator method: no
        closure made per call); a SerialException on the way kills the port."""
        emulator = self._alive()
        try:
            t = emulator.sync()
            line = self._line
            if line.faults and line.unplugged_between(self._checked_s, t):
                raise SerialException("unplugged")
            result = getattr(emulator, fn)(*args) if fn.__class__ is str else fn(emulator, *args)
            self._checked_s = t
            return result
        except SerialException as exc:
            self._dead = f"{self.portstr}: device disconnected ({exc})"
            raise SerialException(self._dead) from exc

    # ----- data
    @property
    def in_waiting(self) -> int:
        return self._call("port_in_waiting", self._board)

    def read(self, size: int = 1) -> bytes:
        if size <= 0:
            self._alive()
            return b""
        return self._call("port_read", self._board, size, self._timeout)

    def write(self, data: Any) -> int | None:
        payload = to_bytes(data)
        return self._call("port_write", self._board, payload)

    def reset_input_buffer(self) -> None:
        self._call(_reset_input, self._line)

    def reset_output_buffer(self) -> None:
        self._call(lambda e: e.line(self._board).reset_output(e.sync()))

    @property
    def out_waiting(self) -> int:
        return self._call(lambda e: e.line(self._board).out_waiting(e.sync()))

    def flush(self) -> None:
        """Wait until everything written has left the transmitter (lock-step: time advances)."""
        def drain(e: Any) -> None:
            line = e.line(self._board)
            t = e.sync()
            while line.out_waiting(t):
                if line.master_tx_free_s <= t:  # never spin at one instant: the line says it is done
                    raise SerialException(f"sim://{self._board}: flush cannot move time past t = {t!r} s")
                e.advance_to(line.master_tx_free_s)
                t = e.now()

        self._call(drain)

    # ----- modem lines: nothing to do on an emulated RS232 line
    def _update_break_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        self._alive()
        return True

    @property
    def dsr(self) -> bool:
        self._alive()
        return True

    @property
    def ri(self) -> bool:
        self._alive()
        return False

    @property
    def cd(self) -> bool:
        self._alive()
        return True
