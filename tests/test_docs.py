"""docs/deploy.md, README.md and the --help texts against the program (issue 12 item 10).

The documented wheelchairctl session is replayed against a real daemon on the
emulator (numbers normalised: the daemon's are not the doc's to the last
digit), the documented status reply is compared with a real one, and the
options the README's command table names are looked up in each program's
--help.
"""

from __future__ import annotations

import io
import json
import re
from collections.abc import Iterator
from pathlib import Path

import pytest
import structlog

from tests.system.harness import MAPS, cycles, start
from wheelchaird import ctl
from wheelchaird.control import ControlServer, ControlSettings
from wheelchaird.telemetry import TelemetrySettings, TelemetryWriter, read_telemetry

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = (ROOT / "docs" / "deploy.md").read_text()
README = (ROOT / "README.md").read_text()
NUMBER = re.compile(r"-?\d+(?:\.\d+)?")


@pytest.fixture(autouse=True)
def _restore_logging() -> Iterator[None]:
    """cli.main configures structlog on the captured stderr: leave the process's logging as found."""
    yield
    structlog.reset_defaults()


def _block_after(text: str, marker: str, fence: str = "```") -> str:
    start = text.index(fence, text.index(marker)) + len(fence)
    start = text.index("\n", start) + 1
    return text[start : text.index(fence, start)]


def _bedroom(tmp_path: Path) -> Path:
    path = tmp_path / "bedroom.toml"
    path.write_text(
        f'name = "bedroom"\nmap = "{MAPS / "bedroom.toml"}"\n'
        "start = { x = -6.0, y = -5.0, theta = 3.141592653589793 }\ngoal = { x = 2.0, y = 0.0 }\n"
        "time_limit = 600.0\nseed = 3\n"
    )
    return path


def _session() -> list[tuple[list[str], list[str]]]:
    """The `$ wheelchairctl ...` commands of deploy.md section 8 and the lines shown after each."""
    block = _block_after(DEPLOY, "## 8. Commanding it: wheelchairctl")
    steps: list[tuple[list[str], list[str]]] = []
    for line in block.splitlines():
        if line.startswith("$ wheelchairctl "):
            steps.append((line[len("$ wheelchairctl "):].split("#")[0].split(), []))
        elif steps:
            steps[-1][1].append(line)
    return steps


def test_the_documented_wheelchairctl_session_is_what_the_daemon_answers(tmp_path: Path) -> None:
    steps = _session()
    assert [s[0][0] for s in steps] == ["pose", "goto", "status", "goto", "stop", "goto", "resume", "manual"]
    run = start(_bedroom(tmp_path), goto=False)
    sock = str(tmp_path / "ctl.sock")
    server = ControlServer(ControlSettings(socket=sock), run.daemon.handle)
    server.start()
    try:
        for argv, shown in steps:
            if argv == ["status"]:
                cycles(run, 8)  # the sample was taken after eight cycles of driving
            out, err = io.StringIO(), io.StringIO()
            ctl.main([*argv, "--socket", sock], stdout=out, stderr=err)
            got = (out.getvalue() + err.getvalue()).splitlines()
            assert [NUMBER.sub("#", g) for g in got] == [NUMBER.sub("#", s) for s in shown], (argv, got)
    finally:
        server.close()
        run.finish()


def test_the_documented_status_reply_has_the_daemons_keys(tmp_path: Path) -> None:
    sample = json.loads(_block_after(DEPLOY, "The `status` reply:"))
    run = start(_bedroom(tmp_path))
    try:
        cycles(run, 3)
        real = json.loads(json.dumps(run.daemon.status()))
    finally:
        run.finish()
    view_fields = {"words", "echoes", "route", "battery_v", "battery_low", "calibration", "cmd"}
    assert set(sample) <= set(real), set(sample) - set(real)
    assert set(real) - view_fields <= set(sample), set(real) - view_fields - set(sample)
    assert view_fields & set(real) and all(f"`{f}`" in DEPLOY for f in view_fields)
    assert set(sample["boards"]["cb405"]) == set(real["boards"]["cb405"])  # "health", not "ok"
    assert sample["boards"]["cb405"]["health"] in ("ok", "degraded", "lost")


def test_after_a_restart_goto_waits_for_a_pose_as_documented(tmp_path: Path) -> None:
    from tests.system.harness import config
    from wheelchaird.emulate import EmulatedRun

    run = EmulatedRun(config(), _bedroom(tmp_path), fast=True)
    try:
        run.daemon.start()  # what a (re)started daemon does, without [start] pose; nobody told it a pose
        cycles(run, 2)
        reply = run.daemon.submit("goto", x=2.0, y=0.0)
    finally:
        run.finish()
    assert reply["ok"] is False
    assert f"goto refused: {reply['error']}".replace("`", "") in DEPLOY.replace("`", "").replace("\n  ", " ")
    assert "waits for a\n  `goto`" not in DEPLOY


def test_the_steps_of_deploy_md_come_in_an_order_that_works() -> None:
    clone = DEPLOY.index("sudo git clone")
    assert clone < DEPLOY.index("/opt/wheelchaird/src/systemd/wheelchaird.sysusers.conf")
    assert clone < DEPLOY.index("/opt/wheelchaird/src/config/")
    numbers = [int(n) for n in re.findall(r"^## (\d+)\.", DEPLOY, re.M)]
    assert numbers == sorted(numbers) == list(range(1, len(numbers) + 1))
    assert "after step 3's checkout" not in DEPLOY


