"""The PIC sonar board's behaviour, through real bytes: sweeps, SWEEP_SEQ, AGE, no echo and missing sensors."""

from __future__ import annotations

import math

import pytest

from firmware_protocol.frames import (
    ExceptionCode,
    ExceptionResponse,
    FunctionCode,
    ReadRequest,
    ReadResponse,
    Request,
    Response,
    WriteSingleRequest,
    decode_response,
    encode,
)
from firmware_protocol.registers import (
    PIC_BOARD_ID,
    PIC_HOLDING,
    PicInputs,
    PicStatus,
    decode_pic_inputs,
    read_pic_inputs_request,
    write_holding_request,
)
from sim_hw.pic import PicFirmware
from sim_hw.slave import ModbusSlave


class FakeSonars:
    """A stand-in for the world's sonars: a fixed range per channel; records every ranging."""

    def __init__(self, ranges: dict[int, float | None]) -> None:
        self.ranges = dict(ranges)
        self.dead: set[int] = set()
        self.calls: list[tuple[int, float]] = []
        self.bus_failing = False

    def sonar_range(self, channel: int, max_range_m: float) -> float | None:
        self.calls.append((channel, max_range_m))
        r = self.ranges.get(channel)
        return r if r is not None and r <= max_range_m else None

    def sensor_ok(self, channel: int) -> bool:
        return channel not in self.dead

    def bus_fault(self) -> bool:
        return self.bus_failing


class Bench:
    def __init__(self, sensor_count: int = 4, ranging_time_s: float = 0.065) -> None:
        self.plant = FakeSonars({0: 1.234, 1: None, 2: 2.5, 3: 0.4})
        self.board = PicFirmware(self.plant, sensor_count, ranging_time_s)
        self.slave = ModbusSlave(2, self.board)

    def transact(self, request: Request, t: float) -> Response:
        raw = self.slave.on_frame(encode(request), t)
        assert raw is not None
        return decode_response(raw, expect=request)

    def inputs(self, t: float) -> PicInputs:
        response = self.transact(read_pic_inputs_request(), t)
        assert isinstance(response, ReadResponse)
        return decode_pic_inputs(response.values)

    def write(self, name: str, value: int, t: float) -> Response:
        return self.transact(write_holding_request(2, PIC_HOLDING, name, value), t)


def _refused(response: Response, code: ExceptionCode) -> bool:
    return isinstance(response, ExceptionResponse) and response.code == code


def test_after_reset_nothing_measured_yet() -> None:
    bench = Bench()
    inputs = bench.inputs(0.0)
    assert (inputs.board_id, inputs.fw_version, inputs.sensor_count, inputs.sweep_seq) == (PIC_BOARD_ID, 0x0100, 4, 0)
    assert inputs.status == PicStatus.RANGING
    assert inputs.ranges_mm == (0xFFFF,) * 8
    assert inputs.ages_ms == (65535,) * 8
    assert bench.board.holding("ENABLE_MASK") == 0b1111


def test_fires_one_sensor_at_a_time_in_turn() -> None:
    bench = Bench()
    times = []
    while len(times) < 8:
        t = bench.board.next_event_time()
        times.append(t)
        bench.board.advance(t)
    assert times == pytest.approx([0.065 * (i + 1) for i in range(8)])
    assert [c for c, _ in bench.plant.calls] == [0, 1, 2, 3, 0, 1, 2, 3]
    assert all(m == pytest.approx(3.0) for _, m in bench.plant.calls)  # MAX_RANGE_MM reset value


def test_a_sweep_stores_ranges_and_counts() -> None:
    bench = Bench()
    assert bench.inputs(0.259).sweep_seq == 0
    inputs = bench.inputs(0.26)
    assert inputs.sweep_seq == 1
    assert inputs.ranges_mm[:4] == (1234, 0, 2500, 400)  # channel 1: no echo -> 0
    assert inputs.ranges_mm[4:] == (0xFFFF,) * 4  # not fitted
    assert bench.inputs(0.26 * 10 + 0.001).sweep_seq == 10


