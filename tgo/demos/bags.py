"""Demonstrations from ROS bags of ``sensor_msgs/JointState``, ROS 1 (``.bag``) and ROS 2 (``.db3``, ``.mcap``
or a bag folder with ``metadata.yaml``), read with the pure-Python ``rosbags`` package (no ROS install;
``pip install 'tgo[bags]'``).

Example::

    from tgo.demos import bags
    print(bags.bag_info("teach_1.bag"))               # topics, counts, duration, joint names, rates
    segments = bags.read_demonstrations("teach_1.bag", ["joint1", "joint2", "joint3"],
                                        topic="/joint_states", split_gap=1.0, trim_still=1e-3)
    for s in segments:                                  # one per demonstration
        print(s.t.shape, s.q.shape)                      # (T,), (T, D) in the order of the names asked for

How a bag becomes demonstrations (:func:`read_demonstrations`):

1. Joints are matched by name: joints the robot lacks are ignored; a robot joint absent from the
   messages is an error that names it. Messages that lack one of the robot's joints (another
   publisher on the same topic, e.g. a gripper) are skipped and counted.
2. Time is the header stamp. If any message has an unset (zero) stamp, the bag's record times are
   used for all messages instead.
3. Messages are sorted by time (stable, so out-of-order stamps are put in order); of messages with
   the same stamp the one recorded last is kept.
4. With ``split_gap`` (s), a gap in time longer than it starts a new demonstration.
5. With ``trim_still`` (rad, or m for prismatic joints), resting samples at the start and at the end of
   each demonstration are dropped: the demonstration starts at the last sample that is still within
   ``trim_still`` of the first one in every joint (so the resting pose itself is kept once) and ends
   likewise at the first sample within ``trim_still`` of the last.

:func:`tgo.inputs.load_demonstrations` then puts each demonstration on a uniform time grid of the same
sample count (:func:`tgo.demos.time_alignment.uniform_in_time`), as it does for CSV files.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["BAG_SUFFIXES", "JOINT_STATE", "BagSegment", "bag_info", "is_bag", "read_demonstrations", "rosbags_api",
           "write_joint_states"]

BAG_SUFFIXES = (".bag", ".db3", ".mcap")
JOINT_STATE = "sensor_msgs/msg/JointState"


@dataclasses.dataclass(frozen=True)
class BagSegment:
    """One demonstration read from a bag: times ``t`` (T,) in s from its first sample, joint values
    ``q`` (T, D) in the order asked for, and what was skipped on the way."""

    t: np.ndarray
    q: np.ndarray
    topic: str
    stamps: str  # "header" or "record"
    skipped: int  # messages without all of the requested joints
    trimmed: tuple[int, int]  # resting samples dropped at the start and the end


def is_bag(path: str | Path) -> bool:
    """A ROS 1 or ROS 2 bag file, or a ROS 2 bag folder (with ``metadata.yaml``)."""
    p = Path(path)
    return p.suffix.lower() in BAG_SUFFIXES or (p.is_dir() and (p / "metadata.yaml").is_file())


def rosbags_api():
    """rosbags' ``AnyReader``, ``Stores`` and ``get_typestore``, or ValueError saying how to install it."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ValueError("bag: reading ROS bags needs the 'rosbags' package: pip install 'tgo[bags]'") from None
    return AnyReader, Stores, get_typestore


def _reader(path: Path):
    AnyReader, Stores, get_typestore = rosbags_api()
    if not path.exists():
        raise ValueError(f"bag: file not found: {path}")
    store = Stores.ROS1_NOETIC if path.suffix.lower() == ".bag" else Stores.ROS2_HUMBLE
    return AnyReader([path], default_typestore=get_typestore(store))


def _fail_read(path: Path, exc: Exception) -> ValueError:
    text = " ".join(str(exc).split()) or "no detail"
    return ValueError(f"bag: {path}: cannot read it as a ROS bag ({type(exc).__name__}: {text})")


def _joint_state_topics(reader) -> dict[str, list]:
    topics: dict[str, list] = {}
    for c in reader.connections:
        if c.msgtype == JOINT_STATE:
            topics.setdefault(c.topic, []).append(c)
    return topics


def _pick_topic(path: Path, reader, topic: str | None) -> tuple[str, list]:
    js = _joint_state_topics(reader)
    every = sorted({c.topic for c in reader.connections})
    if topic is None:
        if len(js) != 1:
            found = f"several, {sorted(js)}" if js else f"none (topics {every})"
            raise ValueError(f"bag: {path}: expected one {JOINT_STATE} topic, found {found}; name it with --topic")
        topic = next(iter(js))
    if topic not in js:
        if topic in every:
            kind = next(c.msgtype for c in reader.connections if c.topic == topic)
            raise ValueError(f"bag: {path}: topic '{topic}' holds {kind}, expected {JOINT_STATE}")
        raise ValueError(f"bag: {path}: no topic '{topic}'; the bag has {every}")
    return topic, js[topic]


