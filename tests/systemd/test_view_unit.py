"""wheelchair-view's unit: it parses, it is hardened like the daemon's (loopback and the socket only)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.systemd.test_unit import GOOD_BANDS, _directives, _exposure, _values, _verify, needs_analyze, sysusers

ROOT = Path(__file__).resolve().parents[2]
VIEW_UNIT = ROOT / "systemd" / "wheelchair-view.service"
VIEW_EXEC = "/opt/wheelchaird/venv/bin/wheelchair-view"


def _runnable(tmp_path: Path, text: str | None = None) -> Path:
    copy = tmp_path / "wheelchair-view.service"
    copy.write_text((VIEW_UNIT.read_text() if text is None else text).replace(VIEW_EXEC, shutil.which("true") or "/bin/true"))
    return copy


def test_view_unit_reaches_loopback_and_the_socket_only() -> None:
    unit = _directives(VIEW_UNIT)
    service = unit["Service"]
    want = {
        "User": "wheelchair-view",
        "Group": "wheelchair",  # the control socket is 0660 wheelchair:wheelchair; the token's group
        "RuntimeDirectory": "wheelchair-view",
        "IPAddressDeny": "any",
        "IPAddressAllow": "localhost",
        "RestrictAddressFamilies": "AF_UNIX AF_INET AF_INET6",
        "SocketBindDeny": "any",
        "SocketBindAllow": "tcp:8405",
        "ProtectSystem": "strict",
        "PrivateDevices": "yes",
        "NoNewPrivileges": "yes",
        "MemoryDenyWriteExecute": "yes",
        "CapabilityBoundingSet": "",
        "UMask": "0027",
    }
    for key, value in want.items():
        assert _values(service, key) == [value], f"{key}= should be {value!r}"
    assert _values(service, "ExecStart") == [f"{VIEW_EXEC} --config /etc/wheelchaird/wheelchaird.toml"]
    assert _values(service, "SupplementaryGroups") == []  # no dialout: it never sees a serial port
    # ordered after the daemon but not bound to it: it lives through the daemon's restarts
    assert "wheelchaird.service" in " ".join(_values(unit["Unit"], "After"))
    assert not _values(unit["Unit"], "Requires") and not _values(unit["Unit"], "BindsTo")


@needs_analyze
def test_systemd_analyze_verify_accepts_the_view_unit(tmp_path: Path) -> None:
    assert _verify(_runnable(tmp_path)) == []


@needs_analyze
def test_view_exposure_is_ok_or_better_and_losing_the_network_lines_costs(tmp_path: Path) -> None:
    score, band = _exposure(VIEW_UNIT)
    print(f"systemd-analyze security wheelchair-view.service: {score} {band}")
    assert band in GOOD_BANDS and score < 2.0, f"exposure {score} {band}"
    looser = VIEW_UNIT.read_text().replace("IPAddressDeny=any\n", "").replace("PrivateUsers=yes\n", "")
    assert _exposure(_runnable(tmp_path, looser))[0] > score


@pytest.mark.skipif(shutil.which("systemd-sysusers") is None, reason="systemd-sysusers is not installed")
def test_sysusers_puts_the_view_user_in_the_daemon_group(tmp_path: Path) -> None:
    users, groups = sysusers(tmp_path)
    assert users["wheelchair-view"][3] == groups["wheelchair"][2]  # primary group: wheelchair
    assert int(users["wheelchair-view"][2]) not in (0, int(users["wheelchair"][2]))
