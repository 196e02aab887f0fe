"""The mode machine's rules and the fault monitor, without boards (the system tests add them)."""

from __future__ import annotations

import pytest

from firmware_protocol.registers import Cb405Inputs, Cb405Status, Mode, PicInputs, PicStatus
from wheelchaird.modes import MODES, FaultMonitor, FaultSettings, ModeMachine, Observation
from wheelchaird.switch import HysteresisSwitch

FAR = (2.0, 2.0, 2.0)


def machine() -> ModeMachine:
    return ModeMachine(HysteresisSwitch(0.45, 0.55))


def driving(m: ModeMachine | None = None) -> ModeMachine:
    m = m or machine()
    ok, _ = m.request_goto(2.0, 0.0)
    assert ok
    return m


def test_starts_idle_and_idle_does_not_drive() -> None:
    m = machine()
    d = m.observe(Observation(distances_m=FAR))
    assert d.mode == "idle" and not d.drive


def test_goto_drives_and_switch_picks_avoid_with_hysteresis() -> None:
    m = driving()
    assert m.observe(Observation(distances_m=FAR)).mode == "seek"
    assert m.observe(Observation(distances_m=(2.0, 0.40, 2.0))).mode == "avoid"
    # between the thresholds the last one keeps driving
    assert m.observe(Observation(distances_m=(2.0, 0.50, 2.0))).mode == "avoid"
    assert m.observe(Observation(distances_m=(2.0, 0.56, 2.0))).mode == "seek"
    assert m.observe(Observation(distances_m=(2.0, 0.50, 2.0))).mode == "seek"
    assert m.observe(Observation(distances_m=FAR)).drive


def test_arrival_clears_the_goal_and_stops_driving() -> None:
    m = driving()
    d = m.observe(Observation(distances_m=FAR, arrived=True))
    assert d.mode == "arrived" and not d.drive and m.goal is None
    # a new goal from arrived
    assert m.request_goto(1.0, 1.0)[0] and m.mode == "seek"


@pytest.mark.parametrize("start", ["idle", "seek", "avoid", "arrived", "stopped", "fault"])
def test_joystick_wins_from_any_state(start: str) -> None:
    m = reach(start)
    d = m.observe(Observation(manual_active=True, joystick_deflected=True, distances_m=FAR))
    assert d.mode == "manual" and not d.drive


def reach(state: str) -> ModeMachine:
    m = machine()
    if state in ("seek", "avoid", "arrived"):
        driving(m)
        if state == "avoid":
            m.observe(Observation(distances_m=(0.3, 0.3, 0.3)))
        if state == "arrived":
            m.observe(Observation(arrived=True))
    elif state == "stopped":
        m.request_stop()
    elif state == "fault":
        m.observe(Observation(faults=["pic not answering"]))
    assert m.mode == state
    return m


def test_manual_never_ends_by_itself() -> None:
    m = driving()
    m.observe(Observation(manual_active=True, joystick_deflected=True))
    # the joystick is released; the board stays in MANUAL until MODE is written
    for _ in range(5):
        assert m.observe(Observation(manual_active=True, distances_m=FAR)).mode == "manual"
    # even if the board reported it left MANUAL, the daemon waits for resume
    for _ in range(3):
        assert m.observe(Observation(distances_m=FAR)).mode == "manual"


def test_resume_needs_the_joystick_centred() -> None:
    m = driving()
    m.observe(Observation(manual_active=True, joystick_deflected=True))
    ok, why = m.request_resume(Observation(manual_active=True, joystick_deflected=True))
    assert not ok and "joystick" in why and m.mode == "manual"
    ok, _ = m.request_resume(Observation(manual_active=True, joystick_deflected=False))
    assert ok and m.mode == "seek"  # the goal is kept


def test_resume_without_goal_goes_idle() -> None:
    m = machine()
    m.request_manual()
    assert m.mode == "manual"
    assert m.request_resume(Observation())[0]
    assert m.mode == "idle"


def test_fault_is_latched_until_resume_with_health() -> None:
    m = driving()
    d = m.observe(Observation(faults=["pic not answering (2 transactions in a row)"]))
    assert d.mode == "fault" and not d.drive and "pic" in (d.reason or "")
    # the board comes back: still fault
    for _ in range(3):
        assert m.observe(Observation(distances_m=FAR)).mode == "fault"
    # resume is refused while a fault is present, granted once healthy
    ok, why = m.request_resume(Observation(faults=["sonar 1 stale (age 3000 ms)"]))
    assert not ok and "stale" in why
    assert m.request_resume(Observation(distances_m=FAR))[0]
    assert m.mode == "seek"


def test_goto_refused_in_fault_and_stopped() -> None:
    m = reach("fault")
    assert not m.request_goto(1.0, 1.0)[0]
    m = reach("stopped")
    assert not m.request_goto(1.0, 1.0)[0]


