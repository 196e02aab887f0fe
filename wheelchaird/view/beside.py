"""`wheelchaird --emulate --view`: wheelchair-view started as its own process beside the emulated daemon.

The view stays a separate process even here (it reaches the daemon only
through the control socket, as on the chair); this module only starts it,
with its token in a private temporary directory, and stops it at the end.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path


def socket_for_bench(configured: str, given: str | None, made: list[Path]) -> str:
    """The control socket of an emulated run with a screen: `--socket`, the config's if its
    directory is there and writable, else one in a new private temporary directory (added to `made`)."""
    if given:
        return given
    parent = Path(configured).parent
    if parent.is_dir() and os.access(parent, os.W_OK):
        return configured
    made.append(Path(tempfile.mkdtemp(prefix="wheelchaird-")))
    return str(made[-1] / "control.sock")


def start_view(socket_path: str, listen: str, made: list[Path]) -> subprocess.Popen[bytes]:
    """wheelchair-view on `listen`, talking to `socket_path`; it prints the page's URL (with the token)."""
    token_dir = Path(tempfile.mkdtemp(prefix="wheelchair-view-"))
    made.append(token_dir)
    return subprocess.Popen(
        [sys.executable, "-m", "wheelchaird.view.cli", "--socket", socket_path, "--listen", listen,
         "--token-file", str(token_dir / "token"), "--log-level", "warning"],
    )


def stop_view(proc: subprocess.Popen[bytes] | None, made: list[Path], timeout_s: float = 10.0) -> int | None:
    """SIGTERM the view (SIGKILL after `timeout_s`), remove the temporary directories; its exit status."""
    status = None
    if proc is not None:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout_s)
        status = int(proc.returncode)
    for directory in made:
        shutil.rmtree(directory, ignore_errors=True)  # the token, a socket the server already removed
    return status
