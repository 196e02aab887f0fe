"""Shared fixtures of the fuzz tests: a private copy of config/ that mutated files can sit beside."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def config_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the repository's config/ tree (so relative map/chair/rule-base paths resolve)."""
    dest = tmp_path_factory.mktemp("fuzz") / "config"
    shutil.copytree(ROOT / "config", dest)
    return dest
