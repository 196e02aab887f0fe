"""The emulator's loaders: every shipped file loads; every bad file fails naming its path, field and problem."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sim_hw.geometry import Footprint, footprint_clearance
from sim_hw.mapfile import ScenarioError, load_map
from sim_hw.scenario import ChairSpec, JoystickEvent, load_chair, load_scenario
from sim_hw.world import World, world_surfaces

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = sorted((ROOT / "config" / "scenarios").glob("*.toml"))
MAPS = sorted((ROOT / "config" / "maps").glob("*.toml"))


@pytest.fixture(scope="module")
def chair() -> ChairSpec:
    return load_chair(ROOT / "config" / "chair.toml")


def test_the_default_chair_keeps_its_numbers(chair: ChairSpec) -> None:
    assert chair.drive.track_m == 0.56
    assert chair.limits.max_wheel_speed_m_s == 0.25
    assert [s.name for s in chair.sensors] == ["left", "front", "right", "rear", "front-left", "front-right"]
    assert chair.footprint.length == 1.1 and chair.footprint.width == 0.65


def test_the_paper_scenarios_are_shipped() -> None:
    names = {p.stem for p in SCENARIOS}
    assert {"bench-straight", "paper-fig11", "paper-fig12", "paper-exp1", "paper-exp2"} <= names


@pytest.mark.parametrize("path", MAPS, ids=lambda p: p.stem)
def test_every_shipped_map_loads(path: Path) -> None:
    spec = load_map(path)
    assert spec.walls


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_every_shipped_scenario_loads_and_is_drivable(path: Path, chair: ChairSpec) -> None:
    scenario = load_scenario(path, chair)
    world = World.from_scenario(scenario, chair)  # raises if the chair starts touching something
    spec = scenario.spec
    assert world.min_clearance() > 0.5, "room to turn on the spot at the start"
    # The goal is free space: the chair fits there facing the goal from the start.
    heading = math.atan2(spec.goal.y - spec.start.y, spec.goal.x - spec.start.x)
    fp = world.footprint
    surfaces = world_surfaces(scenario.map, spec.unmapped)
    clearance, name = footprint_clearance(surfaces, fp, (spec.goal.x, spec.goal.y, heading))
    assert clearance > 0.15, f"goal {name!r} too close"
    # ... and the front sonar there does not already read inside the 0.55 m switch band.
    parked = World(scenario.map, chair, spec.noise, spec.unmapped, (spec.goal.x, spec.goal.y, heading), 0)
    front = parked.true_range(1)
    assert front is None or front > 0.55
    assert spec.time_limit > 0 and isinstance(spec.seed, int)
    assert scenario.map_path.is_file()


def test_a_footprint_helper_matches_the_world(chair: ChairSpec) -> None:
    fp = Footprint(chair.footprint.length - chair.footprint.axle_to_back, chair.footprint.axle_to_back, 0.325)
    assert fp.reach == pytest.approx(math.hypot(0.8, 0.325))


SCENARIO = """
name = "t"
map = "room.toml"
start = { x = 0.0, y = 0.0, theta = 0.0 }
goal = { x = 1.0, y = 0.0 }
time_limit = 10.0
seed = 3
"""

ROOM = """
name = "room"
walls = [[[-2.0, -2.0], [3.0, -2.0]], [[3.0, -2.0], [3.0, 2.0]], [[3.0, 2.0], [-2.0, 2.0]], [[-2.0, 2.0], [-2.0, -2.0]]]
"""


def write(tmp_path: Path, scenario: str, room: str = ROOM) -> Path:
    (tmp_path / "room.toml").write_text(room)
    path = tmp_path / "s.toml"
    path.write_text(scenario)
    return path


def test_a_minimal_scenario_loads_with_defaults_and_ignores_unknown_fields(tmp_path: Path, chair: ChairSpec) -> None:
    path = write(tmp_path, SCENARIO + 'colour = "blue"\n[noise]\nsonar_sigma = 0.02\nfuture = 1\n')
    scenario = load_scenario(path, chair)
    assert scenario.spec.goal_tolerance == 0.25
    assert scenario.spec.noise.sonar_sigma == 0.02
    assert scenario.spec.noise.sonar_dropout == 0.0
    assert scenario.spec.noise.sonar_beam_scale == 1.0 and scenario.spec.noise.sonar_specular_scale == 1.0
    assert scenario.map.name == "room"
    assert scenario.map_path == (tmp_path / "room.toml").resolve()


def test_events_of_every_kind_load_and_duration_defaults_to_the_end(tmp_path: Path, chair: ChairSpec) -> None:
    events = """
