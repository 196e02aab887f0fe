"""Fuzz the file loaders (daemon config, maps, scenarios, chair) with mutated copies of the shipped files.

Each loader may raise only its documented error: wheelchaird's loaders `ConfigError`
(wheelchaird/errors.py), sim_hw's `ScenarioError` (sim_hw/mapfile.py). Anything else
(KeyError, TypeError, UnicodeDecodeError, OSError...) is a bug; the ones found so far
are pinned below with a deterministic input, kept as regression tests now they are fixed.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sim_hw import mapfile as sim_mapfile
from sim_hw import scenario as sim_scenario
from tests.fuzz.budget import fuzz_settings
from tests.fuzz.mutate import mutated_bytes, mutated_text
from tests.fuzz.tomlgen import dumps, mutated_documents
from wheelchaird import chairconfig, mapfile
from wheelchaird.config import DaemonConfig, config_from_dict, load_config
from wheelchaird.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
CONFIG_TEXT = (ROOT / "config" / "wheelchaird.toml").read_text()
CONFIG_DOC = tomllib.loads(CONFIG_TEXT)
MAPS = sorted((ROOT / "config" / "maps").glob("*.toml"))
SCENARIOS = sorted((ROOT / "config" / "scenarios").glob("*.toml"))
CHAIR_TEXT = (ROOT / "config" / "chair.toml").read_text()

FUZZ = fuzz_settings(60)


def _write(path: Path, data: str | bytes) -> Path:
    if isinstance(data, str):
        path.write_text(data, encoding="utf-8", errors="surrogatepass")
    else:
        path.write_bytes(data)
    return path


# --------------------------------------------------------------------------- wheelchaird config


@FUZZ
@given(text=mutated_text(CONFIG_TEXT))
def test_mutated_config_text_raises_only_config_error(config_copy: Path, text: str) -> None:
    path = _write(config_copy / "fuzzed.toml", text)
    try:
        config = load_config(path)
    except ConfigError as err:
        assert str(path) in str(err)  # the message names the file
    else:
        assert isinstance(config, DaemonConfig)
        assert config.boards.cb405.watchdog_ms >= 1.5 * config.cycle.period_s * 1000.0


@FUZZ
@given(doc=mutated_documents(CONFIG_DOC))
def test_mutated_config_values_raise_only_config_error(config_copy: Path, doc: dict) -> None:  # type: ignore[type-arg]
    path = _write(config_copy / "fuzzed.toml", dumps(doc))
    for load in (lambda: config_from_dict(doc, path), lambda: load_config(path)):
        try:
            load()
        except ConfigError as err:
            assert str(path) in str(err)


@FUZZ
@given(data=mutated_bytes(CONFIG_TEXT.encode(), max_edits=6))
def test_mutated_config_bytes_raise_only_config_error(config_copy: Path, data: bytes) -> None:
    path = _write(config_copy / "fuzzed.toml", data)
    try:
        load_config(path)
    except ConfigError as err:
        assert str(path) in str(err)


@FUZZ
@given(source=st.sampled_from(SCENARIOS), data=st.data())
def test_mutated_scenario_bytes_raise_only_scenario_error(config_copy: Path, source: Path, data: st.DataObject) -> None:
    raw = data.draw(mutated_bytes(source.read_bytes(), max_edits=6))
    path = _write(config_copy / "scenarios" / "fuzzed.toml", raw)
    try:
        sim_scenario.load_scenario(path, SIM_CHAIR)
    except sim_scenario.ScenarioError as err:
        assert err.path == str(path)


def test_config_with_non_string_map_raises_config_error(config_copy: Path) -> None:
    path = _write(config_copy / "fuzzed.toml", CONFIG_TEXT.replace('"maps/bedroom.toml"', "false"))
    with pytest.raises(ConfigError):
        load_config(path)


def test_config_with_invalid_utf8_raises_config_error(config_copy: Path) -> None:
    path = _write(config_copy / "fuzzed.toml", CONFIG_TEXT.encode().replace(b"bedroom", b"bed\xffroom"))
    with pytest.raises(ConfigError):
        load_config(path)


def test_config_with_overlong_map_path_raises_config_error(config_copy: Path) -> None:
    path = _write(config_copy / "fuzzed.toml", CONFIG_TEXT.replace('"maps/bedroom.toml"', '"' + "m" * 300 + '"'))
    with pytest.raises(ConfigError):
        load_config(path)


def test_config_with_deeply_nested_array_raises_config_error(config_copy: Path) -> None:
    path = _write(config_copy / "fuzzed.toml", CONFIG_TEXT + "\nzz = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ConfigError):
        load_config(path)


# --------------------------------------------------------------------------- maps (both readers)


@FUZZ
@given(source=st.sampled_from(MAPS), data=st.data())
def test_mutated_map_raises_only_each_loaders_error(config_copy: Path, source: Path, data: st.DataObject) -> None:
    text = data.draw(mutated_text(source.read_text()))
    path = _write(config_copy / "maps" / "fuzzed.toml", text)
    try:
        daemon_map = mapfile.load_map(path)
    except ConfigError as err:
        assert str(path) in str(err)
    else:
        daemon_map.segments()  # what the daemon does with it next must work too
        daemon_map.bounds()
    try:
        sim_mapfile.load_map(path)
    except sim_mapfile.ScenarioError as err:
        assert err.path == str(path)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # 1e308 coordinates overflow numpy in contains_free
@FUZZ
@given(source=st.sampled_from(MAPS), data=st.data())
def test_mutated_map_values_raise_only_each_loaders_error(config_copy: Path, source: Path, data: st.DataObject) -> None:
    doc = data.draw(mutated_documents(tomllib.loads(source.read_text())))
    path = _write(config_copy / "maps" / "fuzzed.toml", dumps(doc))
    try:
        daemon_map = mapfile.load_map(path)
    except ConfigError:
        pass
    else:
        daemon_map.contains_free(0.0, 0.0, 0.3)
    try:
        sim_mapfile.load_map(path)
    except sim_mapfile.ScenarioError:
        pass


# --------------------------------------------------------------------------- scenarios and the chair

SIM_CHAIR = sim_scenario.load_chair(ROOT / "config" / "chair.toml")


@FUZZ
@given(source=st.sampled_from(SCENARIOS), data=st.data())
def test_mutated_scenario_raises_only_scenario_error(config_copy: Path, source: Path, data: st.DataObject) -> None:
    text = data.draw(mutated_text(source.read_text()))
    path = _write(config_copy / "scenarios" / "fuzzed.toml", text)
    try:
        scenario = sim_scenario.load_scenario(path, SIM_CHAIR)
    except sim_scenario.ScenarioError as err:
        assert err.path == str(path)
    else:
        # Accepted: the events are in time order and name sensors that exist.
        times = [e.at for e in scenario.spec.events]
        assert times == sorted(times)


@FUZZ
@given(source=st.sampled_from(SCENARIOS), data=st.data())
def test_mutated_scenario_values_raise_only_scenario_error(config_copy: Path, source: Path, data: st.DataObject) -> None:
    doc = data.draw(mutated_documents(tomllib.loads(source.read_text()), max_edits=4))
    path = _write(config_copy / "scenarios" / "fuzzed.toml", dumps(doc))
    try:
        scenario = sim_scenario.load_scenario(path, SIM_CHAIR)
    except sim_scenario.ScenarioError:
        return
    for event in scenario.spec.events:
        sensor = getattr(event, "sensor", None)
        assert sensor is None or 0 <= sensor < len(SIM_CHAIR.sensors)


def test_scenario_with_invalid_utf8_raises_scenario_error(config_copy: Path) -> None:
    text = SCENARIOS[0].read_bytes().replace(b"name", b"n\xc3\x28me", 1)
    path = _write(config_copy / "scenarios" / "fuzzed.toml", text)
    with pytest.raises(sim_scenario.ScenarioError):
        sim_scenario.load_scenario(path, SIM_CHAIR)


@FUZZ
@given(text=mutated_text(CHAIR_TEXT))
def test_mutated_chair_raises_only_each_loaders_error(config_copy: Path, text: str) -> None:
    path = _write(config_copy / "fuzzed-chair.toml", text)
    try:
        chairconfig.load_chair(path)
    except ConfigError:
        pass
    try:
        sim_scenario.load_chair(path)
    except sim_scenario.ScenarioError:
        pass
