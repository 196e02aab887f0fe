"""The token that moving requests (goto, pose, resume) need: random, written 0640 at start, compared in constant time."""

from __future__ import annotations

import hmac
import os
import secrets
from pathlib import Path

TOKEN_NAME = "token"


def default_token_path() -> Path:
    """`$RUNTIME_DIRECTORY/token` under systemd (RuntimeDirectory=wheelchair-view), else the user's runtime dir."""
    runtime = os.environ.get("RUNTIME_DIRECTORY")
    if runtime:
        return Path(runtime.split(":")[0]) / TOKEN_NAME
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg:
        return Path(xdg) / "wheelchair-view" / TOKEN_NAME
    return Path("/run/wheelchair-view") / TOKEN_NAME if os.geteuid() == 0 else Path(
        f"/tmp/wheelchair-view-{os.geteuid()}"
    ) / TOKEN_NAME


def write_token(path: Path) -> str:
    """A new token written to `path` with mode 0640 (owner and group: the `wheelchair` group reads it).

    The file is created under a temporary name with its final mode and then
    renamed into place, so it is never readable with looser permissions.
    """
    token = secrets.token_urlsafe(24)
    path.parent.mkdir(mode=0o750, parents=True, exist_ok=True)
    temporary = path.with_name(path.name + f".{os.getpid()}~")
    fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
    try:
        os.fchmod(fd, 0o640)
        os.write(fd, (token + "\n").encode())
    finally:
        os.close(fd)
    os.replace(temporary, path)
    return token


def matches(given: str | None, token: str) -> bool:
    """Whether a request's token is the one (constant-time comparison)."""
    return given is not None and hmac.compare_digest(given.encode(), token.encode())