def _joint_states(path: Path, joint_names: Sequence[str], topic: str | None):
    """(topic, stamps ns (K,), record ns (K,), q (K, D), skipped, names seen) of a bag's JointState messages."""
    joint_names = list(joint_names)
    try:
        with _reader(path) as reader:
            topic, conns = _pick_topic(path, reader, topic)
            stamps, record, rows, skipped, seen = [], [], [], 0, set()
            order_of: dict[tuple[str, ...], list[int] | None] = {}
            for k, (conn, t_rec, raw) in enumerate(reader.messages(connections=conns)):
                msg = reader.deserialize(raw, conn.msgtype)
                names = tuple(msg.name)
                if len(msg.position) != len(names):
                    raise ValueError(f"bag: {path}: topic '{topic}', message {k}: {len(msg.position)} positions "
                                     f"for {len(names)} joint names")
                if names not in order_of:
                    seen.update(names)
                    order_of[names] = [names.index(j) for j in joint_names] if set(joint_names) <= set(names) else None
                idx = order_of[names]
                if idx is None:
                    skipped += 1
                    continue
                rows.append(np.asarray(msg.position, dtype=np.float64)[idx])
                stamps.append(int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec))
                record.append(int(t_rec))
    except ValueError as exc:
        if str(exc).startswith("bag:"):
            raise
        raise _fail_read(path, exc) from None
    except Exception as exc:  # rosbags raises its own reader, serde and struct errors for damaged files
        raise _fail_read(path, exc) from None
    if not rows:
        missing = [j for j in joint_names if j not in seen]
        if missing:
            raise ValueError(f"bag: {path}: topic '{topic}': robot joint(s) {missing} not in the messages "
                             f"(they name {sorted(seen)})")
        raise ValueError(f"bag: {path}: topic '{topic}': no message holds all of the joints {joint_names}")
    return topic, np.array(stamps, np.int64), np.array(record, np.int64), np.stack(rows), skipped


def _trim(q: np.ndarray, still: float) -> tuple[int, int]:
    """First and one-past-last sample kept after dropping resting samples at both ends."""
    start_moves = np.flatnonzero(np.abs(q - q[0]).max(1) > still)
    end_moves = np.flatnonzero(np.abs(q - q[-1]).max(1) > still)
    if start_moves.size == 0:
        return 0, 0
    return int(start_moves[0]) - 1, int(end_moves[-1]) + 2


def read_demonstrations(
    path: str | Path,
    joint_names: Sequence[str],
    topic: str | None = None,
    split_gap: float | None = None,
    trim_still: float | None = None,
) -> list[BagSegment]:
    """The demonstrations of one bag (see the module docstring): one, or one per segment split by a
    gap in time longer than ``split_gap`` s. ``topic`` defaults to the bag's only JointState topic.
    Raises ValueError naming the file and the item for everything it cannot use."""
    path = Path(path)
    if split_gap is not None and not split_gap > 0:
        raise ValueError(f"--split-gap: expected a positive number of seconds, got {split_gap}")
    if trim_still is not None and not trim_still >= 0:
        raise ValueError(f"--trim-still: expected a threshold >= 0, got {trim_still}")
    topic, stamps, record, q, skipped = _joint_states(path, joint_names, topic)
    source = "header" if (stamps > 0).all() else "record"
    ns = stamps if source == "header" else record
    if len(ns) < 2:
        raise ValueError(f"bag: {path}: topic '{topic}' has {len(ns)} usable message, expected at least 2")
    order = np.argsort(ns, kind="stable")
    ns, q = ns[order], q[order]
    last = np.r_[ns[1:] != ns[:-1], True]  # of equal stamps, the one recorded last
    ns, q = ns[last], q[last]
    t = (ns - ns[0]) * 1e-9  # (K,) s, from integer ns so that epoch stamps keep their resolution
    cuts = [0, len(t)]
    if split_gap is not None:
        cuts = [0, *(np.flatnonzero(np.diff(t) > split_gap) + 1).tolist(), len(t)]
    out = []
    for s, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
        what = f"bag: {path}: topic '{topic}'" + (f", segment {s}" if len(cuts) > 2 else "")
        ts, qs = t[a:b], q[a:b]
        lo, hi = (0, len(ts)) if trim_still is None else _trim(qs, trim_still)
        if hi - lo < 2:
            still = "" if trim_still is None else f" after trimming samples still within {trim_still:g} of the ends"
            raise ValueError(f"{what}: {hi - lo} distinct sample(s){still}, expected at least 2")
        out.append(BagSegment(ts[lo:hi] - ts[lo], qs[lo:hi], topic, source, skipped, (lo, len(ts) - hi)))
    return out