def test_estop_stops_and_needs_resume_after_release() -> None:
    m = driving()
    d = m.observe(Observation(estop=True))
    assert d.mode == "stopped" and d.reason == "estop"
    assert not m.request_resume(Observation(estop=True))[0]
    assert m.observe(Observation(distances_m=FAR)).mode == "stopped"
    assert m.request_resume(Observation(distances_m=FAR))[0]


def test_cb405_silence_below_n_keeps_mode_but_no_drive_then_faults() -> None:
    m = driving()
    d = m.observe(Observation(cb405_read=False, degraded=True))
    assert d.mode == "seek" and not d.drive
    d = m.observe(Observation(cb405_read=False, cb405_failed_out=True, degraded=True,
                              faults=["cb405 not answering (2 transactions in a row)"]))
    assert d.mode == "fault" and "cb405" in (d.reason or "")


def test_degraded_cycle_does_not_drive() -> None:
    m = driving()
    assert not m.observe(Observation(degraded=True, distances_m=FAR)).drive
    assert m.observe(Observation(distances_m=FAR)).drive


def test_user_stop_refused_while_joystick_deflected() -> None:
    m = driving()
    m.observe(Observation(manual_active=True, joystick_deflected=True))
    ok, _ = m.request_stop()
    assert not ok and m.mode == "manual"
    m.observe(Observation(manual_active=True))
    assert m.request_stop()[0] and m.mode == "stopped"


def test_fail_from_exception() -> None:
    m = driving()
    d = m.fail("cycle raised ZeroDivisionError")
    assert d.mode == "fault" and not d.drive


def test_only_seek_and_avoid_drive() -> None:
    for state in ("idle", "seek", "avoid", "arrived", "stopped", "fault"):
        m = reach(state)
        m.last_obs = Observation()
        assert m.driving == (state in ("seek", "avoid"))
    assert set(MODES) == {"idle", "seek", "avoid", "arrived", "manual", "stopped", "fault"}


# ---- the fault monitor -------------------------------------------------------------

def cb405(status: Cb405Status = Cb405Status.MOTORS_ENABLED) -> Cb405Inputs:
    return Cb405Inputs(0xCB05, 0x100, status, 0, 0, 0, 0, 0, 24000, 0, Mode.AUTO)


def pic(seq: int, ages: tuple[int, ...] = (100, 100, 100, 100), ranges: tuple[int, ...] = (900, 900, 900, 900),
        status: PicStatus = PicStatus.RANGING) -> PicInputs:
    return PicInputs(0x0877, 0x100, status, 4, seq, 0, ranges + (0xFFFF,) * 4, ages + (65535,) * 4)


def monitor(**kw: float) -> FaultMonitor:
    return FaultMonitor(FaultSettings(**kw), sensor_count=4)


def test_monitor_healthy() -> None:
    mon = monitor()
    for seq in range(5):
        assert mon.check(cb405(), pic(seq), driving=True) == ([], False)


def test_monitor_counts_failures_in_a_row() -> None:
    mon = monitor(max_consecutive_failures=3)
    assert not mon.link_result("pic", False)
    assert mon.check(cb405(), None, True) == ([], True)
    assert not mon.link_result("pic", False)
    assert mon.link_result("pic", False)
    reasons, degraded = mon.check(cb405(), None, True)
    assert degraded and reasons and "pic not answering" in reasons[0]
    mon.link_result("pic", True)
    assert not mon.failed_out("pic")


def test_monitor_sweep_stall() -> None:
    mon = monitor(sweep_stall_cycles=2)
    assert mon.check(cb405(), pic(7), True)[0] == []
    assert mon.check(cb405(), pic(7), True)[0] == []
    reasons = mon.check(cb405(), pic(7), True)[0]
    assert any("stalled" in r for r in reasons)
    assert mon.check(cb405(), pic(8), True)[0] == []


def test_monitor_stale_age_and_missing_sensor() -> None:
    mon = monitor(sonar_max_age_s=1.0)
    reasons = mon.check(cb405(), pic(1, ages=(100, 1500, 100, 100)), True)[0]
    assert reasons == ["sonar 1 stale (age 1500 ms)"]
    reasons = mon.check(cb405(), pic(2, ranges=(900, 900, 0xFFFF, 900)), True)[0]
    assert reasons == ["sonar 2 missing or faulted"]
    # 0 is "no echo", not a fault
    assert mon.check(cb405(), pic(3, ranges=(0, 0, 0, 0)), True)[0] == []


def test_monitor_watchdog_only_matters_while_driving() -> None:
    mon = monitor()
    tripped = cb405(Cb405Status.WATCHDOG_TRIPPED)
    assert mon.check(tripped, pic(1), driving=False)[0] == []
    assert mon.check(tripped, pic(2), driving=True)[0] == ["cb405 watchdog tripped"]


def test_monitor_bus_fault() -> None:
    reasons = monitor().check(cb405(), pic(1, status=PicStatus.BUS_FAULT), True)[0]
    assert reasons == ["pic sonar bus fault"]
