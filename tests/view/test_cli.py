"""wheelchair-view's command line: the listen address, loopback unless told, the token file's mode."""

from __future__ import annotations

import json
import os
import re
import stat
import threading
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from tests.view.conftest import LiveDaemon, view_process
from wheelchaird.view.access import matches, write_token
from wheelchaird.view.cli import main
from wheelchaird.view.settings import ViewSettings, is_loopback, parse_listen


def test_listen_addresses() -> None:
    assert parse_listen("127.0.0.1:8405") == ("127.0.0.1", 8405)
    assert parse_listen("[::1]:9000") == ("::1", 9000)
    for bad, why in (("8405", "HOST:PORT"), ("localhost:http", "not a number"), ("1.2.3.4:70000", "out of range")):
        with pytest.raises(ValueError, match=why):
            parse_listen(bad)
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost") and is_loopback("127.3.2.1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.0.2.7") and not is_loopback("chair.local")
    with pytest.raises(ValueError):
        ViewSettings(listen="nonsense")


def test_beyond_loopback_is_refused_unless_allowed(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--listen", "0.0.0.0:8405", "--socket", "/nonexistent/s"]) == 2
    err = capsys.readouterr().err
    assert "--allow-remote" in err and err.count("\n") == 1
    assert main(["--listen", "localhost:notaport"]) == 2
    assert "not a number" in capsys.readouterr().err


def test_a_bad_config_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "wheelchaird.toml"
    bad.write_text("this is = = not toml\n")
    assert main(["--config", str(bad)]) == 2
    assert str(bad) in capsys.readouterr().err


def test_the_token_file_is_0640_and_new_each_start(tmp_path: Path) -> None:
    path = tmp_path / "run" / "token"
    old_umask = os.umask(0)  # even with a permissive umask
    try:
        first = write_token(path)
    finally:
        os.umask(old_umask)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o640
    assert path.read_text().strip() == first and len(first) >= 32
    second = write_token(path)
    assert second != first and path.read_text().strip() == second
    assert matches(second, second) and not matches(first, second) and not matches(None, second)
    assert [p.name for p in path.parent.iterdir()] == ["token"]  # no temporary left behind


def test_wheelchaird_view_needs_emulate_and_real_time(capsys: pytest.CaptureFixture[str]) -> None:
    from wheelchaird.cli import main as daemon_main

    assert daemon_main(["--view"]) == 2
    assert "need --emulate" in capsys.readouterr().err
    assert daemon_main(["--emulate", "--view", "--fast"]) == 2
    assert "real time" in capsys.readouterr().err


def test_the_command_prints_its_url_and_serves_the_daemon(live_daemon: LiveDaemon, tmp_path: Path) -> None:
    """`wheelchair-view` as a process: the URL with the token, the token file, a goto that reaches the daemon."""
    daemon = live_daemon.run.daemon
    with view_process(live_daemon.socket, tmp_path) as view:
        match = re.search(r"http://127\.0\.0\.1:(\d+)/\?token=(\S+)", view.url)
        assert match and int(match.group(1)) == view.port, view.url
        token = match.group(2)
        assert view.token_file.read_text().strip() == token
        assert stat.S_IMODE(os.stat(view.token_file).st_mode) == 0o640
        base = f"http://127.0.0.1:{view.port}"
        with urllib.request.urlopen(base + "/", timeout=10) as page:
            assert b'id="stop"' in page.read()
        request = urllib.request.Request(base + "/api/goto", data=json.dumps({"x": 2.0, "y": -1.0}).encode(),
                                         headers={"X-Wheelchair-Token": token, "Content-Type": "application/json"})
        for _ in range(50):  # the view's first connection to the daemon
            try:
                with urllib.request.urlopen(request, timeout=10) as reply:
                    assert json.loads(reply.read())["goal"] == [2.0, -1.0]
                break
            except urllib.error.HTTPError as err:
                assert err.code == 503, err.read()
                threading.Event().wait(0.1)
        assert daemon.modes.goal == (2.0, -1.0)
    assert view.proc.returncode == 0, view.stderr
    assert "Traceback" not in view.stderr
