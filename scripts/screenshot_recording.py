"""Screenshot a Rerun recording as the web viewer opens it (an optional developer tool).

    python scripts/screenshot_recording.py outputs/planar/late_tgo_<time>/run.rrd docs/figures/rerun_planar.png
    python scripts/screenshot_recording.py runs/panda_mid/plan.rrd docs/figures/rerun_plan.png --size 1600x900

Serves the ``.rrd`` with ``rerun --serve-web`` (the rerun-sdk in this environment), opens the
viewer in headless Chromium (WebGL through SwiftShader) and drives it over the DevTools protocol
on a pipe (``--remote-debugging-pipe``: NUL-separated JSON messages on file descriptors 3 and 4,
so no websocket client and no debugging port are needed). Waiting is real time: first until the
viewer's WebAssembly has started (its canvas is shown), then until ``--settle`` seconds have
passed and two screenshots taken ``--interval`` seconds apart are identical (the viewer has
loaded the recording and stopped redrawing), at most ``--timeout`` seconds in all. However it
ends, the viewer server (in a process group of its own) is stopped and waited for before
:func:`screenshot` returns or raises.

Needs Debian's ``chromium`` (``--chromium`` or ``$CHROMIUM``, default ``/usr/bin/chromium``);
nothing here is used by the ``tgo`` package.
"""

from __future__ import annotations

import argparse
import base64
import fcntl
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

DEFAULT_CHROMIUM = "/usr/bin/chromium"


def find_chromium(explicit: str | None = None) -> str | None:
    """The Chromium executable: ``explicit``, ``$CHROMIUM``, /usr/bin/chromium or ``chromium`` on PATH."""
    for cand in (explicit, os.environ.get("CHROMIUM"), DEFAULT_CHROMIUM, shutil.which("chromium")):
        if cand and Path(cand).is_file() and os.access(cand, os.X_OK):
            return cand
    return None


def _say(message: str) -> None:
    print(f"screenshot_recording: {message}", file=sys.stderr, flush=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rerun_command() -> list[str]:
    """The viewer binary that rerun-sdk ships (``rerun_cli``, or ``$RERUN_CLI_PATH``), run itself:
    ``python -m rerun`` runs it as a child of its own, which would outlive the wrapper."""
    try:
        import rerun_cli
    except ImportError:
        rerun_cli = None
    exe = os.environ.get("RERUN_CLI_PATH") or (str(Path(rerun_cli.__file__).parent / "rerun") if rerun_cli else "")
    if exe and Path(exe).is_file() and os.access(exe, os.X_OK):
        return [exe]
    return [sys.executable, "-m", "rerun"]


def _stop(proc: subprocess.Popen, grace: float = 10.0) -> None:
    """End ``proc``, started as the leader of its own process group, and whatever it started: SIGTERM to its
    process group, SIGKILL after ``grace`` seconds; wait for it, then SIGKILL what is left of
    the group (a process group's id is not reused while any of its processes lives)."""
    def signal_group(sig: int) -> None:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:  # the whole group has ended
            pass

    signal_group(signal.SIGTERM)
    try:
        proc.wait(timeout=grace)
    except subprocess.TimeoutExpired:
        signal_group(signal.SIGKILL)
        proc.wait()
    signal_group(signal.SIGKILL)


def _wait_http(url: str, deadline: float, proc: subprocess.Popen) -> None:
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"rerun --serve-web exited with {proc.returncode}")
        try:
            with urllib.request.urlopen(url, timeout=2):
                return
        except OSError:
            time.sleep(0.25)
    raise TimeoutError(f"the web viewer did not answer at {url}")


