"""The daemon's config: defaults, paths relative to the file, and errors naming file, field and problem."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from wheelchaird.config import DEFAULT_CONFIG, load_config
from wheelchaird.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
CONFIG_DIR = ROOT / "config"

MINIMAL = f"""
map = "room.toml"
chair = "{CONFIG_DIR / 'chair.toml'}"
[boards.cb405]
port = "sim://cb405"
[boards.pic]
port = "sim://pic"
[fuzzy]
avoid = "{CONFIG_DIR / 'fuzzy' / 'avoid.toml'}"
seek = "{CONFIG_DIR / 'fuzzy' / 'seek.toml'}"
"""

ROOM = 'name = "room"\nwalls = [[[0.0, 0.0], [5.0, 0.0]], [[5.0, 0.0], [5.0, 5.0]]]\n'


def write(tmp_path: Path, text: str) -> Path:
    (tmp_path / "room.toml").write_text(ROOM)
    path = tmp_path / "wheelchaird.toml"
    path.write_text(text)
    return path


def test_shipped_config_loads_and_documents_every_setting() -> None:
    config = load_config(DEFAULT_CONFIG)
    assert config.boards.cb405.port and config.boards.pic.port
    assert config.cycle.period_s == 1.0
    assert (config.switch.low_m, config.switch.high_m) == (0.45, 0.55)
    assert config.governor.stop_distance_m == 0.25
    assert config.map.is_absolute() and config.map.is_file()
    # every key in the shipped file has a comment above it or on its line
    lines = DEFAULT_CONFIG.read_text().splitlines()
    for i, line in enumerate(lines):
        stripped = line.strip()
        if stripped and not stripped.startswith(("#", "[")):
            above = [l.strip() for l in lines[max(0, i - 12):i]]
            assert any(l.startswith("#") for l in above) or "#" in line, f"line {i + 1} undocumented: {line}"


def test_shipped_config_sets_every_field_or_mentions_it() -> None:
    text = DEFAULT_CONFIG.read_text()
    config = load_config(DEFAULT_CONFIG)
    for section in ("boards", "control", "telemetry", "cycle", "switch", "fuzzy", "ekf", "governor", "faults", "start"):
        value = getattr(config, section)
        names = value.model_dump().keys() if section != "boards" else ["cb405", "pic"]
        for name in names:
            if section == "ekf" and name not in text:
                # the navigation core owns EkfParams and may add a setting before
                # this file mentions it: then its own description must say what it is
                assert type(value).model_fields[name].description, f"[ekf] {name} undocumented"
                continue
            assert name in text, f"[{section}] {name} is not documented in {DEFAULT_CONFIG.name}"


def test_minimal_config_defaults_and_relative_paths(tmp_path: Path) -> None:
    config = load_config(write(tmp_path, MINIMAL))
    assert config.map == tmp_path / "room.toml"
    assert config.boards.cb405.baudrate == 19200 and config.boards.cb405.parity == "E"
    assert config.boards.cb405.watchdog_ms == 1500
    assert config.faults.max_consecutive_failures >= 1
    assert config.start.pose is None


def test_telemetry_path_relative_to_the_config(tmp_path: Path) -> None:
    config = load_config(write(tmp_path, MINIMAL + '[telemetry]\npath = "runs/t.jsonl"\n'))
    assert Path(config.telemetry.path or "") == tmp_path / "runs" / "t.jsonl"


@pytest.mark.parametrize(
    ("extra", "field", "words"),
    [
        ("[cycle]\nperiod_s = 0.0\n", "cycle.period_s", "greater than or equal"),
        ("[switch]\nlow_m = 0.6\nhigh_m = 0.5\n", "switch", "below"),
        ("[governor]\nstop_distance_m = -1\n", "governor.stop_distance_m", "greater than"),
        ("[governor]\nstop_distanse_m = 0.3\n", "governor.stop_distanse_m", "extra"),
        ("[faults]\nmax_consecutive_failures = 0\n", "faults.max_consecutive_failures", "greater than"),
        ("[start]\npose = { x = 1.0, y = nan, theta = 0.0 }\n", "start.pose.y", "finite"),
        ("[control]\nsocket = 5\n", "control.socket", "string"),
    ],
)
def test_bad_field_names_file_field_and_problem(tmp_path: Path, extra: str, field: str, words: str) -> None:
    path = write(tmp_path, MINIMAL + extra)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    message = str(err.value)
    assert str(path) in message
    assert field in message
    assert words in message.lower()


def test_bad_board_fields(tmp_path: Path) -> None:
    text = MINIMAL.replace('port = "sim://pic"', 'port = "sim://pic"\nbaudrate = 12345\nparity = "X"')
    with pytest.raises(ConfigError) as err:
        load_config(write(tmp_path, text))
    message = str(err.value)
    assert "boards.pic.baudrate" in message and "19200" in message
    assert "boards.pic.parity" in message


def test_missing_fixed_key(tmp_path: Path) -> None:
    text = MINIMAL.replace('[boards.pic]\nport = "sim://pic"\n', "")
    with pytest.raises(ConfigError, match=r"boards\.pic: Field required"):
        load_config(write(tmp_path, text))


def test_watchdog_must_cover_one_and_a_half_periods(tmp_path: Path) -> None:
    text = MINIMAL.replace('port = "sim://cb405"', 'port = "sim://cb405"\nwatchdog_ms = 1400')
    with pytest.raises(ConfigError, match=r"boards\.cb405\.watchdog_ms: .*1\.5 periods"):
        load_config(write(tmp_path, text))
    # with a shorter period the same watchdog is fine
    config = load_config(write(tmp_path, text + "[cycle]\nperiod_s = 0.5\n"))
    assert config.boards.cb405.watchdog_ms == 1400


def test_missing_referenced_file(tmp_path: Path) -> None:
    path = write(tmp_path, MINIMAL.replace('map = "room.toml"', 'map = "nowhere.toml"'))
    with pytest.raises(ConfigError, match=r"map: file not found: .*nowhere\.toml"):
        load_config(path)


def test_not_toml_and_missing_file(tmp_path: Path) -> None:
    path = write(tmp_path, "map = [unclosed\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(path)
    with pytest.raises(ConfigError, match="file not found"):
        load_config(tmp_path / "absent.toml")


def test_shipped_file_is_plain_toml() -> None:
    data = tomllib.loads(DEFAULT_CONFIG.read_text())
    assert {"map", "boards"} <= set(data)
    assert set(data["boards"]) == {"cb405", "pic"}
