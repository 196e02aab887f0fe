"""Running emulators by name, so that `sim://cb405?emulator=NAME` finds the one it should open."""

from __future__ import annotations

from typing import Any

DEFAULT_NAME = "default"

_running: dict[str, Any] = {}


class EmulatorNotRunning(LookupError):
    """No emulator is registered under the name a sim:// URL asked for."""


def register(name: str, emulator: Any, *, replace: bool = False) -> None:
    """Make `emulator` reachable as `sim://<board>?emulator=<name>`."""
    if not name:
        raise ValueError("emulator name must not be empty")
    current = _running.get(name)
    if current is not None and current is not emulator and not replace:
        raise ValueError(f"an emulator is already registered as {name!r} (pass replace=True)")
    _running[name] = emulator


def unregister(name: str, emulator: Any | None = None) -> None:
    """Forget `name` (only if it is still `emulator`, when given)."""
    if emulator is None or _running.get(name) is emulator:
        _running.pop(name, None)


def lookup(name: str = DEFAULT_NAME) -> Any:
    try:
        return _running[name]
    except KeyError:
        known = ", ".join(sorted(_running)) or "none"
        raise EmulatorNotRunning(f"no emulator registered as {name!r} (running: {known})") from None


def names() -> list[str]:
    return sorted(_running)