class DevTools:
    """A minimal DevTools-protocol client over Chromium's ``--remote-debugging-pipe``."""

    def __init__(self, chromium: str, width: int, height: int, profile: str):
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()

        def fds():  # the child reads commands on fd 3 and writes replies on fd 4
            r, w = (fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in (to_child_r, from_child_w))  # above 3 and 4
            os.dup2(r, 3)  # inheritable
            os.dup2(w, 4)

        args = [chromium, "--headless=new", "--remote-debugging-pipe", "--no-sandbox", "--no-first-run",
                "--no-default-browser-check", "--disable-extensions", "--hide-scrollbars", "--mute-audio",
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
                f"--window-size={width},{height}", f"--user-data-dir={profile}", "about:blank"]
        self.proc = subprocess.Popen(args, preexec_fn=fds, close_fds=False,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_child_r)
        os.close(from_child_w)
        self._buf = b""
        self._next_id = 0

    def _read_message(self, deadline: float) -> dict:
        import select

        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no answer from Chromium")
            ready, _, _ = select.select([self._from_child], [], [], left)
            if ready:
                data = os.read(self._from_child, 1 << 20)
                if not data:
                    raise RuntimeError("Chromium closed the DevTools pipe")
                self._buf += data
        msg, self._buf = self._buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method: str, params: dict | None = None, tab: str | None = None, timeout: float = 60.0) -> dict:
        """One DevTools command; ``tab`` is the id of an attached page (the protocol's key for it
        is ``sessionId``), None for a browser-wide command."""
        self._next_id += 1
        msg = {"id": self._next_id, "method": method, "params": params or {}}
        if tab:
            msg["sessionId"] = tab
        os.write(self._to_child, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            reply = self._read_message(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=5.0)
        except (OSError, RuntimeError, TimeoutError):
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        os.close(self._to_child)
        os.close(self._from_child)


def screenshot(rrd: Path, out: Path, width: int = 1600, height: int = 900, settle: float = 15.0,
               interval: float = 3.0, timeout: float = 240.0, chromium: str | None = None) -> Path:
    """Write a PNG of ``rrd`` as the web viewer opens it; returns ``out``."""
    exe = find_chromium(chromium)
    if exe is None:
        raise FileNotFoundError("chromium not found: install Debian's chromium or pass --chromium")
    rrd = Path(rrd).resolve()
    if not rrd.is_file():
        raise FileNotFoundError(rrd)
    web, grpc = _free_port(), _free_port()
    deadline = time.monotonic() + timeout
    env = dict(os.environ, RERUN_ANALYTICS="false")
    server = subprocess.Popen([*_rerun_command(), "--serve-web", str(rrd), "--bind", "127.0.0.1",
                               "--web-viewer-port", str(web), "--port", str(grpc)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True)
    try:
        _wait_http(f"http://127.0.0.1:{web}/", deadline, server)
        url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
        with tempfile.TemporaryDirectory(prefix="tgo-chromium-") as profile:
            cdp = DevTools(exe, width, height, profile)
            try:
                target = cdp.call("Target.createTarget", {"url": "about:blank"})["targetId"]
                tab = cdp.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
                cdp.call("Emulation.setDeviceMetricsOverride",
                         {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False}, tab)
                cdp.call("Page.navigate", {"url": url}, tab)
                started = "document.getElementById('the_canvas_id')?.classList.contains('visible') === true"
                left = lambda: max(deadline - time.monotonic(), 1.0)  # noqa: E731
                while not cdp.call("Runtime.evaluate", {"expression": started, "returnByValue": True},
                                   tab, timeout=left())["result"].get("value"):
                    if time.monotonic() > deadline:
                        raise TimeoutError("the viewer's WebAssembly did not start")
                    time.sleep(0.5)
                t_ready = time.monotonic()
                _say(f"viewer started after {t_ready - deadline + timeout:.0f} s")
                previous = None
                while True:
                    time.sleep(interval)
                    shot = cdp.call("Page.captureScreenshot", {"format": "png"}, tab, timeout=left())["data"]
                    settled = time.monotonic() - t_ready >= settle
                    if settled and shot == previous:
                        _say(f"two equal screenshots {interval:.0f} s apart at {time.monotonic() - t_ready:.0f} s")
                        break
                    if time.monotonic() > deadline:
                        _say(f"no two equal screenshots within --timeout {timeout:.0f} s: writing the last one")
                        break
                    _say(f"screenshot at {time.monotonic() - t_ready:.0f} s: {'unchanged' if shot == previous else 'changed'}")
                    previous = shot
            finally:
                cdp.close()
    finally:
        _stop(server)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(base64.b64decode(shot))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("rrd", type=Path, help="the .rrd recording")
    p.add_argument("out", type=Path, help="the PNG to write")
    p.add_argument("--size", default="1600x900", help="viewport WIDTHxHEIGHT in pixels (default 1600x900)")
    p.add_argument("--settle", type=float, default=15.0, help="seconds to wait after the viewer started (default 15)")
    p.add_argument("--interval", type=float, default=3.0, help="seconds between the screenshots compared (default 3)")
    p.add_argument("--timeout", type=float, default=240.0, help="give up after this many seconds (default 240)")
    p.add_argument("--chromium", default=None, help=f"Chromium executable (default $CHROMIUM or {DEFAULT_CHROMIUM})")
    a = p.parse_args(argv)
    try:
        w, h = (int(v) for v in a.size.lower().split("x"))
    except ValueError:
        p.error(f"--size: expected WIDTHxHEIGHT, got {a.size!r}")
    try:
        out = screenshot(a.rrd, a.out, w, h, a.settle, a.interval, a.timeout, a.chromium)
    except (FileNotFoundError, RuntimeError, TimeoutError) as exc:
        print(f"screenshot_recording: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    for _sig in (signal.SIGTERM, signal.SIGHUP):  # as SystemExit, so that screenshot() stops its server
        signal.signal(_sig, lambda signum, frame: sys.exit(128 + signum))
    sys.exit(main())
