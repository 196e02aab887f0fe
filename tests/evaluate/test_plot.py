"""The picture of a run is written, with and without its map; no matplotlib is a clear error."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from wheelchaird.evaluate.cli import main
from wheelchaird.evaluate.plot import PlotUnavailable, plot_telemetry, sonar_hits
from wheelchaird.evaluate.trace import load_trace
from tests.evaluate.handmade import straight, write_telemetry

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_plot_writes_a_png_with_the_map(tmp_path: Path, big_room: Path) -> None:
    truth = straight(-5.0, 0.0, 5.0, 0.0, 30)
    modes = ["seek"] * 10 + ["avoid"] * 10 + ["seek"] * 9 + ["arrived"]
    path = write_telemetry(tmp_path / "run.jsonl", truth, odom=truth + [0.0, 0.2, 0.0], modes=modes, scenario=str(big_room))
    out, note = plot_telemetry(path, tmp_path / "img" / "run.png")
    assert note == ""
    data = out.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 20_000


def test_plot_without_a_map_still_draws_and_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_telemetry(tmp_path / "run.jsonl", straight(0, 0, 2, 0, 5))
    assert main(["plot", str(path)]) == 0
    assert (tmp_path / "run.png").read_bytes().startswith(PNG_MAGIC)
    assert "drawn without the map" in capsys.readouterr().err


def test_sonar_hits_lie_along_each_sensor_axis(tmp_path: Path) -> None:
    trace = load_trace(write_telemetry(tmp_path / "run.jsonl", np.array([[1.0, 1.0, np.pi / 2]])))
    hits = sonar_hits(trace, trace.truth)  # type: ignore[arg-type]
    # ranges [1.0, 2.0, null, 3.0]: the front sensor (0.8 m ahead, facing +y) hears 2 m ahead of it.
    assert len(hits) == 3
    assert hits[1] == pytest.approx([1.0, 1.0 + 0.8 + 2.0])
    assert hits[2] == pytest.approx([1.0, 1.0 - 0.3 - 3.0])  # the rear one, behind


def test_missing_matplotlib_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_telemetry(tmp_path / "run.jsonl", straight(0, 0, 2, 0, 5))
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib now raises ImportError
    with pytest.raises(PlotUnavailable, match=r"pip install 'wheelchaird\[plot\]'"):
        plot_telemetry(path)
    assert main(["plot", str(path)]) == 2
    assert "needs matplotlib" in capsys.readouterr().err
