"""The broad phase for large sphere sets: distances exact within the reach (against a dense
float64 search), at least the reach beyond it, the same plans as the plain search, and one graph."""

from __future__ import annotations

import contextlib
import numpy as np
import pytest
import torch

import tgo
from tgo.scene import broadphase

from common import PLANAR_WEIGHTS, planar_guide


def _slab(n, seed, size=(1.5, 1.0), thickness=0.02, radius=(0.004, 0.01)):
    """A random sphere set over a thin 3-D slab (a table top scan), continuous positions so that
    the nearest sphere of a query is unique with probability 1."""
    rng = np.random.default_rng(seed)
    c = rng.uniform([0.0, -size[1] / 2, 0.0], [size[0], size[1] / 2, thickness], size=(n, 3))
    r = rng.uniform(*radius, size=n)
    return torch.tensor(c), torch.tensor(r)


def _dense(points: np.ndarray, centers: np.ndarray, radii: np.ndarray):
    """Every point against every sphere in float64: the two smallest distances and the gradient."""
    diff = points[:, :, None, :] - centers[:, None, :, :]
    dist = np.linalg.norm(diff, axis=-1)
    sd = dist - radii[:, None, :]
    order = np.argsort(sd, axis=-1)
    first = np.take_along_axis(sd, order[..., :1], -1)[..., 0]
    second = np.take_along_axis(sd, order[..., 1:2], -1)[..., 0]
    near = np.take_along_axis(diff, order[..., :1, None], 2)[:, :, 0]
    return first, second, near / np.linalg.norm(near, axis=-1, keepdims=True)


def _queries(B, Q, seed):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(B, Q, 3, generator=g, dtype=torch.float64) * torch.tensor([1.8, 1.3, 0.4], dtype=torch.float64) \
        + torch.tensor([-0.15, -0.65, -0.1], dtype=torch.float64)


def _check_exact_within(scene, hashed, points, reach, centers, radii, valid):
    d, g = hashed.signed_distance(points)
    ref, second, ref_g = [], [], []
    for b in range(points.shape[0]):
        keep = valid[b].numpy()
        f, s, gr = _dense(points[b : b + 1].numpy(), centers[b : b + 1, keep].numpy(), radii[b : b + 1, keep].numpy())
        ref.append(f[0]), second.append(s[0]), ref_g.append(gr[0])
    ref, second, ref_g = np.stack(ref), np.stack(second), np.stack(ref_g)
    within = ref < reach
    unique = within & (second - ref > 1e-5)  # float32 search: a tie within round-off may pick either
    assert within.sum() > 100 and (~within).sum() > 100  # both regimes are exercised
    np.testing.assert_allclose(d.numpy()[within], ref[within], rtol=0, atol=1e-5)
    np.testing.assert_allclose(d.numpy()[unique], ref[unique], rtol=0, atol=1e-12)
    np.testing.assert_allclose(g.numpy()[unique], ref_g[unique], rtol=0, atol=1e-9)
    assert (d.numpy()[~within] >= reach - 1e-12).all()
    # the plain search of the same scene agrees where the broad phase must be exact
    d0, g0 = scene.signed_distance(points)
    np.testing.assert_allclose(d.numpy()[unique], d0.numpy()[unique], rtol=0, atol=1e-12)


@pytest.mark.parametrize("reach, thickness", [(0.03, 0.02), (0.06, 0.02), (0.04, 0.3)])
def test_distances_are_exact_within_the_reach(reach, thickness):
    c, r = _slab(6000, seed=3, thickness=thickness)
    scene = tgo.Scene.spheres(c, r)
    hashed = scene.broad_phase(reach)
    sph = hashed.primitives["sphere"]
    assert "cell_slots" in sph, "the slab is large against the reach: the grid must be used"
    S, W = sph["cell_slots"].shape[1], sph["cell_window"][0].numel()
    assert broadphase.GATHER_COST * W * S <= 0.5 * c.shape[0]
    assert W == (9 if thickness < reach else 27)  # a flat cloud searches one layer of cells
    _check_exact_within(scene, hashed, _queries(1, 2000, seed=int(reach * 100)), reach, c[None], r[None],
                        torch.ones(1, c.shape[0], dtype=torch.bool))