def test_the_readme_points_to_the_doc_that_has_the_formats() -> None:
    sentence = README[README.index("(formats:") : README.index(")", README.index("(formats:"))]
    assert "docs/chair-and-world.md" in sentence and "architecture.md" not in sentence
    world = (ROOT / "docs" / "chair-and-world.md").read_text()
    assert "## The chair config" in world and "## Maps and scenarios" in world


def _help(program: str) -> str:
    from sim_hw import cli as sim_cli
    from wheelchaird import cli as daemon_cli
    from wheelchaird import fuzzy_cli
    from wheelchaird.evaluate import cli as eval_cli

    parsers = {"wheelchaird": daemon_cli._parser, "wheelchairctl": ctl._parser, "wheelchair-sim": sim_cli._parser,
               "wheelchair-eval": eval_cli._parser, "wheelchaird fuzzy": fuzzy_cli._parser}
    parser = parsers[program]()
    text = parser.format_help()
    return text + "".join(_sub_helps(parser))


def _sub_helps(parser: object) -> list[str]:
    """Every sub-command's help, recursively."""
    out = []
    for action in parser._actions:  # type: ignore[attr-defined]
        choices = getattr(action, "choices", None)
        if isinstance(choices, dict):
            for sub in choices.values():
                if hasattr(sub, "format_help"):
                    out.append(sub.format_help())
                    out.extend(_sub_helps(sub))
    return out


def test_every_option_the_readme_names_is_in_the_programs_help() -> None:
    rows = re.findall(r"^\| `(wheelchair(?:d|ctl|-sim|-eval)(?: [^`]*)?)` \|", README, re.M)
    assert len(rows) >= 8
    checked = 0
    for command in rows:
        program = "wheelchaird fuzzy" if command.startswith("wheelchaird fuzzy") else command.split()[0]
        text = _help(program)
        for option in re.findall(r"(--[a-z][a-z-]*)", command):
            assert option in text, f"{option} of `{command}` is not in `{program} --help`"
            checked += 1
    assert checked >= 12
    assert "fuzzy" in _help("wheelchaird").split("\n\n")[0]  # the usage line shows the sub-command


def test_the_daemons_hand_written_usage_line_names_every_option() -> None:
    from wheelchaird.cli import _parser

    parser = _parser()
    usage = parser.usage or ""
    options = [o for a in parser._actions for o in a.option_strings if o.startswith("--") and o != "--help"]
    assert len(options) >= 7
    assert [o for o in options if o not in usage] == []


def test_the_documented_telemetry_size_and_rotation_are_the_programs(tmp_path: Path) -> None:
    assert TelemetrySettings().max_bytes == 50_000_000
    assert "max_bytes = 50_000_000" in (ROOT / "config" / "wheelchaird.toml").read_text()
    assert "50 MB" in DEPLOY and "about 1 kB" in DEPLOY and "85 MB a day" in DEPLOY
    path = tmp_path / "run.jsonl"
    writer = TelemetryWriter(path)
    run = start(_bedroom(tmp_path), telemetry=writer)
    try:
        cycles(run, 20)
    finally:
        run.finish()
        writer.close()
    sizes = [len(line.encode()) for line in path.read_text().splitlines()[1:-1]]
    mean = sum(sizes) / len(sizes)
    assert 800 <= mean <= 1200, mean  # "about 1 kB a cycle"
    assert mean * 86400 / 1e6 == pytest.approx(85, rel=0.3)  # "85 MB a day" at one cycle a second
    assert read_telemetry(path).cycles


def test_the_laptop_settings_are_documented() -> None:
    laptop = DEPLOY[DEPLOY.index("### The laptop must not sleep") :]
    assert "HandleLidSwitch=ignore" in laptop and "HandleLidSwitchExternalPower=ignore" in laptop
    assert re.search(r"systemctl mask sleep\.target suspend\.target hibernate\.target hybrid-sleep\.target", laptop)


def test_the_documented_still_recording_calibrates(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """deploy.md: a recording of the idle daemon (the chair still) fed to `wheelchair-eval calibrate --skip 10`."""
    from wheelchaird.evaluate import cli as eval_cli

    command = re.search(r"^wheelchair-eval calibrate (\S+) --skip (\d+)$", DEPLOY, re.M)
    assert command is not None
    path = tmp_path / "telemetry.jsonl.1"
    writer = TelemetryWriter(path)
    run = start(_bedroom(tmp_path), goto=False, telemetry=writer)  # idle: MODE = STOP, standing still
    try:
        cycles(run, 40)
    finally:
        run.finish()
        writer.close()
    assert eval_cli.main(["calibrate", str(path), "--skip", command.group(2)]) == 0
    assert "sigma_range_m" in capsys.readouterr().out


def test_the_readmes_fault_run_summary_is_what_the_program_prints(capsys: pytest.CaptureFixture[str]) -> None:
    from wheelchaird import cli

    scenario = ROOT / "config" / "scenarios" / "faults" / "cb405-unplug-approaching-wall.toml"
    assert cli.main(["--emulate", "--fast", "--scenario", str(scenario)]) == 1
    summary = capsys.readouterr().out.strip().splitlines()[-1]
    flat = " ".join(README.split())
    documented = re.search(r"with the cable back after 4 s \(the file as it is\) `([^`]+)`", flat)
    assert documented is not None
    assert summary.endswith("; " + documented.group(1)), summary
