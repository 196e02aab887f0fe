"""Where wheelchair-view listens: the `[view]` table of the daemon's config, and the `--listen` value."""

from __future__ import annotations

import ipaddress

from pydantic import BaseModel, ConfigDict, Field, field_validator

DEFAULT_LISTEN = "127.0.0.1:8405"


class ViewSettings(BaseModel):
    """The `[view]` table: the screen's address; listening beyond loopback is an explicit choice."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    listen: str = Field(default=DEFAULT_LISTEN, description="HOST:PORT the page is served on")
    allow_remote: bool = Field(
        default=False,
        description="allow a non-loopback listen address (anyone on that network sees the chair and can press stop)",
    )
    token_file: str | None = Field(default=None, description="where the token is written (default: the runtime dir)")

    @field_validator("listen")
    @classmethod
    def _listen(cls, value: str) -> str:
        parse_listen(value)
        return value


def parse_listen(value: str) -> tuple[str, int]:
    """HOST:PORT (an IPv6 host in brackets) -> (host, port); ValueError saying what is wrong."""
    host, sep, port_text = value.rpartition(":")
    if not sep or not host:
        raise ValueError(f"listen address {value!r} is not HOST:PORT")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"listen address {value!r}: port {port_text!r} is not a number") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"listen address {value!r}: port {port} is out of range 0-65535")
    return host, port


def is_loopback(host: str) -> bool:
    """Whether a listen host reaches only this machine (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
