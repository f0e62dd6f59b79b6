"""Write the UR5 example of the README (``tgo/data/ur5_example/``), seeded: five demonstrations of
a sweep over a table as CSV files (time + the six joints), a point cloud of a box standing under
the middle of the sweep, and a YAML scene with the table and
a ball put on the demonstrations' mean path halfway through. The table top lies 5 mm below the
mounting plane: the fitted sphere of the UR5's shoulder reaches 2.4 mm below it (its flat
bottom is covered by one round sphere).

The demonstrations turn the shoulder from one side to the other while the shoulder and elbow
lift the hand over the box; they differ in how high and when they lift (the middle of the motion
varies, its ends agree), plus a small smooth jitter per demonstration, as a person guiding the arm
by hand would. Run from the repository root::

    python scripts/make_ur5_example.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import yaml

from tgo.scene.pointcloud import save_point_cloud
from tgo.robot.robot import Robot
from tgo.robot.packages import find_example_robot_data

OUT = Path(__file__).resolve().parents[1] / "tgo" / "data" / "ur5_example"
JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
START = np.array([-0.9, -1.25, 1.55, -1.87, -1.57, 0.0])
GOAL = np.array([0.9, -1.25, 1.55, -1.87, -1.57, 0.6])
SAMPLES, DURATION = 101, 2.0


def min_jerk(s: np.ndarray) -> np.ndarray:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def demonstration(rng: np.random.Generator) -> np.ndarray:
    """(SAMPLES, 6) joint values: start to goal with a lift in the middle."""
    s = np.linspace(0.0, 1.0, SAMPLES)
    q = START + (GOAL - START) * min_jerk(s)[:, None]
    centre = 0.5 + rng.uniform(-0.06, 0.06)
    width = 0.22 + rng.uniform(-0.03, 0.03)
    bump = np.exp(-0.5 * ((s - centre) / width) ** 2) * np.sin(np.pi * s)  # zero at both ends
    lift = rng.uniform(0.85, 1.15)
    q[:, 1] += -0.32 * lift * bump  # shoulder lifts the upper arm
    q[:, 2] += -0.18 * lift * bump  # elbow opens
    q[:, 3] += 0.50 * lift * bump  # wrist keeps the hand pointing down
    for j in range(6):  # a smooth jitter of a few milliradians, zero at the ends
        k = rng.integers(1, 4)
        q[:, j] += rng.uniform(-0.01, 0.01) * np.sin(k * np.pi * s)
    return q


def main() -> None:
    rng = np.random.default_rng(7)
    OUT.mkdir(parents=True, exist_ok=True)
    urdf = find_example_robot_data() / "robots" / "ur_description" / "urdf" / "ur5_robot.urdf"
    robot = Robot.from_urdf(urdf, end_effector="tool0", body_spheres=None)
    t = np.linspace(0.0, DURATION, SAMPLES)
    demos = [demonstration(rng) for _ in range(5)]
    for i, q in enumerate(demos, 1):
        np.savetxt(OUT / f"demo_{i}.csv", np.hstack([t[:, None], q]), delimiter=",",
                   header="time," + ",".join(JOINTS), comments="", fmt="%.8f")
    ee = np.stack([robot.end_effector(torch.as_tensor(q))[0].numpy() for q in demos])  # (5, SAMPLES, 3)
    mean = ee.mean(0)
    mid = mean[SAMPLES // 2]
    # a box under the middle of the sweep (the reason the demonstrations lift), as a scanned surface
    half = np.array([0.06, 0.08, 0.5 * max(mid[2] - 0.16, 0.05)])
    centre = np.array([mid[0], mid[1], half[2]])
    faces = []
    g = np.linspace(-1.0, 1.0, 13)
    u, v = np.meshgrid(g, g)
    for axis in range(3):
        for sign in (-1.0, 1.0):
            if axis == 2 and sign < 0:
                continue  # the bottom face stands on the table, the scanner does not see it
            pts = np.zeros((u.size, 3))
            others = [a for a in range(3) if a != axis]
            pts[:, axis] = sign
            pts[:, others[0]], pts[:, others[1]] = u.ravel(), v.ravel()
            faces.append(pts)
    box = np.unique(np.concatenate(faces), axis=0) * half + centre
    box += rng.normal(0.0, 0.002, box.shape)  # sensor noise
    save_point_cloud(OUT / "box.ply", box)
    # the ball: on the mean path halfway through, so that the plan must leave the
    # demonstrations there and come back to them
    k = SAMPLES // 2
    scene = {
        "units": "m",
        "boxes": [{"name": "table", "center": [0.0, 0.0, -0.025], "size": [2.0, 2.0, 0.04], "rpy": [0, 0, 0]}],
        "spheres": [{"name": "ball", "center": [round(float(x), 4) for x in mean[k]], "radius": 0.06}],
    }
    (OUT / "scene.yaml").write_text(
        "# The UR5 example's table (its top 5 mm below the UR5's mounting plane z = 0, which the fitted\n"
        "# shoulder sphere reaches below by 2.4 mm) and a ball on the demonstrations' mean path;\n"
        "# written by scripts/make_ur5_example.py\n"
        + yaml.safe_dump(scene, sort_keys=False, default_flow_style=None))
    print(f"wrote {OUT}: 5 demonstrations, box point cloud ({len(box)} points), scene.yaml; "
          f"mean path height {mean[:, 2].min():.3f}-{mean[:, 2].max():.3f} m, ball at {scene['spheres'][0]['center']}")


if __name__ == "__main__":
    main()
