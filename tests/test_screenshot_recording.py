"""scripts/screenshot_recording.py: the optional viewer-screenshot tool (Chromium needed for the real run)."""

from __future__ import annotations

import importlib.util
import os
import signal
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


def _running(marker: str) -> list[int]:
    """The ids of the live (not zombie) processes whose command line holds ``marker``."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if marker.encode() in cmdline and state != "Z":
            pids.append(int(entry.name))
    return pids


@pytest.mark.skipif(not Path("/proc/self/cmdline").is_file(), reason="lists processes through /proc")
def test_the_viewer_server_is_gone_when_screenshot_returns(tmp_path, monkeypatch):
    """However screenshot() ends (here: the browser fails once the viewer answers), the
    ``rerun --serve-web`` it started, and what that started, no longer run. Needs no Chromium."""
    path = tmp_path / "server_check.rrd"  # its path marks the server's command line
    with Recording(path, application_id="tgo_screenshot_test") as rec:
        rec.log_costs("tgo", {"total": np.linspace(2.0, 1.0, 5)})
    marker = str(path.resolve())

    def no_browser(*args, **kwargs):
        assert _running(marker), "the viewer server should be up before the browser starts"
        raise RuntimeError("no browser in this test")

    monkeypatch.setattr(shot, "find_chromium", lambda explicit=None: "/bin/true")
    monkeypatch.setattr(shot, "DevTools", no_browser)
    try:
        with pytest.raises(RuntimeError, match="no browser in this test"):
            shot.screenshot(path, tmp_path / "shot.png", timeout=60.0)
        assert _running(marker) == [], "rerun --serve-web still runs after screenshot() returned"
        assert not (tmp_path / "shot.png").exists()
    finally:
        for pid in _running(marker):  # what this test started, should it fail
            os.kill(pid, signal.SIGKILL)
