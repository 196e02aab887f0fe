"""The systemd unit: it parses, it is hardened ("OK" exposure or better), numpy survives its limits."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "systemd" / "wheelchaird.service"
SYSUSERS = ROOT / "systemd" / "wheelchaird.sysusers.conf"
EXEC_START = "/opt/wheelchaird/venv/bin/wheelchaird"

ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed on this machine")
# systemd-analyze security's bands (src/analyze/analyze-security.c), best first.
GOOD_BANDS = ("PERFECT", "SAFE", "OK")


def _directives(path: Path) -> dict[str, list[tuple[str, str]]]:
    """Sections of a unit file as lists of (key, value): keys may repeat (DeviceAllow=)."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current = None
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], [])
        else:
            assert current is not None, f"{path}: {line!r} outside a section"
            key, _, value = line.partition("=")
            current.append((key.strip(), value.strip()))
    return sections


def _values(section: list[tuple[str, str]], key: str) -> list[str]:
    return [value for k, value in section if k == key]


def _runnable_copy(tmp_path: Path, text: str | None = None) -> Path:
    """The unit with ExecStart pointing at a binary that exists here (verify checks it)."""
    copy = tmp_path / "wheelchaird.service"
    source = UNIT.read_text() if text is None else text
    copy.write_text(source.replace(EXEC_START, shutil.which("true") or "/bin/true"))
    return copy


def _verify(path: Path) -> list[str]:
    proc = subprocess.run([ANALYZE, "verify", str(path)], capture_output=True, text=True, timeout=120)
    complaints = [line for line in (proc.stdout + proc.stderr).splitlines() if path.name in line or str(path) in line]
    if proc.returncode != 0:
        complaints.append(f"exit status {proc.returncode}")
    return complaints


def _exposure(path: Path) -> tuple[float, str]:
    proc = subprocess.run(
        [ANALYZE, "security", "--offline=yes", str(path)], capture_output=True, text=True, timeout=120
    )
    match = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?) (\w+)", proc.stdout)
    assert match, f"no exposure line in:\n{proc.stdout}\n{proc.stderr}"
    return float(match.group(1)), match.group(2)


def test_unit_has_what_the_chair_needs() -> None:
    unit = _directives(UNIT)
    service, unit_section = unit["Service"], unit["Unit"]
    want = {
        "Type": "notify",
        "NotifyAccess": "main",
        "Restart": "on-failure",
        "User": "wheelchair",
        "SupplementaryGroups": "dialout",
        "ProtectSystem": "strict",
        "RuntimeDirectory": "wheelchaird",
        "LogsDirectory": "wheelchaird",
        "StateDirectory": "wheelchaird",
        "DevicePolicy": "closed",
        "NoNewPrivileges": "yes",
        "PrivateNetwork": "yes",
        "RestrictAddressFamilies": "AF_UNIX",
        "MemoryDenyWriteExecute": "yes",
        "CapabilityBoundingSet": "",
    }
    for key, value in want.items():
        assert _values(service, key) == [value], f"{key}= should be {value!r}"
    assert _values(service, "ExecStart") == [f"{EXEC_START} --config /etc/wheelchaird/wheelchaird.toml"]
    assert {"char-ttyUSB rw", "char-ttyS rw"} <= set(_values(service, "DeviceAllow"))
    watchdog = _values(service, "WatchdogSec")
    assert len(watchdog) == 1 and watchdog[0].endswith("s") and float(watchdog[0][:-1]) >= 2.0
    assert _values(unit_section, "StartLimitIntervalSec") and _values(unit_section, "StartLimitBurst")
    assert _values(unit["Install"], "WantedBy") == ["multi-user.target"]


@needs_analyze
def test_systemd_analyze_verify_accepts_the_unit(tmp_path: Path) -> None:
    assert _verify(_runnable_copy(tmp_path)) == []


@needs_analyze
def test_verify_would_catch_a_mistake(tmp_path: Path) -> None:
    broken = UNIT.read_text().replace("ProtectSystem=strict", "ProtectSytem=strict")
    complaints = _verify(_runnable_copy(tmp_path, broken))
    assert any("ProtectSytem" in line for line in complaints)


@needs_analyze
def test_exposure_level_is_ok_or_better() -> None:
    score, band = _exposure(UNIT)
    print(f"systemd-analyze security: {score} {band}")
    assert band in GOOD_BANDS, f"exposure {score} {band}"
    assert score < 5.0