def test_a_batch_of_clouds_with_padding():
    (c1, r1), (c2, r2) = _slab(5000, seed=1), _slab(3500, seed=2, size=(1.2, 0.8))
    scene = tgo.Scene.stack([tgo.Scene.spheres(c1, r1), tgo.Scene.spheres(c2, r2)])
    hashed = scene.broad_phase(0.04)
    assert "cell_slots" in hashed.primitives["sphere"]
    sph = scene.primitives["sphere"]
    _check_exact_within(scene, hashed, _queries(2, 1500, seed=5), 0.04, sph["centers"], sph["radii"], sph["valid"])
    # dropping a problem (the planner's drop-out of converged ones) keeps the grid right
    one = hashed.take(torch.tensor([1]))
    d, _ = one.signed_distance(_queries(1, 500, seed=6))
    d0, _ = scene.take(torch.tensor([1])).signed_distance(_queries(1, 500, seed=6))
    within = d0 < 0.04
    np.testing.assert_allclose(d[within].numpy(), d0[within].numpy(), rtol=0, atol=1e-5)


def test_compact_clouds_and_small_sets_keep_the_plain_search():
    c, r = _slab(2000, seed=4, size=(0.15, 0.15), thickness=0.15)
    compact = tgo.Scene.spheres(c, r)
    assert compact.broad_phase(0.05) is compact  # a few cells hold everything: no saving
    few = tgo.Scene.spheres(*_slab(broadphase.MIN_SPHERES - 1, seed=4))
    assert few.broad_phase(0.01) is few
    with pytest.raises(ValueError, match="broad_phase"):
        tgo.Scene.merge([tgo.Scene.spheres(*_slab(6000, seed=3)).broad_phase(0.03)])


def _wall_plan(hashed: bool):
    """A planar CHOMP plan (constant margin) past a long wall of 3,000 small circles."""
    robot, guide = planar_guide()
    rng = np.random.default_rng(0)
    x = rng.uniform(-5.0, 5.0, 3000)
    centers = torch.tensor(np.stack([x, 1.3 + 0.02 * rng.standard_normal(3000)], 1))
    scene = tgo.Scene.spheres(centers, torch.full((3000,), 0.01, dtype=torch.float64))
    cfg = tgo.PlannerConfig(method="chomp", weights=PLANAR_WEIGHTS, iterations=25)
    planner = tgo.Planner(robot, cfg)
    with contextlib.nullcontext() if hashed else broadphase.plain_search():
        terms = planner.build_terms(scene, guide, guide.mean_q)
        engaged = "cell_slots" in terms[1].scene.primitives["sphere"]
        assert float(terms[1](guide.mean_q)) > 0  # the wall is in the way of the start: the obstacle term is active
        return planner.plan(guide.mean_q.clone(), scene, guide), engaged


@pytest.mark.slow
def test_plans_equal_those_of_the_plain_search():
    broad, engaged = _wall_plan(True)
    assert engaged
    plain, engaged = _wall_plan(False)
    assert not engaged
    assert broad.iterations.tolist() == plain.iterations.tolist()
    assert broad.status.tolist() == plain.status.tolist()
    torch.testing.assert_close(broad.trajectory, plain.trajectory, rtol=0, atol=1e-9)
    torch.testing.assert_close(broad.cost, plain.cost, rtol=1e-12, atol=0)
    torch.testing.assert_close(broad.min_clearance, plain.min_clearance, rtol=0, atol=1e-12)


def test_the_grid_search_is_one_graph():
    robot, guide = planar_guide()
    rng = np.random.default_rng(0)
    centers = torch.tensor(np.stack([rng.uniform(-5.0, 5.0, 3000), rng.uniform(1.28, 1.32, 3000)], 1))
    scene = tgo.Scene.spheres(centers, torch.full((3000,), 0.01, dtype=torch.float64))
    planner = tgo.Planner(robot, tgo.PlannerConfig(method="chomp", weights=PLANAR_WEIGHTS))
    init = guide.mean_q.clone()
    lam = planner.term_weights(None, 1, init)
    terms = planner.build_terms(scene, guide, init, lam)
    assert "cell_slots" in terms[1].scene.primitives["sphere"]
    ex = torch._dynamo.explain(tgo.Planner.evaluate)(planner, init, terms, lam, 2)
    assert ex.graph_break_count == 0, [b.reason for b in ex.break_reasons]
    assert ex.graph_count == 1
