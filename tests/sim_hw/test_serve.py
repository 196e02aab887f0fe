"""`wheelchair-sim serve`: both boards behind ptys, a real pyserial master over the tty, clean exit on SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial

from firmware_protocol.frames import decode_response
from firmware_protocol.registers import CB405_BOARD_ID, PIC_BOARD_ID, read_cb405_inputs_request, read_pic_inputs_request
from tests.sim_hw.emulated import ROOT, write_scenario
from wheelchaird.boards import Cb405Client, PicClient
from wheelchaird.clock import MonotonicClock
from wheelchaird.link import BoardLink


def _wait_for(paths: list[Path], process: subprocess.Popen[bytes], limit_s: float = 20.0) -> None:
    start = time.perf_counter()
    while not all(p.is_symlink() for p in paths):
        if process.poll() is not None:
            raise AssertionError(f"serve exited early: {process.stderr.read().decode() if process.stderr else ''}")
        if time.perf_counter() - start > limit_s:
            raise AssertionError("serve did not create its links")
        time.sleep(0.05)


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs ptys")
def test_serve_answers_a_real_master_over_ptys_and_removes_its_links(tmp_path: Path) -> None:
    cb405_link, pic_link = tmp_path / "cb405", tmp_path / "pic"
    process = subprocess.Popen(
        [sys.executable, "-m", "sim_hw.cli", "serve", "--cb405", str(cb405_link), "--pic", str(pic_link)],
        cwd=ROOT,
        stderr=subprocess.PIPE,
    )
    try:
        _wait_for([cb405_link, pic_link], process)
        with serial.Serial(str(cb405_link), baudrate=19200, parity="N", timeout=2.0) as port:
            port.write(bytes.fromhex("01 04 00 00 00 0E 71 CE"))
            reply = decode_response(port.read(33), expect=read_cb405_inputs_request())
            assert reply.values[0] == CB405_BOARD_ID
        with serial.Serial(str(pic_link), baudrate=19200, parity="N", timeout=2.0) as port:
            port.write(bytes.fromhex("02 04 00 00 00 20 F1 E1"))
            reply = decode_response(port.read(69), expect=read_pic_inputs_request())
            assert reply.values[0] == PIC_BOARD_ID
            # a frame for another address gets silence, over the tty too
            port.write(bytes.fromhex("11 03 00 6B 00 03 76 87"))
            port.timeout = 0.3
            assert port.read(1) == b""
        # the daemon's own link and board clients, on the real clock, over the tty
        clock = MonotonicClock()
        with BoardLink(str(cb405_link), parity="N", clock=clock, timeout_s=0.5, name="cb405") as link:
            assert Cb405Client(link).identify().board_id == CB405_BOARD_ID
        with BoardLink(str(pic_link), parity="N", clock=clock, timeout_s=0.5, name="pic") as link:
            assert PicClient(link).read_inputs().sensor_count == 6
            assert link.counters.timeouts == 0
    finally:
        process.send_signal(signal.SIGTERM)
        code = process.wait(timeout=20)
    assert code == 0
    assert not cb405_link.exists() and not cb405_link.is_symlink()
    assert not pic_link.is_symlink()


def test_serve_refuses_to_replace_a_real_file(tmp_path: Path) -> None:
    (tmp_path / "cb405").write_text("keep me")
    result = subprocess.run(
        [sys.executable, "-m", "sim_hw.cli", "serve", "--cb405", str(tmp_path / "cb405"), "--pic", str(tmp_path / "pic")],
        cwd=ROOT, capture_output=True, timeout=60,
    )
    assert result.returncode == 2
    assert b"not a symlink" in result.stderr
    assert (tmp_path / "cb405").read_text() == "keep me"
    assert not (tmp_path / "pic").is_symlink()


def _poll(condition, limit_s: float = 15.0) -> None:  # type: ignore[no-untyped-def]
    start = time.perf_counter()
    while not condition():
        if time.perf_counter() - start > limit_s:
            raise AssertionError("condition not reached")
        time.sleep(0.05)


def test_an_unplugged_board_vanishes_from_its_path_and_comes_back(tmp_path: Path) -> None:
    scenario = write_scenario(tmp_path, '[[events]]\nat = 3.0\nkind = "unplug"\nboard = "cb405"\nduration = 2.0\n')
    cb405_link, pic_link = tmp_path / "cb405", tmp_path / "pic"
    process = subprocess.Popen(
        [sys.executable, "-m", "sim_hw.cli", "serve", "--cb405", str(cb405_link), "--pic", str(pic_link),
         "--scenario", str(scenario)],
        cwd=ROOT,
        stderr=subprocess.PIPE,
    )
    request = bytes.fromhex("01 04 00 00 00 0E 71 CE")
    try:
        _wait_for([cb405_link, pic_link], process)
        port = serial.Serial(str(cb405_link), baudrate=19200, parity="N", timeout=1.0)
        port.write(request)
        assert len(port.read(33)) == 33
        _poll(lambda: not cb405_link.is_symlink())
        with pytest.raises(serial.SerialException):
            port.write(request)
            port.read(33)
        port.close()
        assert pic_link.is_symlink()  # the other board stays
        _poll(cb405_link.is_symlink)
        with serial.Serial(str(cb405_link), baudrate=19200, parity="N", timeout=1.0) as port:
            port.write(request)
            reply = decode_response(port.read(33), expect=read_cb405_inputs_request())
            assert reply.values[0] == CB405_BOARD_ID
    finally:
        process.send_signal(signal.SIGTERM)
        code = process.wait(timeout=20)
    assert code == 0
    assert not cb405_link.is_symlink() and not pic_link.is_symlink()


def test_serve_says_what_it_serves_and_grows_no_folders(tmp_path: Path) -> None:
    """Issue 12 item 11: it created missing parent folders silently and printed nothing at start."""
    missing = tmp_path / "no-such-dir" / "cb405"
    result = subprocess.run(
        [sys.executable, "-m", "sim_hw.cli", "serve", "--cb405", str(missing), "--pic", str(tmp_path / "pic")],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and str(missing.parent) in result.stderr and "does not exist" in result.stderr
    assert not missing.parent.exists() and not (tmp_path / "pic").is_symlink()
    cb405_link, pic_link = tmp_path / "cb405", tmp_path / "pic"
    process = subprocess.Popen(
        [sys.executable, "-m", "sim_hw.cli", "serve", "--cb405", str(cb405_link), "--pic", str(pic_link)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert process.stdout is not None
        first = process.stdout.readline()
        second = process.stdout.readline()
    finally:
        process.send_signal(signal.SIGTERM)
        process.wait(timeout=20)
    assert first.startswith(f"wheelchair-sim serve: cb405 on {cb405_link} -> /dev/pts/"), first
    assert second.startswith(f"wheelchair-sim serve: pic on {pic_link} -> /dev/pts/"), second