@needs_analyze
def test_an_unhardened_unit_scores_worse(tmp_path: Path) -> None:
    bare = tmp_path / "bare.service"
    bare.write_text("[Service]\nExecStart=/bin/true\n")
    score, band = _exposure(bare)
    assert band not in GOOD_BANDS and score > _exposure(UNIT)[0]


@pytest.mark.skipif(shutil.which("systemd-sysusers") is None, reason="systemd-sysusers is not installed")
def sysusers(tmp_path: Path) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """systemd-sysusers run on the shipped file into an empty root: (passwd, group) rows by name."""
    etc = tmp_path / "etc"
    etc.mkdir()
    (etc / "passwd").write_text("root:x:0:0:root:/root:/bin/sh\n")
    (etc / "group").write_text("root:x:0:\ndialout:x:20:\n")
    proc = subprocess.run(
        ["systemd-sysusers", f"--root={tmp_path}", str(SYSUSERS)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    rows = [{line.split(":")[0]: line.split(":") for line in (etc / name).read_text().splitlines()}
            for name in ("passwd", "group")]
    return rows[0], rows[1]


def test_sysusers_creates_the_daemon_user(tmp_path: Path) -> None:
    users, groups = sysusers(tmp_path)
    assert "wheelchair" in users
    assert int(users["wheelchair"][2]) != 0 and users["wheelchair"][6] == "/usr/sbin/nologin"
    assert "wheelchair" in groups


MDWE_PROBE = """
import ctypes, importlib, json, mmap, pkgutil, sys
if sys.argv[1] == "mdwe":
    libc = ctypes.CDLL(None, use_errno=True)
    PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN = 65, 1
    if libc.prctl(PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN, 0, 0, 0) != 0:
        sys.exit(77)  # kernel older than 6.3: no PR_SET_MDWE
    try:
        mmap.mmap(-1, 4096, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)
    except OSError:
        pass
    else:
        sys.exit("MDWE is not in force: a W+X mapping was allowed")
import numpy as np
a = np.random.default_rng(1).normal(size=(60, 60))
np.linalg.inv(a @ a.T + np.eye(60))
np.linalg.eigh(a + a.T)
import wheelchaird
failed = []
for info in pkgutil.walk_packages(wheelchaird.__path__, "wheelchaird."):
    if info.name == "wheelchaird.emulate":
        continue  # the emulator wiring never runs under systemd
    try:
        importlib.import_module(info.name)
    except Exception as err:
        failed.append(info.name)
print(json.dumps(sorted(failed)))
"""


def _probe(kind: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", MDWE_PROBE, kind], capture_output=True, text=True, cwd=ROOT, timeout=120
    )


def test_the_daemon_stack_runs_under_memory_deny_write_execute() -> None:
    """MemoryDenyWriteExecute=yes: the kernel's PR_SET_MDWE is the same rule, applied to a child.

    numpy's linear algebra runs and every daemon module imports under it (a module that
    does not import at all, even without the rule, is not this test's business).
    """
    restricted = _probe("mdwe")
    if restricted.returncode == 77:
        pytest.skip("kernel without PR_SET_MDWE (Linux < 6.3): cannot emulate MemoryDenyWriteExecute")
    assert restricted.returncode == 0, restricted.stderr
    plain = _probe("plain")
    assert plain.returncode == 0, plain.stderr
    broken_by_mdwe = set(json.loads(restricted.stdout)) - set(json.loads(plain.stdout))
    assert broken_by_mdwe == set()


def test_udev_rule_names_are_the_devices_the_unit_waits_for() -> None:
    rules = (ROOT / "systemd" / "70-wheelchair-serial.rules").read_text().splitlines()
    active = [line for line in rules if line.strip() and not line.lstrip().startswith("#")]
    names = sorted(re.search(r'SYMLINK\+="([^"]+)"', line).group(1) for line in active)  # type: ignore[union-attr]
    assert names == ["wheelchair-cb405", "wheelchair-pic"]
    for line in active:
        assert 'SUBSYSTEM=="tty"' in line and 'GROUP="dialout"' in line and 'TAG+="systemd"' in line
    unit = _directives(UNIT)["Unit"]
    # systemd-escape --path --suffix=device /dev/wheelchair-cb405
    devices = {f"dev-{name.replace('-', chr(92) + 'x2d')}.device" for name in names}
    assert devices <= set(" ".join(_values(unit, "After")).split())
    assert devices <= set(" ".join(_values(unit, "Wants")).split())
