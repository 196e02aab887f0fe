"""Bad input to the commands is one line naming the file and the field (or the port), exit code 2, no traceback.

Issue 12 items 3 and 11: bad scenarios under `wheelchaird --emulate`, a
misspelt scenario key, `wheelchair-eval run` on a bad scenario, a port that
does not exist, `fuzzy eval --dl abc`.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from tests.system.harness import MAPS, ROOT, config_file
from wheelchaird import cli

GOOD_SCENARIO = ROOT / "config" / "scenarios" / "bench-straight.toml"
GOOD = {
    "name": '"bad"',
    "map": f'"{MAPS / "open-room.toml"}"',
    "start": "{ x = 0.0, y = 0.0, theta = 0.0 }",
    "goal": "{ x = 3.0, y = 0.0 }",
    "time_limit": "60.0",
    "seed": "1",
}


def scenario(tmp_path: Path, drop: str = "", extra: str = "", **change: str) -> Path:
    fields = {k: v for k, v in {**GOOD, **change}.items() if k != drop}
    text = "".join(f"{k} = {v}\n" for k, v in fields.items()) + extra
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


# (what is wrong, the scenario, the field the message must name, a word of the problem)
CASES = [
    ("not TOML", lambda p: _raw(p, "name = \n"), "", "not valid TOML"),
    ("a misspelt key", lambda p: scenario(p, drop="seed", extra="sed = 101\n"), "sed", "unknown field (did you mean 'seed'?)"),
    ("a misspelt optional key", lambda p: scenario(p, extra="goal_tolerence = 0.3\n"), "goal_tolerence", "did you mean 'goal_tolerance'"),
    ("a missing field", lambda p: scenario(p, drop="time_limit"), "time_limit", "field required"),
    ("a map that is not there", lambda p: scenario(p, map='"nowhere.toml"'), "map", "no map file"),
    ("a negative time limit", lambda p: scenario(p, time_limit="-1"), "time_limit", "greater than 0"),
    ("a wrong type", lambda p: scenario(p, start='"here"'), "start", "valid dictionary"),
    ("an unknown event", lambda p: scenario(p, extra="[[events]]\nkind = \"fly\"\nat = 1.0\n"), "events[0]", "kind"),
    ("a goal in a wall", lambda p: scenario(p, goal="{ x = 5.95, y = 0.0 }"), "goal", "wall"),
    ("a start outside the map", lambda p: scenario(p, start="{ x = 50.0, y = 0.0, theta = 0.0 }"), "start", "outside"),
]


def _raw(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(("what", "make", "field", "problem"), CASES, ids=[c[0] for c in CASES])
def test_a_bad_scenario_under_emulate_is_one_line_and_exit_2(
    what: str, make: object, field: str, problem: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = make(tmp_path)  # type: ignore[operator]
    code = cli.main(["--emulate", "--fast", "--scenario", str(path)])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err + captured.out, captured.err
    assert code == 2, captured.err
    said = [line for line in captured.err.splitlines() if line.startswith("wheelchaird:")]
    assert len(said) == 1, captured.err
    assert said[0].startswith(f"wheelchaird: bad configuration: {path}"), said[0]
    assert (f": {field}:" in said[0] if field else True) and problem in said[0], said[0]
    assert "{" not in said[0].split(problem)[-1][:1]  # never the whole file echoed back


def test_wheelchair_eval_run_says_why_a_scenario_is_bad(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from wheelchaird.evaluate import cli as eval_cli

    path = scenario(tmp_path, drop="seed", extra="sed = 101\n")
    code = eval_cli.main(["run", str(path), "--seeds", "1", "--jobs", "1", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 1
    assert "Traceback" not in err
    assert "sed: unknown field (did you mean 'seed'?)" in err, err
    assert "1 of 1 runs did not arrive" in err, err
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["runs"][0]["result"] == "error"


def test_a_port_that_does_not_exist_is_bad_configuration_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = config_file(tmp_path, cb405=str(tmp_path / "ttyUSB9"), socket=str(tmp_path / "ctl.sock"))
    code = cli.main(["--config", str(path)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    said = [line for line in err.splitlines() if line.startswith("wheelchaird:")]
    assert len(said) == 1 and "boards.cb405.port" in said[0] and str(tmp_path / "ttyUSB9") in said[0], err
    assert not (tmp_path / "ctl.sock").exists()  # nothing was opened


@pytest.mark.parametrize(("argv", "names"), [(["--dl", "abc"], "--dl"), (["--df", "nan"], "--df")])
def test_fuzzy_eval_names_the_option_and_the_value(argv: list[str], names: str, capsys: pytest.CaptureFixture[str]) -> None:
    code = cli.main(["fuzzy", "eval", "avoid", "--dl", "0.6", "--df", "0.4", "--dr", "1.2", *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert names in err and "_range" not in err and "Traceback" not in err, err


def test_wheelchaird_help_shows_the_fuzzy_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    assert out.startswith("usage: wheelchaird") and "fuzzy" in out.split("\n\n")[0], out


def test_wheelchair_eval_run_with_a_bad_config_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from wheelchaird.evaluate import cli as eval_cli

    bad = tmp_path / "wheelchaird.toml"
    bad.write_text("[cycle]\nperiod_s = -1\n")
    code = eval_cli.main(["run", str(GOOD_SCENARIO), "--config", str(bad), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and str(bad) in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()  # nothing was run


def test_an_unwritable_emulated_telemetry_path_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "file").write_text("")
    target = tmp_path / "file" / "run.jsonl"  # under a regular file: no directory can be made
    code = cli.main(["--emulate", "--fast", "--telemetry", str(target)])
    err = capsys.readouterr().err
    assert code == 2 and f"cannot write telemetry {target}" in err and "Traceback" not in err, err
