"""The import rule: firmware_protocol is pure; the daemon and the emulator never import each other."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# The one place allowed to wire the daemon to the emulator (`wheelchaird --emulate`).
WIRING = {ROOT / "wheelchaird" / "emulate.py"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def _sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def test_firmware_protocol_uses_only_the_standard_library() -> None:
    allowed = set(sys.stdlib_module_names) | {"firmware_protocol", "__future__"}
    for path in _sources("firmware_protocol"):
        foreign = _imports(path) - allowed
        assert not foreign, f"{path.relative_to(ROOT)} imports {sorted(foreign)}"


def test_firmware_protocol_does_no_io() -> None:
    banned = {"serial", "socket", "os", "io", "select", "selectors", "threading", "time", "subprocess"}
    for path in _sources("firmware_protocol"):
        used = _imports(path) & banned
        assert not used, f"{path.relative_to(ROOT)} imports I/O modules {sorted(used)}"


def test_daemon_does_not_import_the_emulator() -> None:
    for path in _sources("wheelchaird"):
        if path in WIRING:
            continue
        assert "sim_hw" not in _imports(path), f"{path.relative_to(ROOT)} imports sim_hw"


def test_emulator_does_not_import_the_daemon() -> None:
    for path in _sources("sim_hw"):
        assert "wheelchaird" not in _imports(path), f"{path.relative_to(ROOT)} imports wheelchaird"


def test_every_module_starts_with_a_docstring() -> None:
    for package in ("firmware_protocol", "sim_hw", "wheelchaird"):
        for path in _sources(package):
            tree = ast.parse(path.read_text(), filename=str(path))
            assert ast.get_docstring(tree), f"{path.relative_to(ROOT)} has no module docstring"
