"""Writes the malformed-input corpus of tests/test_cli.py (the text files are committed as they
are; this script writes the binary .npz ones). Run: python tests/corpus/make_corpus.py"""

from pathlib import Path

import numpy as np

import tgo

HERE = Path(__file__).parent


def good_demos(dof: int = 3, M: int = 3, T: int = 20) -> list[np.ndarray]:
    t = np.linspace(0.0, 1.0, T)[:, None]
    return [np.hstack([0.3 * np.sin(t + k) + 0.1 * j for j in range(dof)]) for k in range(M)]


def main() -> None:
    demos = good_demos()
    base = tgo.Demonstrations(demos)
    base.save(HERE / "demos_ok.npz")
    tgo.Demonstrations(good_demos(dof=2)).save(HERE / "demos_wrong_dof.npz")
    tgo.Demonstrations(demos + [demos[1].copy()]).save(HERE / "demos_duplicate.npz")
    arrays = dict(np.load(HERE / "demos_ok.npz"))
    bad = dict(arrays)
    bad["traj_001"] = bad["traj_001"].copy()
    bad["traj_001"][4, 2] = np.nan
    np.savez(HERE / "demos_nan.npz", **bad)
    np.savez(HERE / "demos_missing_meta.npz", **{k: v for k, v in arrays.items() if k != "meta"})
    one = dict(arrays, meta=np.array([1, 1, 3, 0]), names=np.array(["demo_000"]))
    np.savez(HERE / "demos_one.npz", **{k: v for k, v in one.items() if k not in ("traj_001", "traj_002")})
    np.savez(HERE / "demos_bad_version.npz", **dict(arrays, meta=np.array([99, 3, 3, 0])))
    np.savez(HERE / "demos_pickle.npz", traj_000=np.array([{"a": 1}], dtype=object))
    (HERE / "demos_not_a_zip.npz").write_text("this is not a zip archive\n")
    plain_and_bags(demos)


def plain_and_bags(demos: list[np.ndarray]) -> None:
    """Plain-array .npz files and ROS bags (written with rosbags' own writers)."""
    import tempfile

    from tgo.demos.bags import write_joint_states

    q = np.stack(demos)  # (3, 20, 3)
    bad = q.copy()
    bad[2, 7, 1] = np.inf
    np.savez(HERE / "plain_nan.npz", demos=bad)
    np.savez(HERE / "plain_rank.npz", demos=q[None])
    np.savez(HERE / "plain_one.npz", demos=q[:1])
    np.savez(HERE / "plain_ambiguous.npz", left=q, right=q + 0.1)
    np.savez(HERE / "plain_wrong_dof.npz", demos=q[..., :2])
    names = ["joint1", "joint2", "joint3"]
    ns = 1_700_000_000 * 10**9 + np.arange(20) * 50_000_000
    for name, topic, joints, count in (("bag_no_topic", "/arm/joint_states", names, 20),
                                       ("bag_missing_joint", "/joint_states", names[:2], 20),
                                       ("bag_one_message", "/joint_states", names, 1)):
        (HERE / f"{name}.bag").unlink(missing_ok=True)
        write_joint_states(HERE / f"{name}.bag", ns[:count], joints, q[0, :count], topic=topic)
    whole = (HERE / "bag_no_topic.bag").read_bytes()
    (HERE / "bag_truncated.bag").write_bytes(whole[: len(whole) // 2])
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_joint_states(Path(tmp) / "ros2", ns, names, q[0], storage="mcap")
        whole = (folder / "ros2.mcap").read_bytes()
    (HERE / "bag_truncated.mcap").write_bytes(whole[: len(whole) // 2])


if __name__ == "__main__":
    main()
