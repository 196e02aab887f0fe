"""A governor whose `apply` notes the ramp's starting command (`previous`) at every call."""

from __future__ import annotations

from wheelchaird.governor import Governor, GovernorResult


def ramp_starts(governor: Governor) -> list[tuple[float, float]]:
    """From now on, each `governor.apply` appends the `previous` it starts from (its `moving`, if
    given) to the list returned.

    Also sets `previous` to rest, as `Governor._zero` leaves it after refusing a cycle's wish."""
    seen: list[tuple[float, float]] = []
    real_apply = governor.apply

    def spy(*args: object, moving: tuple[float, float] | None = None, **kw: object) -> GovernorResult:
        if moving is not None:
            governor.reset(*moving)  # what `apply` does first with `moving`: then the ramp starts there
        seen.append(governor.previous)
        return real_apply(*args, **kw)  # type: ignore[arg-type]

    governor.previous = (0.0, 0.0)
    governor.apply = spy  # type: ignore[method-assign]
    return seen
