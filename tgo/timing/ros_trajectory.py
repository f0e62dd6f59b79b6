"""A timed trajectory as a ``trajectory_msgs/JointTrajectory`` in a ROS 1 bag and a ROS 2 bag,
written and read with the pure-Python ``rosbags`` package (``pip install 'tgo[bags]'``; no ROS
install).

One message on ``topic`` (default ``/joint_trajectory``): the joint names, and per sample its
positions, velocities, accelerations and ``time_from_start``; the header stamp is zero, which
controllers read as "start now". The ROS 2 bag is a folder (``metadata.yaml`` and a SQLite
``.db3``, rosbag2 format version 8), the ROS 1 bag one ``.bag`` file.

Example::

    paths = write_trajectory_bags(out, timed)            # {"ros1": out/trajectory.bag, "ros2": out/trajectory_ros2}
    names, t, q, qd, qdd = read_joint_trajectory(paths["ros2"])
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from tgo.demos.bags import rosbags_api
from tgo.timing.parameterize import TimedTrajectory

__all__ = ["JOINT_TRAJECTORY", "BAG_NAMES", "write_trajectory_bags", "read_joint_trajectory", "rosbags_available"]

JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
BAG_NAMES = {"ros1": "trajectory.bag", "ros2": "trajectory_ros2"}


def rosbags_available() -> bool:
    try:
        rosbags_api()
    except ValueError:
        return False
    return True


def _message(store, ros1: bool, timed: TimedTrajectory, frame_id: str):
    types = store.types
    Point, Duration = types["trajectory_msgs/msg/JointTrajectoryPoint"], types["builtin_interfaces/msg/Duration"]
    stamp = types["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
    header = types["std_msgs/msg/Header"](**({"seq": 0} if ros1 else {}), stamp=stamp, frame_id=frame_id)
    ns = np.rint(timed.time * 1e9).astype(np.int64)
    empty = np.zeros(0, dtype=np.float64)
    points = [Point(positions=np.array(q), velocities=np.array(qd), accelerations=np.array(qdd), effort=empty,
                    time_from_start=Duration(sec=int(n // 1_000_000_000), nanosec=int(n % 1_000_000_000)))
              for q, qd, qdd, n in zip(timed.q, timed.qd, timed.qdd, ns)]
    return types[JOINT_TRAJECTORY](header=header, joint_names=list(timed.joint_names), points=points)


def write_trajectory_bags(folder: str | Path, timed: TimedTrajectory, topic: str = "/joint_trajectory",
                          frame_id: str = "", record_ns: int = 1) -> dict[str, Path]:
    """Write ``timed`` into ``folder``/trajectory.bag (ROS 1) and ``folder``/trajectory_ros2 (ROS 2,
    replaced if it exists), recorded at ``record_ns``. Returns their paths."""
    AnyReader, Stores, get_typestore = rosbags_api()
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer as Writer2

    folder = Path(folder)
    paths = {k: folder / v for k, v in BAG_NAMES.items()}
    for p in paths.values():
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    for kind, path in paths.items():
        ros1 = kind == "ros1"
        store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        msg = _message(store, ros1, timed, frame_id)
        data = store.serialize_ros1(msg, JOINT_TRAJECTORY) if ros1 else store.serialize_cdr(msg, JOINT_TRAJECTORY)
        writer = Writer1(path) if ros1 else Writer2(path, version=8, storage_plugin=StoragePlugin.SQLITE3)
        with writer:
            conn = writer.add_connection(topic, JOINT_TRAJECTORY, typestore=store)
            writer.write(conn, int(record_ns), data)
    return paths


def read_joint_trajectory(path: str | Path, topic: str | None = None):
    """The first ``JointTrajectory`` message of a bag (on ``topic``, or the only such topic):
    ``(joint_names, time_from_start (T,), positions, velocities, accelerations (T, D))``."""
    AnyReader, Stores, get_typestore = rosbags_api()
    path = Path(path)
    store = get_typestore(Stores.ROS1_NOETIC if path.suffix.lower() == ".bag" else Stores.ROS2_HUMBLE)
    with AnyReader([path], default_typestore=store) as reader:
        conns = [c for c in reader.connections if c.msgtype == JOINT_TRAJECTORY and (topic is None or c.topic == topic)]
        if not conns:
            raise ValueError(f"bag: {path}: no {JOINT_TRAJECTORY} messages" + (f" on {topic}" if topic else ""))
        for conn, _, raw in reader.messages(connections=conns[:1]):
            msg = reader.deserialize(raw, conn.msgtype)
            break
    t = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points])
    rows = [np.array([getattr(p, f) for p in msg.points], dtype=np.float64) for f in ("positions", "velocities", "accelerations")]
    return list(msg.joint_names), t, *rows