def test_age_counts_from_each_ranging_and_resets() -> None:
    bench = Bench()
    inputs = bench.inputs(0.3)  # rangings ended at 0.065, 0.13, 0.195, 0.26
    assert inputs.ages_ms[:4] == (235, 170, 105, 40)
    inputs = bench.inputs(0.36)  # channel 0 ranged again at 0.325
    assert inputs.ages_ms[:4] == (35, 230, 165, 100)
    assert inputs.ages_ms[4:] == (65535,) * 4


def test_age_saturates() -> None:
    bench = Bench(sensor_count=1, ranging_time_s=70.0)
    bench.board.advance(70.0)
    assert bench.inputs(70.0).ages_ms[0] == 0
    assert bench.inputs(139.0).ages_ms[0] == 65535  # 69 s since: saturated, and no new ranging yet


def test_no_echo_beyond_max_range_and_max_range_setting() -> None:
    bench = Bench()
    bench.plant.ranges[2] = 3.5
    assert bench.inputs(0.26).ranges_mm[2] == 0
    assert not isinstance(bench.write("MAX_RANGE_MM", 5000, 0.26), ExceptionResponse)
    assert bench.inputs(0.52).ranges_mm[2] == 3500
    assert bench.plant.calls[-1][1] == pytest.approx(5.0)


def test_a_dead_sensor_reads_missing_others_still_range() -> None:
    bench = Bench()
    bench.plant.dead.add(3)
    inputs = bench.inputs(0.26)
    assert inputs.ranges_mm[:4] == (1234, 0, 2500, 0xFFFF)
    assert inputs.sweep_seq == 1
    bench.plant.dead.clear()
    assert bench.inputs(0.52).ranges_mm[3] == 400


def test_disabling_a_sensor_reads_missing_and_skips_it() -> None:
    bench = Bench()
    bench.board.advance(0.26)
    assert not isinstance(bench.write("ENABLE_MASK", 0b1011, 0.26), ExceptionResponse)
    inputs = bench.inputs(0.26)
    assert inputs.ranges_mm[2] == 0xFFFF and inputs.ages_ms[2] == 65535
    bench.plant.calls.clear()
    bench.board.advance(0.26 + 3 * 0.065)
    assert [c for c, _ in bench.plant.calls] == [0, 1, 3]
    assert bench.inputs(0.26 + 3 * 0.065).sweep_seq == 2


def test_rewriting_the_same_mask_does_not_restart_the_sweep() -> None:
    bench = Bench()
    for i in range(1, 10):
        bench.write("ENABLE_MASK", 0b1111, i * 0.05)
    assert bench.inputs(0.5).sweep_seq == 1
    assert [c for c, _ in bench.plant.calls] == [0, 1, 2, 3, 0, 1, 2]


def test_nothing_enabled_stops_ranging() -> None:
    bench = Bench()
    bench.write("ENABLE_MASK", 0, 0.1)
    assert bench.board.next_event_time() == math.inf
    inputs = bench.inputs(5.0)
    assert PicStatus.RANGING not in inputs.status
    assert inputs.sweep_seq == 0
    assert inputs.ranges_mm == (0xFFFF,) * 8


@pytest.mark.parametrize(("name", "value"), [("ENABLE_MASK", 0b10000), ("MAX_RANGE_MM", 429), ("MAX_RANGE_MM", 11001), ("SRF08_GAIN", 32)])
def test_settings_out_of_range_are_refused(name: str, value: int) -> None:
    bench = Bench()
    register = PIC_HOLDING.by_name(name)
    assert _refused(bench.transact(WriteSingleRequest(2, register.address, value), 0.0), ExceptionCode.ILLEGAL_DATA_VALUE)
    assert bench.board.holding(name) == (0b1111 if name == "ENABLE_MASK" else register.reset)