def bag_info(path: str | Path) -> dict:
    """A summary of a bag: duration, and per topic its type, message count and record rate; for
    JointState topics the joint names of the first message and the rate of the header stamps."""
    path = Path(path)
    try:
        with _reader(path) as reader:
            topics, first, last = {}, None, None
            for name in sorted({c.topic for c in reader.connections}):
                conns = [c for c in reader.connections if c.topic == name]
                rec, stamps, joints = [], [], None
                for conn, t_rec, raw in reader.messages(connections=conns):
                    rec.append(t_rec)
                    if conn.msgtype == JOINT_STATE:
                        msg = reader.deserialize(raw, conn.msgtype)
                        stamps.append(int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec))
                        joints = list(msg.name) if joints is None else joints
                if rec:
                    first = min(rec[0], first if first is not None else rec[0])
                    last = max(rec[-1], last if last is not None else rec[-1])
                entry = {"type": conns[0].msgtype, "messages": len(rec), "rate_hz": _rate(rec)}
                if conns[0].msgtype == JOINT_STATE:
                    entry["joint_names"] = joints or []
                    entry["header_stamp_rate_hz"] = _rate(sorted(stamps))
                topics[name] = entry
            duration = 0.0 if first is None else (last - first) * 1e-9  # first to last record time
    except ValueError as exc:
        if str(exc).startswith("bag:"):
            raise
        raise _fail_read(path, exc) from None
    except Exception as exc:
        raise _fail_read(path, exc) from None
    return {"file": str(path), "kind": "ROS 1 bag" if path.suffix.lower() == ".bag" else "ROS 2 bag",
            "duration_s": duration, "topics": topics}


def _rate(ns: Sequence[int]) -> float | None:
    """Messages per second over the span of the times (ns), or None below 2 distinct times."""
    if len(ns) < 2 or ns[-1] == ns[0]:
        return None
    return (len(ns) - 1) / ((ns[-1] - ns[0]) * 1e-9)


def write_joint_states(
    path: str | Path,
    stamps_ns: Sequence[int],
    names: Sequence[str] | Sequence[Sequence[str]],
    positions: np.ndarray,
    topic: str = "/joint_states",
    record_ns: Sequence[int] | None = None,
    storage: str = "db3",
) -> Path:
    """Write a bag of JointState messages with rosbags' own writers: ROS 1 for a ``.bag`` path, else a
    ROS 2 bag folder with ``storage`` ``"db3"`` or ``"mcap"`` (the storage file is
    ``<folder>/<folder name>.db3|.mcap``). ``positions`` is (K, J); ``names`` J names, or K lists of
    names (one per message); ``record_ns`` the record times (default: the stamps). Returns the path."""
    AnyReader, Stores, get_typestore = rosbags_api()
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer as Writer2

    path = Path(path)
    positions = np.asarray(positions, dtype=np.float64)
    per_msg = [list(n) for n in names] if names and not isinstance(names[0], str) else [list(names)] * len(positions)
    record_ns = list(stamps_ns) if record_ns is None else list(record_ns)
    ros1 = path.suffix.lower() == ".bag"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    JointState, Header, Time = (store.types[k] for k in (JOINT_STATE, "std_msgs/msg/Header", "builtin_interfaces/msg/Time"))
    if ros1:
        writer = Writer1(path)
    else:
        if storage not in ("db3", "mcap"):
            raise ValueError(f"bag: storage: expected 'db3' or 'mcap', got {storage!r}")
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    with writer:
        conn = writer.add_connection(topic, JOINT_STATE, typestore=store)
        for k, (ns, rec, row) in enumerate(zip(stamps_ns, record_ns, positions)):
            stamp = Time(sec=int(ns) // 1_000_000_000, nanosec=int(ns) % 1_000_000_000)
            header = Header(seq=k, stamp=stamp, frame_id="") if ros1 else Header(stamp=stamp, frame_id="")
            empty = np.zeros(0, dtype=np.float64)
            msg = JointState(header=header, name=per_msg[k], position=np.array(row[: len(per_msg[k])]),
                             velocity=empty, effort=empty)
            data = store.serialize_ros1(msg, JOINT_STATE) if ros1 else store.serialize_cdr(msg, JOINT_STATE)
            writer.write(conn, int(rec), data)
    return path
