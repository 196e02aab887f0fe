"""What the emulated boards sense of the physical world: the small interfaces the world implements.

The boards' firmware only reads through these; the world (sim_hw.world) implements them structurally,
and tests use tiny fakes. Each call answers for the instant the board is at: the emulator advances the
world to a board's event time before advancing the board.
"""

from __future__ import annotations

from typing import Protocol


class Cb405Plant(Protocol):
    """The motion board's inputs: encoders, joystick, emergency stop, battery, power module."""

    def encoder_counts(self) -> tuple[int, int]:
        """Cumulative (left, right) counts since the world began, unbounded ints; the board wraps to i32."""
        ...

    def joystick(self) -> tuple[float, float]:
        """Deflection (x right, y forward), each -1..1."""
        ...

    def estop_pressed(self) -> bool:
        """Whether the emergency-stop button is pressed."""
        ...

    def battery_mv(self) -> int:
        """Battery voltage in mV (24 V system)."""
        ...

    def motor_fault(self) -> bool:
        """Whether the power module reports a fault."""
        ...


class PicPlant(Protocol):
    """The sonar board's inputs: one ranging of one channel, and whether that channel works.

    A plant may also offer `bus_fault() -> bool` (the SRF08s' I2C bus is failing); the PIC then
    raises STATUS.BUS_FAULT. Without it the bus is taken to be healthy.
    """

    def sonar_range(self, channel: int, max_range_m: float) -> float | None:
        """One ranging now: metres to the nearest echo, None = no echo within max_range_m."""
        ...

    def sensor_ok(self, channel: int) -> bool:
        """False when the channel's sensor is dead or faulted (the PIC reports 0xFFFF)."""
        ...
