"""The shipped planar demonstration set: reproducible from its script, and shaped like Fig. 2(a)."""

import importlib.util
from pathlib import Path

import numpy as np

import tgo
from tgo.optim.plan_quality import phase_thirds

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "make_planar_demos.py"


def load_script():
    spec = importlib.util.spec_from_file_location("make_planar_demos", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_shipped_set_is_reproducible_from_the_script():
    shipped = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz"))
    made = load_script().make_demos(seed=shipped.metadata["seed"])
    assert shipped.num_demos == 10 and len(set(shipped.lengths)) > 1  # durations differ: DTW has work
    for a, b in zip(shipped.trajectories, made.trajectories):
        # to round-off: numpy releases may differ in the last bit of their transcendental functions
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-14)


def test_spread_is_large_early_and_small_at_the_end():
    robot = tgo.Robot.builtin("planar3")
    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().resample(60)
    guide = tgo.TrajectoryDistribution(robot, demos, cov_floor=1e-6).condition()
    sigma = guide.var_max_ee[0].sqrt().numpy()
    first, _, last = (sigma[s].mean() for s in phase_thirds(60))
    assert first > 5 * last, (first, last)
    assert sigma.max() > 0.15 and sigma[-5:].max() < 0.02
    # point to point: every demo starts and ends at the same configuration
    raw = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).trajectories
    assert max(np.abs(t[0] - raw[0][0]).max() for t in raw) < 1e-12
    assert max(np.abs(t[-1] - raw[0][-1]).max() for t in raw) < 1e-12
