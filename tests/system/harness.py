"""Shared set-up of the whole-stack tests: the shipped config, scenarios written on the fly, stepping."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from firmware_protocol.registers import Mode
from wheelchaird.config import DEFAULT_CONFIG, DaemonConfig, load_config
from wheelchaird.daemon import CycleRecord
from wheelchaird.emulate import EmulatedRun

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "config" / "scenarios"
MAPS = ROOT / "config" / "maps"


def config(**faults: Any) -> DaemonConfig:
    cfg = load_config(DEFAULT_CONFIG)
    if faults:
        cfg = cfg.model_copy(update={"faults": cfg.faults.model_copy(update=faults)})
    return cfg


def config_file(tmp_path: Path, *, cb405: str | None = None, pic: str | None = None,
                socket: str | None = None, map_name: str = "open-room.toml", parity: str | None = None,
                replace: dict[str, str] | None = None, name: str = "wheelchaird.toml") -> Path:
    """The shipped config as a file in tmp_path: its map, chair and rule bases by absolute path,
    the ports, socket and parity given, the state directory in tmp_path, `replace` applied last."""
    text = DEFAULT_CONFIG.read_text()
    changes = {
        'map = "maps/bedroom.toml"': f'map = "{MAPS / map_name}"',
        'chair = "chair.toml"': f'chair = "{ROOT / "config" / "chair.toml"}"',
        'avoid = "fuzzy/avoid.toml"': f'avoid = "{ROOT / "config" / "fuzzy" / "avoid.toml"}"',
        'seek = "fuzzy/seek.toml"': f'seek = "{ROOT / "config" / "fuzzy" / "seek.toml"}"',
        'state_dir = "/var/lib/wheelchaird"': f'state_dir = "{tmp_path / "state"}"',
    }
    if cb405 is not None:
        changes['port = "/dev/ttyUSB0"'] = f'port = "{cb405}"'
    if pic is not None:
        changes['port = "/dev/ttyUSB1"'] = f'port = "{pic}"'
    if socket is not None:
        changes['socket = "/run/wheelchaird/control.sock"'] = f'socket = "{socket}"'
    if parity is not None:
        changes['parity = "E"'] = f'parity = "{parity}"'
    for old, new in {**changes, **(replace or {})}.items():
        assert old in text, f"the shipped config no longer has {old!r}"
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return path


def bench_scenario(tmp_path: Path, events: str = "", *, time_limit: float = 120.0, name: str = "bench",
                   goal_x: float = 3.0) -> Path:
    """The open room, 3 m straight ahead, with the given [[events]] TOML appended."""
    text = f"""
name = "{name}"
map = "{MAPS / 'open-room.toml'}"
start = {{ x = 0.0, y = 0.0, theta = 0.0 }}
goal = {{ x = {goal_x}, y = 0.0 }}
time_limit = {time_limit}
seed = 7
[noise]
sonar_sigma = 0.005
{events}
"""
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def start(scenario: Path, cfg: DaemonConfig | None = None, goto: bool = True, **kw: Any) -> EmulatedRun:
    run = EmulatedRun(cfg or config(), scenario, fast=True, **kw)
    run.begin(goto=goto)
    return run


def cycles(run: EmulatedRun, n: int) -> list[CycleRecord]:
    """n more cycles, each on its deadline."""
    records: list[CycleRecord] = []
    daemon = run.daemon
    assert daemon.timer is not None
    for _ in range(n):
        daemon.clock.sleep_until(daemon.timer.deadline())
        records.append(daemon.run_cycle())
        daemon.timer.advance(daemon.clock.now())
    return records


def assert_board_stopped(run: EmulatedRun, settle_s: float = 2.0) -> None:
    """The CB405 holds MODE = STOP and zero setpoints, and `settle_s` later its wheels are at rest."""
    cb405 = run.emulator.cb405
    assert cb405.mode == Mode.STOP
    assert (cb405.holding("CMD_LEFT"), cb405.holding("CMD_RIGHT")) == (0, 0)
    run.emulator.advance_to(run.emulator.now() + settle_s)
    assert cb405.wheel_output() == (0.0, 0.0)


def moved_m(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    return ((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2) ** 0.5


def with_method(cfg: DaemonConfig, method: str, **localisation: Any) -> DaemonConfig:
    """The config with `[localisation] method` (and any other [localisation] keys) set."""
    return cfg.model_copy(update={"localisation": cfg.localisation.model_copy(update={"method": method, **localisation})})
