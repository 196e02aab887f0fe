"""The evaluation's one reading of the wall clock: when a report was made (metadata, never control)."""

from __future__ import annotations

from datetime import datetime, timezone

__all__ = ["utc_now_iso"]


def utc_now_iso() -> str:
    """Now, UTC, to the second: `2026-12-12T13:45:00Z`."""
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
