"""The PIC16F877 sonar board's firmware, emulated: fires the enabled rangers one at a time, keeps the
latest range and its age, counts sweeps. A time-driven state machine: time is passed in, the world is
read through a PicPlant at the instant each ranging completes.

Choices the spec leaves to the firmware:
- A sweep fires the enabled channels in increasing order, back to back, each taking ranging_time_s;
  SWEEP_SEQ +1 when the last one of the sweep completes. Writing a different ENABLE_MASK restarts the sweep at once.
- RANGE_i: mm (rounded, at least 1), 0 = no echo within MAX_RANGE_MM, 0xFFFF = not fitted, disabled or
  faulted (plant.sensor_ok false at the ranging). AGE_i counts from the end of the last ranging of i,
  saturating at 65535; it reads 65535 for a channel never ranged or disabled.
- A plant may offer `sonar_ranging(channel, max_range_m)`, a ranging whose `.value()` is computed
  when first asked for (the world's is): the board keeps it and converts it to RANGE_i when the
  register is read, so a reading overwritten unread costs nothing. Without it, `sonar_range` is
  called at the end of each ranging. A plant that also offers `resolve_rangings(rangings)` gets
  the readings pending at a read in one call (the world computes their cones in one batch).
- ENABLE_MASK may only enable fitted channels (else 0x03). STATUS.RANGING is set while any channel is
  enabled; STATUS.BUS_FAULT follows the plant's optional `bus_fault()`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from firmware_protocol.errors import RegisterError
from firmware_protocol.frames import ExceptionCode
from firmware_protocol.registers import (
    AGE_MAX_MS,
    FW_VERSION,
    PIC_BOARD_ID,
    PIC_CHANNELS,
    PIC_HOLDING,
    PIC_INPUTS,
    RANGE_MISSING,
    PicInputs,
    PicStatus,
    encode_pic_inputs,
    range_mm,
)
from sim_hw.plant import PicPlant
from sim_hw.slave import RegisterBoard

SRF08_RANGING_S = 0.065
_RANGING, _BUS_FAULT = int(PicStatus.RANGING), int(PicStatus.BUS_FAULT)


class PicFirmware(RegisterBoard):
    """The sonar board with `sensor_count` channels fitted (1..8)."""

    inputs_map = PIC_INPUTS
    holding_map = PIC_HOLDING

    def __init__(self, plant: PicPlant, sensor_count: int, ranging_time_s: float = SRF08_RANGING_S, *, t0: float = 0.0) -> None:
        if not (isinstance(sensor_count, int) and 1 <= sensor_count <= PIC_CHANNELS):
            raise ValueError(f"pic: sensor_count must be 1..{PIC_CHANNELS}, got {sensor_count!r}")
        if not (math.isfinite(ranging_time_s) and ranging_time_s > 0):
            raise ValueError(f"pic: ranging_time_s must be > 0, got {ranging_time_s!r}")
        self.plant = plant
        self.sensor_count = sensor_count
        self.ranging_time_s = float(ranging_time_s)
        self.fitted_mask = (1 << sensor_count) - 1
        self.rangings = 0  # rangings completed since construction (all resets)
        self.resets = 0
        self.reset(t0)
        self.resets = 0

    def reset(self, t: float) -> None:
        """Power cycle at `t`: registers to reset values, all fitted channels enabled, a new sweep."""
        self.resets += 1
        self._t = float(t)
        self._t_reset = float(t)
        self._holding: dict[str, int] = PIC_HOLDING.reset_values()
        self._holding["ENABLE_MASK"] = self.fitted_mask
        self._ranges = [RANGE_MISSING] * PIC_CHANNELS
        # A channel's latest ranging not yet converted to RANGE_i: (ranging, MAX_RANGE_MM at its end).
        self._pending: list[tuple[Any, int] | None] = [None] * PIC_CHANNELS
        self._measured_at: list[float | None] = [None] * PIC_CHANNELS
        self._sweep_seq = 0
        self._start_sweep(self._t)

    @property
    def time(self) -> float:
        """The board's time: the last `t` it was advanced to."""
        return self._t

    @property
    def sweep_seq(self) -> int:
        """SWEEP_SEQ now."""
        return self._sweep_seq

    @property
    def channel(self) -> int | None:
        """The channel ranging now, or None when every channel is disabled."""
        return self._channel

    def holding(self, name: str) -> int:
        """A holding register's value by name."""
        PIC_HOLDING.by_name(name)
        return self._holding[name]

    # ------------------------------------------------------------------ time
    def _enabled(self) -> list[int]:
        mask = self._holding["ENABLE_MASK"] & self.fitted_mask
        return [i for i in range(PIC_CHANNELS) if mask >> i & 1]

    def _start_sweep(self, t: float) -> None:
        self._sweep = self._enabled()
        self._index = 0
        self._start_ranging(t)

    def _start_ranging(self, t: float) -> None:
        if self._sweep:
            self._channel: int | None = self._sweep[self._index]
            self._ranging_end = t + self.ranging_time_s
        else:
            self._channel = None
            self._ranging_end = math.inf

    def advance(self, t: float) -> None:
        """Run the board to `t`, completing every ranging due by then (each reads the plant as it is
        now: the emulator stops the world at next_event_time() first)."""
        t = float(t)
        while self._ranging_end <= t:
            end = self._ranging_end
            self._complete(end)
            self._index += 1
            if self._index >= len(self._sweep):
                self._sweep_seq = (self._sweep_seq + 1) & 0xFFFF
                self._sweep = self._enabled()
                self._index = 0
            self._start_ranging(end)
        self._t = max(self._t, t)

    def next_event_time(self) -> float:
        """When the current ranging completes; math.inf when nothing is enabled."""
        return self._ranging_end

    def _complete(self, t: float) -> None:
        channel = self._channel
        assert channel is not None
        self.rangings += 1
        self._pending[channel] = None
        max_mm = self._holding["MAX_RANGE_MM"]
        if self.plant.sensor_ok(channel):
            lazy = getattr(self.plant, "sonar_ranging", None)
            if lazy is not None:
                self._pending[channel] = (lazy(channel, max_mm / 1000.0), max_mm)
            else:
                self._ranges[channel] = range_mm(self.plant.sonar_range(channel, max_mm / 1000.0), max_mm)
        else:
            self._ranges[channel] = RANGE_MISSING
        self._measured_at[channel] = t

    # ------------------------------------------------------------------ registers
    def status(self) -> PicStatus:
        """The STATUS bits now."""
        bits = _RANGING if self._channel is not None else 0  # plain ints, one PicStatus at the end
        bus_fault = getattr(self.plant, "bus_fault", None)
        if bus_fault is not None and bus_fault():
            bits |= _BUS_FAULT
        return PicStatus(bits)

    def _range(self, channel: int) -> int:
        """RANGE_i: the latest ranging, converted now if it was left pending."""
        pending = self._pending[channel]
        if pending is not None:
            ranging, max_mm = pending
            self._ranges[channel] = range_mm(ranging.value(), max_mm)
            self._pending[channel] = None
        return self._ranges[channel]

    def _age_ms(self, channel: int) -> int:
        at = self._measured_at[channel]
        if at is None:
            return AGE_MAX_MS
        return min(AGE_MAX_MS, int(math.floor((self._t - at) * 1000.0 + 1e-6)))

    def input_words(self, t: float) -> list[int]:
        """Input registers 0..31 now (the list's index is the address)."""
        enabled = self._holding["ENABLE_MASK"] & self.fitted_mask
        resolve = getattr(self.plant, "resolve_rangings", None)
        if resolve is not None:
            pending = [entry[0] for i, entry in enumerate(self._pending) if entry is not None and enabled >> i & 1]
            if len(pending) > 1:
                resolve(pending)  # one batch of geometry instead of one query each
        ranges = []
        ages = []
        now = self._t
        for i in range(PIC_CHANNELS):
            if enabled >> i & 1:
                ranges.append(self._range(i))
                at = self._measured_at[i]  # _age_ms, inline
                ages.append(AGE_MAX_MS if at is None else min(AGE_MAX_MS, int(math.floor((now - at) * 1000.0 + 1e-6))))
            else:
                ranges.append(RANGE_MISSING)
                ages.append(AGE_MAX_MS)
        inputs = PicInputs(
            board_id=PIC_BOARD_ID,
            fw_version=FW_VERSION,
            status=self.status(),
            sensor_count=self.sensor_count,
            sweep_seq=self._sweep_seq,
            tick_ms=int(math.floor((now - self._t_reset) * 1000.0 + 1e-6)),
            ranges_mm=tuple(ranges),
            ages_ms=tuple(ages),
        )
        return encode_pic_inputs(inputs)

    def holding_words(self) -> Mapping[int, int]:
        """Holding registers 0x100..0x102."""
        return {reg.address: self._holding[reg.name] for reg in PIC_HOLDING}

    def write_holding(self, values: dict[str, int], t: float) -> None:
        """Apply a validated write; ENABLE_MASK may only name fitted channels and restarts the sweep."""
        mask = values.get("ENABLE_MASK")
        if mask is not None and mask & ~self.fitted_mask:
            raise RegisterError(
                f"pic: ENABLE_MASK 0x{mask:02X} enables channels not fitted (fitted 0x{self.fitted_mask:02X})",
                ExceptionCode.ILLEGAL_DATA_VALUE,
            )
        changed = mask is not None and mask != self._holding["ENABLE_MASK"]
        self._holding.update(values)
        if changed:
            for i in range(PIC_CHANNELS):
                if not mask >> i & 1:
                    self._ranges[i] = RANGE_MISSING
                    self._pending[i] = None
                    self._measured_at[i] = None
            self._start_sweep(t)
