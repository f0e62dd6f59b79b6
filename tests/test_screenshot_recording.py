"""scripts/screenshot_recording.py: the optional viewer-screenshot tool (Chromium needed for the real run)."""

from __future__ import annotations

import importlib.util
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from tgo.viz.recording import Recording

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("screenshot_recording", ROOT / "scripts" / "screenshot_recording.py")
shot = importlib.util.module_from_spec(spec)
sys.modules["screenshot_recording"] = shot
spec.loader.exec_module(shot)


def test_bad_inputs_exit_2_with_one_line(tmp_path, capsys):
    assert shot.main([str(tmp_path / "missing.rrd"), str(tmp_path / "out.png"), "--chromium", "/usr/bin/chromium"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("screenshot_recording:")
    assert not (tmp_path / "out.png").exists()
    with pytest.raises(SystemExit):
        shot.main([str(tmp_path / "missing.rrd"), str(tmp_path / "out.png"), "--size", "wide"])


def test_find_chromium_rejects_a_missing_executable(tmp_path, monkeypatch):
    monkeypatch.setenv("CHROMIUM", str(tmp_path / "nope"))
    monkeypatch.setattr(shot, "DEFAULT_CHROMIUM", str(tmp_path / "nope"))
    monkeypatch.setenv("PATH", str(tmp_path))
    assert shot.find_chromium(str(tmp_path / "nope")) is None


@pytest.mark.slow
@pytest.mark.skipif(shot.find_chromium() is None, reason="needs Debian's chromium")
def test_screenshot_of_a_small_recording(tmp_path):
    path = tmp_path / "small.rrd"
    s = np.linspace(0.0, 1.0, 12)
    with Recording(path, application_id="tgo_screenshot_test") as rec:
        rec.log_path("tgo", np.stack([s, np.sin(3 * s)], -1))
        rec.log_spheres([[0.5, 0.2]], [0.1])
        rec.log_costs("tgo", {"total": np.linspace(2.0, 1.0, 5)})
    out = shot.screenshot(path, tmp_path / "shot.png", width=640, height=360, settle=2.0, interval=2.0, timeout=240.0)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert struct.unpack(">II", data[16:24]) == (640, 360)  # IHDR width, height: the requested viewport
