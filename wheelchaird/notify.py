"""sd_notify for systemd's Type=notify: READY, WATCHDOG, STOPPING, STATUS over $NOTIFY_SOCKET.

The protocol (sd_notify(3)): newline-separated `KEY=VALUE` assignments in one
datagram to the AF_UNIX socket named by $NOTIFY_SOCKET; a leading '@' means
the abstract namespace (a NUL byte). Outside systemd the variable is unset and
every call is a no-op, so the daemon calls these unconditionally.

How the daemon uses it: `ready()` once the boards answered with the right
BOARD_ID/FW_VERSION and were put in MODE = STOP; `watchdog()` after each
healthy cycle, at least every `watchdog_interval() / 2` seconds; `status(text)`
on a mode change; `stopping()` on SIGTERM.

"Healthy" means the daemon's own machinery works: the cycle ran to its end
and wrote its command (a zero one in `fault` counts), the control thread is
alive. A lost board is not unhealthy in this sense: it is a state the daemon
handles itself (zero command, `fault`, re-open in the background, a reason
in `status`); a systemd restart would only lose that state and, with the
start checks failing, end in the unit's start limit. So the watchdog catches
a hung or broken daemon, and the boards' own watchdogs stop the motors.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping


class Notifier:
    """Sends sd_notify messages; does nothing when not started by systemd with Type=notify."""

    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        self._address = _address(env.get("NOTIFY_SOCKET", ""))
        self._watchdog_s = _watchdog_seconds(env)
        self.sent = 0

    @property
    def enabled(self) -> bool:
        return self._address is not None

    def watchdog_interval(self) -> float | None:
        """WatchdogSec in seconds when systemd's watchdog is on for this process, else None."""
        return self._watchdog_s

    def notify(self, **fields: str | int) -> bool:
        """Send `KEY=VALUE` fields in one datagram; True when sent, False when disabled or failed."""
        if self._address is None:
            return False
        message = "\n".join(f"{key}={value}" for key, value in fields.items())
        if any("\n" in str(value) for value in fields.values()):
            raise ValueError("sd_notify values must be single lines")
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
                sock.connect(self._address)
                sock.sendall(message.encode("utf-8"))
        except OSError:
            return False  # never let supervision trouble stop the daemon's own safety logic
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        fields: dict[str, str | int] = {"READY": 1}
        if status is not None:
            fields["STATUS"] = status
        return self.notify(**fields)

    def watchdog(self) -> bool:
        return self.notify(WATCHDOG=1)

    def stopping(self, status: str | None = None) -> bool:
        fields: dict[str, str | int] = {"STOPPING": 1}
        if status is not None:
            fields["STATUS"] = status
        return self.notify(**fields)

    def status(self, text: str) -> bool:
        return self.notify(STATUS=text)


def _address(value: str) -> str | bytes | None:
    if not value:
        return None
    if value.startswith("@"):
        return b"\0" + value[1:].encode()
    if value.startswith("/"):
        return value
    return None  # sd_notify ignores other forms too (vsock is not used here)


def _watchdog_seconds(env: Mapping[str, str]) -> float | None:
    try:
        usec = int(env.get("WATCHDOG_USEC", ""))
    except ValueError:
        return None
    pid = env.get("WATCHDOG_PID")
    if pid is not None and pid.strip() != str(os.getpid()):
        return None  # meant for another process (inherited environment)
    return usec / 1e6 if usec > 0 else None
