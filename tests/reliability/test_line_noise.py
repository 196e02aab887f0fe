"""Line noise: 1 % of the bytes on both serial lines hit, the whole run (config/scenarios/faults/line-noise/).

The chair must still reach its goal with no collision (retries absorb the noise), the CB405 must
never apply a setpoint pair the daemon did not send (each applied (CMD_SEQ, left, right) is one the
daemon wrote to its port, recorded at the master's end of the line before the noise), and the link
must report itself degraded while it retries.

A PIC read is 77 bytes on the wire (8 out, 69 back): at 1 % a try fails about half the time, so the
run uses the config's largest retry count (5). The shipped defaults carry it too (they once could
not: retries = 1 failed the start checks; see config/wheelchaird.toml for the budget).
"""

from __future__ import annotations

from pathlib import Path

from sim_hw.emulator import Emulator
from tests.reliability.harness import FAULT_SCENARIOS, HELD, Supervised, daemon_config
from wheelchaird.config import DaemonConfig

ROOT = Path(__file__).resolve().parents[2]
NOISE = FAULT_SCENARIOS / "line-noise" / "both-lines-1pct.toml"
LIMIT_S = 280.0


def _with_retries(config: DaemonConfig, retries: int) -> DaemonConfig:
    boards = config.boards.model_copy(update={
        "cb405": config.boards.cb405.model_copy(update={"retries": retries}),
        "pic": config.boards.pic.model_copy(update={"retries": retries}),
    })
    return config.model_copy(update={"boards": boards})


def _drive(s: Supervised) -> None:
    assert s.control("goto", x=s.goal[0], y=s.goal[1])["ok"]
    while s.emulator.now() < LIMIT_S and not s.emulator.collided:
        step = s.step()
        if step.mode == "arrived" or step.mode in HELD:
            return


def test_one_percent_noise_on_both_lines_never_applies_a_wrong_command_and_the_chair_arrives() -> None:
    with Supervised(NOISE, _with_retries(daemon_config(), 5)) as s:
        _drive(s)
        last = s.steps[-1]
        assert not s.emulator.collided, f"collision at t = {s.emulator.collision_at_s}"
        assert last.mode == "arrived", f"ended {last.mode} ({last.reason}) at t = {last.t:.1f}"
        # the noise was real, and on both lines
        corrupted = {name: sum(getattr(f, "corrupted_bytes", 0) for f in s.emulator.line(name).faults)
                     for name in ("cb405", "pic")}
        assert all(n > 0 for n in corrupted.values()), corrupted
        # no wrong command, ever: every pair the firmware applied is one the daemon sent
        sent = s.sent_set()
        applied = [a for step in s.steps for a in step.applied]
        assert applied, "the CB405 applied nothing: the test would prove nothing"
        wrong = [a for a in applied if (a[1], a[2], a[3]) not in sent]
        assert not wrong, f"the CB405 applied setpoints the daemon never sent: {wrong[:5]}"
        # the retries absorbed it, and the link said so
        for name, client in (("cb405", s.daemon.cb405), ("pic", s.daemon.pic)):
            counters = client.link.counters
            assert counters.retries > 0 and counters.crc_errors + counters.timeouts > 0, (name, counters)
            assert any(step.health.get(name) == "degraded" for step in s.steps), f"{name} never reported degraded"
        # one telemetry record per cycle
        assert len(s.telemetry().cycles) == len(s.steps)


def test_one_percent_noise_with_the_shipped_retries() -> None:
    with Supervised(NOISE) as s:
        _drive(s)
        assert not s.emulator.collided
        assert s.steps[-1].mode == "arrived", f"ended {s.steps[-1].mode} ({s.steps[-1].reason})"
        sent = s.sent_set()
        assert all((a[1], a[2], a[3]) in sent for step in s.steps for a in step.applied)


def test_an_event_at_time_zero_does_not_stall_the_lockstep_port(tmp_path: Path) -> None:
    text = NOISE.read_text().replace("at = 0.01", "at = 0.0").replace('"../../../maps/', f'"{ROOT}/config/maps/')
    scenario = tmp_path / "noise-at-zero.toml"
    scenario.write_text(text)
    emulator = Emulator.from_scenario(scenario, ROOT / "config" / "chair.toml")
    # a read with a timeout and nothing coming must let the timeout pass (lock-step: time jumps)
    emulator.port_read("cb405", 8, 0.1)
    assert emulator.now() >= 0.1, f"lock-step read returned at t = {emulator.now()} without waiting its timeout"
