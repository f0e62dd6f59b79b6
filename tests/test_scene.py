"""Analytic signed distances of tgo.Scene against closed forms and finite differences."""

import pytest
import torch

import tgo
from tgo.scene.signed_distance import FAR
from common import generator


@pytest.mark.parametrize("P", [2, 3])
def test_sphere_distance_closed_form_and_gradient(P):
    gen = generator(P)
    centers = torch.randn(5, P, generator=gen, dtype=torch.float64)
    radii = torch.rand(5, generator=gen, dtype=torch.float64) * 0.3 + 0.05
    scene = tgo.Scene.spheres(centers, radii)
    x = torch.randn(1, 40, P, generator=gen, dtype=torch.float64) * 2
    d, g = scene.signed_distance(x)
    expected = ((x[0, :, None] - centers[None]).norm(dim=-1) - radii).min(-1).values
    assert torch.allclose(d[0], expected, atol=1e-12)
    # gradient: finite differences of the closed form
    eps = 1e-6
    for k in range(P):
        e = torch.zeros(P, dtype=torch.float64)
        e[k] = eps
        dp = ((x[0, :, None] + e - centers[None]).norm(dim=-1) - radii).min(-1).values
        dm = ((x[0, :, None] - e - centers[None]).norm(dim=-1) - radii).min(-1).values
        assert torch.allclose(g[0, :, k], (dp - dm) / (2 * eps), atol=1e-6)
    assert torch.allclose(g.norm(dim=-1), torch.ones(1, 40, dtype=torch.float64))


def test_inside_is_negative_and_boundary_zero():
    scene = tgo.Scene.spheres(torch.zeros(1, 2, dtype=torch.float64), torch.tensor([0.5], dtype=torch.float64))
    x = torch.tensor([[[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]]], dtype=torch.float64)
    d, _ = scene.signed_distance(x)
    assert torch.allclose(d, torch.tensor([[-0.5, 0.0, 0.5]], dtype=torch.float64))


def test_stack_pads_and_keeps_each_problem():
    a = tgo.Scene.spheres(torch.tensor([[0.0, 0.0]]), torch.tensor([0.1]))
    b = tgo.Scene.spheres(torch.tensor([[1.0, 0.0], [0.0, 1.0]]), torch.tensor([0.2, 0.3]))
    batch = tgo.Scene.stack([a, b, tgo.Scene.empty(2, dtype=torch.float32)])
    assert batch.batch_size == 3
    assert batch.num_obstacles.tolist() == [1, 2, 0]
    x = torch.rand(3, 7, 2, generator=generator(), dtype=torch.float32)
    d, _ = batch.signed_distance(x)
    assert torch.allclose(d[0], a.signed_distance(x[:1])[0][0])
    assert torch.allclose(d[1], b.signed_distance(x[1:2])[0][0])
    assert torch.all(d[2] == FAR)


@pytest.mark.parametrize("combine", ["merge", "stack"])
def test_merge_and_stack_need_scenes_of_one_dimension(combine):
    join = getattr(tgo.Scene, combine)
    with pytest.raises(ValueError, match=f"expected at least one scene to {combine}"):
        join([])
    with pytest.raises(ValueError, match=r"expected scenes of one dimension, got \[2, 3\]"):
        join([tgo.Scene.empty(3), tgo.Scene.empty(2)])
    assert join([tgo.Scene.empty(3), tgo.Scene.empty(3)]).dim == 3


def test_broadcast_single_scene_over_batch():
    scene = tgo.Scene.spheres(torch.tensor([[0.0, 0.0]], dtype=torch.float64), torch.tensor([0.1], dtype=torch.float64))
    x = torch.rand(4, 3, 5, 2, generator=generator(), dtype=torch.float64)
    d, g = scene.signed_distance(x)
    assert d.shape == (4, 3, 5) and g.shape == (4, 3, 5, 2)


def test_bad_scenes():
    with pytest.raises(ValueError, match="radii >= 0"):
        tgo.Scene.spheres(torch.zeros(1, 2), torch.tensor([-0.1]))
    with pytest.raises(ValueError, match="P in"):
        tgo.Scene.spheres(torch.zeros(1, 4), torch.tensor([0.1]))
    with pytest.raises(ValueError, match="unknown obstacle type"):
        tgo.Scene({"torus": {}}, 3)
    with pytest.raises(ValueError, match="2 coordinates"):
        tgo.Scene.spheres(torch.zeros(1, 2), torch.tensor([0.1])).signed_distance(torch.zeros(1, 3, 3))