[[events]]
at = 1.0
kind = "joystick"
x = 0.0
y = 0.5
[[events]]
at = 2.0
kind = "estop"
duration = 1.0
[[events]]
at = 3.0
kind = "board_silent"
board = "pic"
duration = 5.0
[[events]]
at = 3.0
kind = "board_reset"
board = "cb405"
[[events]]
at = 4.0
kind = "line_noise"
board = "cb405"
byte_error_rate = 0.01
[[events]]
at = 5.0
kind = "unplug"
board = "pic"
duration = 2.0
[[events]]
at = 6.0
kind = "sensor_stuck"
sensor = 3
[[events]]
at = 7.0
kind = "sensor_dead"
sensor = 0
duration = 0.0
"""
    scenario = load_scenario(write(tmp_path, SCENARIO + events), chair)
    kinds = [e.kind for e in scenario.spec.events]
    assert kinds == ["joystick", "estop", "board_silent", "board_reset", "line_noise", "unplug", "sensor_stuck", "sensor_dead"]
    first = scenario.spec.events[0]
    assert isinstance(first, JoystickEvent) and first.duration is None and first.y == 0.5


def event(body: str, at: float = 1.0) -> str:
    return f"\n[[events]]\nat = {at}\n{body}\n"


BAD = [
    ("no goal", SCENARIO.replace('goal = { x = 1.0, y = 0.0 }\n', ""), "goal", "required"),
    ("goal not a number", SCENARIO.replace("x = 1.0, y", 'x = "far", y'), "goal.x", "number"),
    ("goal infinite", SCENARIO.replace("x = 1.0, y", "x = inf, y"), "goal.x", "finite"),
    ("start nan", SCENARIO.replace("theta = 0.0", "theta = nan"), "start.theta", "finite"),
    ("time limit zero", SCENARIO.replace("time_limit = 10.0", "time_limit = 0.0"), "time_limit", "greater than 0"),
    ("negative duration", SCENARIO + event('kind = "estop"\nduration = -1.0'), "events[0].duration", "greater than or equal to 0"),
    (
        "third event bad",
        SCENARIO + event('kind = "estop"') + event('kind = "estop"', 2.0) + event('kind = "joystick"\nx = 0.0\ny = 0.0\nduration = -2.0', 3.0),
        "events[2].duration",
        "greater than or equal",
    ),
    ("unknown kind", SCENARIO + event('kind = "meteor"'), "events[0]", "kind"),
    ("bad board", SCENARIO + event('kind = "unplug"\nboard = "motor"'), "events[0].board", "cb405"),
    ("joystick beyond 1", SCENARIO + event('kind = "joystick"\nx = 1.5\ny = 0.0'), "events[0].x", "less than or equal to 1"),
    ("out of order", SCENARIO + event('kind = "estop"', 5.0) + event('kind = "estop"', 2.0), "events[1].at", "time order"),
    ("no such sensor", SCENARIO + event('kind = "sensor_dead"\nsensor = 6'), "events[0].sensor", "6 sensors"),
    ("negative sensor", SCENARIO + event('kind = "sensor_stuck"\nsensor = -1'), "events[0].sensor", "greater than or equal to 0"),
    ("error rate", SCENARIO + event('kind = "line_noise"\nboard = "pic"\nbyte_error_rate = 2.0'), "events[0].byte_error_rate", "less than"),
    ("circle radius", SCENARIO + '[[unmapped]]\nname = "p"\ncircle = { x = 1.0, y = 1.0, r = 0.0 }\n', "unmapped[0].circle.r", "greater than 0"),
    ("two-point polygon", SCENARIO + '[[unmapped]]\nname = "p"\npolygon = [[0.0, 0.0], [1.0, 0.0]]\n', "unmapped[0].polygon", "at least 3"),
    ("flat polygon", SCENARIO + '[[unmapped]]\nname = "p"\npolygon = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]\n', "unmapped[0].polygon", "zero area"),
    ("neither shape", SCENARIO + '[[unmapped]]\nname = "p"\n', "unmapped[0]", "exactly one"),
    ("dropout", SCENARIO + "[noise]\nsonar_dropout = 1.5\n", "noise.sonar_dropout", "less than or equal to 1"),
    ("sigma", SCENARIO + "[noise]\nsonar_sigma = -0.1\n", "noise.sonar_sigma", "greater than or equal to 0"),
    ("beam scale", SCENARIO + "[noise]\nsonar_beam_scale = 0.0\n", "noise.sonar_beam_scale", "greater than 0"),
    ("beam scale too large", SCENARIO + "[noise]\nsonar_beam_scale = 3.5\n", "noise.sonar_beam_scale", "less than or equal to 3"),
    ("specular past 90 degrees", SCENARIO + "[noise]\nsonar_specular_scale = 3.0\n[sonar]\nspecular_angle = 0.6\n",
     "noise.sonar_specular_scale", "beyond 90 degrees"),
    ("wheel error", SCENARIO + "[noise]\nwheel_radius_error = { left = 0.9 }\n", "noise.wheel_radius_error.left", "less than 0.5"),
    ("missing map", SCENARIO.replace('"room.toml"', '"nowhere.toml"'), "map", "no map file"),
    ("map name too long", SCENARIO.replace('"room.toml"', '"' + "m" * 300 + '"'), "map", "not a usable path"),
    ("map name with NUL", SCENARIO.replace('"room.toml"', '"room\\u0000.toml"'), "map", "not a usable path"),
    ("nested too deeply", SCENARIO + "zz = " + "[" * 5000 + "]" * 5000 + "\n", "", "nested too deeply"),
]


@pytest.mark.parametrize("text,field,problem", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_a_bad_scenario_names_its_file_field_and_problem(
    tmp_path: Path, chair: ChairSpec, text: str, field: str, problem: str
) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path, chair)
    error = caught.value
    assert isinstance(error, ValueError)
    assert error.path == str(path)
    assert error.field == field
    assert problem in str(error)
    assert str(path) in str(error) and field in str(error)


def test_a_beam_scale_that_opens_a_beam_to_90_degrees_is_refused(tmp_path: Path, chair: ChairSpec) -> None:
    wide = chair.model_copy(update={"sensors": (chair.sensors[0].model_copy(update={"half_angle": 0.8}),)})
    path = write(tmp_path, SCENARIO + "[noise]\nsonar_beam_scale = 2.0\n")
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path, wide)
    assert caught.value.field == "noise.sonar_beam_scale" and "90 degrees" in str(caught.value)
    assert load_scenario(path, chair).spec.noise.sonar_beam_scale == 2.0  # 0.52 rad with the shipped beams


BAD_MAPS = [
    ("wall of one point", 'name = "m"\nwalls = [[[0.0, 0.0], [0.0, 0.0]]]\n', "walls[0]", "same point"),
    ("wall not a pair", 'name = "m"\nwalls = [[[0.0, 0.0]]]\n', "walls[0][1]", "required"),
    ("polygon of two points", 'name = "m"\n[[polygons]]\nname = "bed"\npoints = [[0.0, 0.0], [1.0, 0.0]]\n', "polygons[0].points", "at least 3"),
    ("nothing", 'name = "m"\n', "walls", "no walls"),
    ("not TOML", 'name = "m\n', "", "not valid TOML"),
]


@pytest.mark.parametrize("room,field,problem", [b[1:] for b in BAD_MAPS], ids=[b[0] for b in BAD_MAPS])
def test_a_bad_map_names_the_map_file(tmp_path: Path, chair: ChairSpec, room: str, field: str, problem: str) -> None:
    write(tmp_path, SCENARIO, room)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(tmp_path / "s.toml", chair)
    assert caught.value.path == str((tmp_path / "room.toml").resolve())
    assert caught.value.field == field
    assert problem in str(caught.value)


def test_missing_and_unreadable_files(tmp_path: Path, chair: ChairSpec) -> None:
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "absent.toml", chair)
    with pytest.raises(ScenarioError, match="no such file"):
        load_chair(tmp_path / "absent.toml")


def test_a_bad_chair_file_names_its_field(tmp_path: Path) -> None:
    text = (ROOT / "config" / "chair.toml").read_text().replace("half_angle = 0.26", "half_angle = 2.0", 1)
    path = tmp_path / "chair.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as caught:
        load_chair(path)
    assert caught.value.field == "sensors[0].half_angle"
    path.write_text((ROOT / "config" / "chair.toml").read_text().replace("axle_to_back = 0.3", "axle_to_back = 1.2"))
    with pytest.raises(ScenarioError, match="footprint.axle_to_back"):
        load_chair(path)


def test_a_chair_starting_inside_a_wall_is_refused(tmp_path: Path, chair: ChairSpec) -> None:
    path = write(tmp_path, SCENARIO.replace("x = 0.0, y = 0.0, theta", "x = 2.5, y = 0.0, theta"))
    scenario = load_scenario(path, chair)
    with pytest.raises(ScenarioError) as caught:
        World.from_scenario(scenario, chair)
    assert caught.value.field == "start" and "walls[1]" in str(caught.value)