def test_sweep_seq_wraps_at_16_bits() -> None:
    bench = Bench(sensor_count=1, ranging_time_s=1 / 1024)
    bench.board.advance(65537 / 1024)
    assert bench.inputs(65537 / 1024).sweep_seq == 1


def test_reserved_registers_read_zero_and_past_the_map_is_illegal_address() -> None:
    bench = Bench()
    response = bench.transact(ReadRequest(2, FunctionCode.READ_INPUT, 7, 9), 1.0)
    assert isinstance(response, ReadResponse) and response.values == (0,) * 9
    assert _refused(bench.transact(ReadRequest(2, FunctionCode.READ_INPUT, 31, 2), 1.0), ExceptionCode.ILLEGAL_DATA_ADDRESS)
    assert _refused(bench.transact(ReadRequest(2, FunctionCode.READ_HOLDING, 0x103, 1), 1.0), ExceptionCode.ILLEGAL_DATA_ADDRESS)


def test_tick_and_reset() -> None:
    bench = Bench()
    assert bench.inputs(1.5).tick_ms == 1500
    bench.write("MAX_RANGE_MM", 4000, 1.5)
    bench.board.reset(2.0)
    inputs = bench.inputs(2.06)
    assert (inputs.tick_ms, inputs.sweep_seq) == (60, 0)
    assert inputs.ranges_mm == (0xFFFF,) * 8
    assert bench.board.holding("MAX_RANGE_MM") == 3000
    assert bench.inputs(2.26).sweep_seq == 1


def test_bus_fault_status() -> None:
    bench = Bench()
    bench.plant.bus_failing = True
    assert PicStatus.BUS_FAULT in bench.inputs(0.1).status


def test_a_range_that_rounds_to_zero_still_reads_as_an_echo() -> None:
    bench = Bench()
    bench.plant.ranges[0] = 0.0003
    assert bench.inputs(0.07).ranges_mm[0] == 1


class EagerWorld:
    """The world's PicPlant without `sonar_ranging`: the board ranges eagerly, as a plain plant makes it."""

    def __init__(self, world: object) -> None:
        self.world = world

    def sonar_range(self, channel: int, max_range_m: float) -> float | None:
        return self.world.sonar_range(channel, max_range_m)  # type: ignore[attr-defined]

    def sensor_ok(self, channel: int) -> bool:
        return self.world.sensor_ok(channel)  # type: ignore[attr-defined]


def test_lazy_rangings_read_as_eager_ones_and_unread_ones_cost_no_geometry() -> None:
    from pathlib import Path

    from sim_hw.scenario import load_chair, load_scenario
    from sim_hw.world import World

    root = Path(__file__).resolve().parents[2]
    chair = load_chair(root / "config" / "chair.toml")
    scenario = load_scenario(root / "config" / "scenarios" / "paper-fig12.toml", chair)  # noisy sonars
    lazy_world, eager_world = World.from_scenario(scenario, chair), World.from_scenario(scenario, chair)
    queries = 0
    cone = lazy_world.sonars.true_echo

    def counted(*args: object, **kwargs: object) -> object:
        nonlocal queries
        queries += 1
        return cone(*args, **kwargs)  # type: ignore[arg-type]

    lazy_world.sonars.true_echo = counted  # type: ignore[method-assign]
    lazy, eager = PicFirmware(lazy_world, 4), PicFirmware(EagerWorld(eager_world), 4)
    reads = []
    t = 0.0
    for k in range(200):  # 4 s: the chair turns while the sonars fire
        t += 0.02
        for world in (lazy_world, eager_world):
            world.step(0.02, (0.1, 0.2))
        lazy.advance(t)
        eager.advance(t)
        if k % 50 == 49:  # the daemon reads about once a second
            reads.append(t)
            assert lazy.input_words(t) == eager.input_words(t)
    assert lazy.rangings == eager.rangings >= 60
    assert queries <= 4 * len(reads)  # only the latest ranging of each channel, when read
