"""Benchmark of loading robots of one's own: ``tgo info`` on example-robot-data URDFs.

Each call runs the console script in a fresh interpreter (``python -m tgo.cli info URDF``), as a
user would: imports, URDF parsing, mesh loading and the sphere fit included. It reports the wall
time of each call and the child's own peak memory (``VmHWM``, not ``ru_maxrss``, which a child
inherits from its parent at fork).

Example::

    from tgo.experiments.bench.robots import bench_urdf_info
    bench_urdf_info(1, ["ur_description/urdf/ur5_robot.urdf"])["ur_description/urdf/ur5_robot.urdf"]["median_s"]
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from typing import Sequence

from tgo.robot.packages import find_example_robot_data

__all__ = ["URDF_INFO_ROBOTS", "bench_urdf_info"]

# an encoding declaration with .dae meshes, a package:/// path with a large tree, mimic fingers
URDF_INFO_ROBOTS = ("ur_description/urdf/ur5_robot.urdf", "talos_data/robots/talos_full_v2.urdf",
                    "panda_description/urdf/panda.urdf")

_PEAK_KB = "int(open('/proc/self/status').read().split('VmHWM:')[1].split()[0])"
_LAUNCHER = ("import atexit, runpy, sys; atexit.register(lambda: print('peak_kb', " + _PEAK_KB + ", file=sys.stderr)); "
             "runpy.run_module('tgo.cli', run_name='__main__', alter_sys=True)")


def bench_urdf_info(repeats: int, robots: Sequence[str] = URDF_INFO_ROBOTS) -> dict:
    """``{urdf: {"seconds": [...], "median_s", "peak_mb", "exit_code"}}`` for ``tgo info`` on each
    URDF (paths relative to example-robot-data's ``robots`` folder), ``repeats`` calls each."""
    root = find_example_robot_data() / "robots"
    out = {}
    for name in robots:
        seconds, peak_mb, code = [], 0.0, 0
        for _ in range(max(1, repeats)):
            t = time.perf_counter()
            r = subprocess.run([sys.executable, "-c", _LAUNCHER, "info", str(root / name)], capture_output=True, text=True)
            seconds.append(time.perf_counter() - t)
            code = r.returncode
            if "peak_kb" in r.stderr:
                peak_mb = max(peak_mb, int(r.stderr.split("peak_kb")[-1].split()[0]) / 1024)
        out[name] = {"seconds": seconds, "median_s": statistics.median(seconds), "peak_mb": peak_mb, "exit_code": code}
    return out
