"""Point clouds (PLY/PCD/XYZ I/O, voxel sphere sets that cover every point) and the analytic
obstacle primitives added to tgo.scene.signed_distance.SDF_FUNCTIONS (oriented boxes, cylinders, large sphere sets)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import tgo
from tgo.scene.pointcloud import load_point_cloud, save_point_cloud, voxel_spheres
from tgo.scene.signed_distance import FAR, SDF_FUNCTIONS, _sphere_sdf


def _cloud(seed=0, n=1500):
    rng = np.random.default_rng(seed)
    box = (rng.random((n, 3)) - 0.5) * [0.3, 0.1, 0.2] + [0.5, 0.1, 0.1]
    shell = rng.normal(size=(n, 3))
    shell = shell / np.linalg.norm(shell, axis=1, keepdims=True) * 0.07 + [0.2, -0.3, 0.3]
    return np.concatenate([box, shell])


@pytest.mark.parametrize("resolution, radius, padding", [(0.02, None, 0.0), (0.05, 0.005, 0.0), (0.013, 0.03, 0.004), (0.1, 0.0, 0.0)])
def test_voxel_spheres_cover_every_input_point(resolution, radius, padding):
    pts = _cloud()
    centres, radii = voxel_spheres(pts, resolution, radius=radius, padding=padding)
    d = np.linalg.norm(pts[:, None] - centres[None], axis=-1) - radii[None]
    assert d.min(1).max() <= 0.0
    assert len(centres) < len(pts)  # it is a reduction
    cells = np.unique(np.floor(pts / resolution), axis=0)
    assert len(centres) == len(cells)  # one sphere per occupied voxel
    base = resolution * math.sqrt(3) / 2 if radius is None else radius
    assert radii.min() >= base + padding - 1e-12


def test_scene_from_points_puts_every_point_inside_an_obstacle():
    pts = _cloud(1)
    scene = tgo.Scene.from_points(pts, resolution=0.025)
    d, g = scene.signed_distance(torch.as_tensor(pts)[None])
    assert (d <= 0).all() and scene.num_obstacles.item() > 64  # takes the large-set path
    norm = g.norm(dim=-1)  # unit gradients, 0 only at a sphere's centre (a voxel with one point)
    assert ((norm - 1).abs() < 1e-9).logical_or(norm == 0).all() and (norm > 0).float().mean() > 0.9


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".xyz", ".txt"])
def test_point_cloud_files_round_trip(tmp_path, suffix):
    pts = _cloud(2, 200)
    path = save_point_cloud(tmp_path / f"cloud{suffix}", pts, colors=[(10, 200, 30)] * len(pts) if suffix == ".ply" else None)
    back = load_point_cloud(path)
    assert back.shape == pts.shape
    assert np.abs(back - pts).max() <= 1e-6  # PLY (trimesh) and the text formats keep ~7 digits


def test_binary_pcd_and_csv(tmp_path):
    pts = _cloud(3, 50).astype(np.float32)
    extra = np.arange(len(pts), dtype=np.float32)[:, None]
    data = np.concatenate([pts, extra], 1).astype("<f4")
    head = (f"VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH {len(pts)}\n"
            f"HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\nDATA binary\n")
    (tmp_path / "b.pcd").write_bytes(head.encode() + data.tobytes())
    assert np.allclose(load_point_cloud(tmp_path / "b.pcd"), pts)
    np.savetxt(tmp_path / "c.csv", np.concatenate([pts, extra], 1), delimiter=",")
    assert np.allclose(load_point_cloud(tmp_path / "c.csv"), pts, atol=1e-6)
    (tmp_path / "x.obj").write_text("")
    with pytest.raises(ValueError, match="unsupported file type"):
        load_point_cloud(tmp_path / "x.obj")
    with pytest.raises(ValueError, match="resolution"):
        voxel_spheres(pts, 0.0)


# ---------------------------------------------------------------------- analytic primitives
def _rotations(n, seed):
    g = torch.Generator().manual_seed(seed)
    q, _ = torch.linalg.qr(torch.randn(n, 3, 3, generator=g, dtype=torch.float64))
    return q * torch.linalg.det(q)[:, None, None].sign()


def _fd_check(scene, x, eps=1e-6, tol=1e-5):
    d, g = scene.signed_distance(x)
    fd = []
    for k in range(x.shape[-1]):
        e = torch.zeros(x.shape[-1], dtype=x.dtype)
        e[k] = eps
        fd.append((scene.signed_distance(x + e)[0] - scene.signed_distance(x - e)[0]) / (2 * eps))
    fd = torch.stack(fd, -1)
    bad = (fd - g).norm(dim=-1) > tol
    # finite differences are meaningless where the nearest primitive or face changes within eps
    assert bad.float().mean() < 0.005, bad.sum()
    assert torch.allclose(g.norm(dim=-1), torch.ones_like(d), atol=1e-9)
    return d


def _box_brute(x, centre, half, R):
    """Closed form in the box frame: Euclidean distance to the box outside, minus the distance to
    the nearest face inside."""
    local = (x - centre) @ R
    q = local.abs() - half
    outside = q.clamp_min(0).norm(dim=-1)
    return torch.where(outside > 0, outside, q.max(-1).values)


def test_oriented_box_distance_and_gradient():
    g = torch.Generator().manual_seed(0)
    centres = torch.randn(4, 3, generator=g, dtype=torch.float64) * 0.5
    half = torch.rand(4, 3, generator=g, dtype=torch.float64) * 0.2 + 0.05
    R = _rotations(4, 1)
    scene = tgo.Scene.boxes(centres, half, R)
    x = torch.randn(1, 3000, 3, generator=g, dtype=torch.float64) * 0.6
    d = _fd_check(scene, x)
    brute = torch.stack([_box_brute(x[0], centres[k], half[k], R[k]) for k in range(4)], -1).min(-1).values
    assert torch.allclose(d[0], brute, atol=1e-12)
    assert (d < 0).any() and (d > 0).any()
    # a point on a face is at distance 0; the centre is at minus the smallest half size
    face = centres[0] + R[0][:, 1] * half[0, 1]
    d0, _ = tgo.Scene.boxes(centres[:1], half[:1], R[:1]).signed_distance(torch.stack([face, centres[0]])[None])
    assert torch.allclose(d0[0], torch.stack([torch.zeros((), dtype=torch.float64), -half[0].min()]), atol=1e-12)


def test_box_in_2d():
    th = 0.4
    R = torch.tensor([[[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]]], dtype=torch.float64)
    scene = tgo.Scene.boxes([[0.2, 0.1]], [[0.1, 0.05]], R)
    x = torch.randn(1, 500, 2, generator=torch.Generator().manual_seed(2), dtype=torch.float64) * 0.3
    _fd_check(scene, x)


def _cyl_closed_form(x, c, u, r, h):
    v = x - c
    a = v @ u
    rho = (v - a[:, None] * u).norm(dim=-1)
    q1, q2 = rho - r, a.abs() - h
    return torch.sqrt(q1.clamp_min(0) ** 2 + q2.clamp_min(0) ** 2) + torch.maximum(q1, q2).clamp_max(0)


def test_cylinder_distance_and_gradient():
    g = torch.Generator().manual_seed(3)
    c = torch.randn(3, 3, generator=g, dtype=torch.float64) * 0.4
    u = torch.randn(3, 3, generator=g, dtype=torch.float64)
    u = u / u.norm(dim=-1, keepdim=True)
    r = torch.rand(3, generator=g, dtype=torch.float64) * 0.1 + 0.03
    h = torch.rand(3, generator=g, dtype=torch.float64) * 0.2 + 0.05
    scene = tgo.Scene.cylinders(c, r, h, axes=u)
    x = torch.randn(1, 3000, 3, generator=g, dtype=torch.float64) * 0.5
    d = _fd_check(scene, x)
    ref = torch.stack([_cyl_closed_form(x[0], c[k], u[k], r[k], h[k]) for k in range(3)], -1).min(-1).values
    assert torch.allclose(d[0], ref, atol=1e-12)
    # a vertical can: on its axis at mid-height the distance is minus the radius
    can = tgo.Scene.cylinders([[0.5, 0.0, 0.06]], [0.033], [0.06])
    dd, gg = can.signed_distance(torch.tensor([[[0.5, 0.0, 0.06], [0.5, 0.0, 0.2], [0.6, 0.0, 0.06]]], dtype=torch.float64))
    assert torch.allclose(dd[0], torch.tensor([-0.033, 0.08, 0.067], dtype=torch.float64), atol=1e-12)
    assert torch.allclose(gg[0, 1], torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))


def test_large_sphere_sets_match_the_exact_sphere_distance():
    g = torch.Generator().manual_seed(4)
    c = torch.rand(2, 300, 3, generator=g, dtype=torch.float64)
    r = torch.rand(2, 300, generator=g, dtype=torch.float64) * 0.03 + 0.01
    scene = tgo.Scene.spheres(c, r)
    x = torch.rand(2, 5000, 3, generator=g, dtype=torch.float64) * 1.4 - 0.2
    d, grad = scene.signed_distance(x)
    d0, g0 = _sphere_sdf(x, scene.primitives["sphere"])
    assert (d - d0).abs().max() <= 1e-6  # float32 search, exact evaluation
    assert ((grad - g0).norm(dim=-1) > 1e-6).float().mean() < 1e-3


def test_merge_and_stack_mixed_primitive_types():
    box = tgo.Scene.boxes([[0.5, 0.0, 0.1]], [[0.05, 0.05, 0.1]])
    can = tgo.Scene.cylinders([[0.0, 0.5, 0.06]], [0.03], [0.06])
    cloud = tgo.Scene.from_points(_cloud(5, 300), resolution=0.05)
    merged = tgo.Scene.merge([box, can, cloud])
    assert set(merged.primitives) == {"box", "cylinder", "sphere"} and set(SDF_FUNCTIONS) >= set(merged.primitives)
    x = torch.rand(1, 400, 3, generator=torch.Generator().manual_seed(6), dtype=torch.float64)
    d = merged.signed_distance(x)[0]
    parts = torch.stack([s.signed_distance(x)[0] for s in (box, can, cloud)]).min(0).values
    assert torch.allclose(d, parts)
    batch = tgo.Scene.stack([merged, box, tgo.Scene.empty(3)])
    assert batch.batch_size == 3 and batch.num_obstacles.tolist()[1:] == [1, 0]
    db = batch.signed_distance(x.expand(3, -1, -1))[0]
    assert torch.allclose(db[0], d[0]) and torch.allclose(db[1], box.signed_distance(x)[0][0]) and (db[2] == FAR).all()


def test_bad_primitives():
    with pytest.raises(ValueError, match="half_sizes > 0"):
        tgo.Scene.boxes([[0.0, 0.0, 0.0]], [[0.1, 0.0, 0.1]])
    with pytest.raises(ValueError, match="orthonormal"):
        tgo.Scene.boxes([[0.0, 0.0, 0.0]], [[0.1, 0.1, 0.1]], [[[1.0, 0, 0], [0, 2.0, 0], [0, 0, 1.0]]])
    with pytest.raises(ValueError, match="half_lengths > 0"):
        tgo.Scene.cylinders([[0.0, 0.0, 0.0]], [0.1], [0.0])
    with pytest.raises(ValueError, match="scenes of one dimension"):
        tgo.Scene.merge([tgo.Scene.empty(2), tgo.Scene.empty(3)])
