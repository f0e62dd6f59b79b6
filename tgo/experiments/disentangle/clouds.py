"""Synthetic point clouds of the rope-disentangling scenes: the can and the obstacles beside it.

The surfaces are sampled about ``spacing`` apart with Gaussian ``noise``, as a depth camera would
see them. The obstacles are placed relative to the predicted TCP path (:func:`scene_obstacles`):
``mid`` puts a box where it cuts the loop, ``end`` a bottle and a box beside the retreat.
``scripts/make_panda_scenes.py`` writes the shipped clouds with these functions, and the random
benchmark scenes draw their layouts with :func:`draw_layout`.

Example::

    import numpy as np
    from tgo.experiments.disentangle.clouds import scene_clouds
    path = np.linspace([0.3, 0.0, 0.3], [0.5, 0.2, 0.3], 64)   # a predicted TCP path (N, 3)
    can, obstacles, info = scene_clouds("end", [0.5, 0.0, 0.0], path, (0.3, 0.7), seed=3)
"""

from __future__ import annotations

import math

import numpy as np

from tgo.experiments.disentangle.demos import CAN_HEIGHT, CAN_RADIUS

__all__ = [
    "cylinder_points",
    "box_points",
    "can_points",
    "scene_obstacles",
    "obstacle_points",
    "scene_clouds",
    "draw_layout",
]


def _surface_grid(n_u: int, n_v: int, rng, jitter: bool = True):
    u = (np.arange(n_u) + (rng.uniform(0, 1, n_u) if jitter else 0.5)) / n_u
    v = (np.arange(n_v) + (rng.uniform(0, 1, n_v) if jitter else 0.5)) / n_v
    return np.meshgrid(u, v, indexing="ij")


def cylinder_points(base, radius: float, height: float, spacing: float, rng, noise: float = 0.0, bottom: bool = False) -> np.ndarray:
    """Points on a vertical cylinder standing on ``base`` (its side and top; the bottom too if
    ``bottom``), about ``spacing`` apart, with Gaussian ``noise`` (m)."""
    base = np.asarray(base, float)
    n_t = max(8, int(math.ceil(2 * math.pi * radius / spacing)))
    n_z = max(2, int(math.ceil(height / spacing)))
    th, z = _surface_grid(n_t, n_z, rng)
    side = np.stack([radius * np.cos(2 * math.pi * th), radius * np.sin(2 * math.pi * th), height * z], -1).reshape(-1, 3)
    caps = []
    n_r = max(1, int(math.ceil(radius / spacing)))
    for zc in ([height, 0.0] if bottom else [height]):
        for i in range(n_r + 1):
            rr = radius * i / n_r
            k = max(1, int(math.ceil(2 * math.pi * rr / spacing)))
            a = 2 * math.pi * (np.arange(k) + rng.uniform()) / k
            caps.append(np.stack([rr * np.cos(a), rr * np.sin(a), np.full(k, zc)], 1))
    pts = np.concatenate([side, *caps], 0) + base
    return pts + rng.normal(0, noise, pts.shape) if noise > 0 else pts


def box_points(center, size, yaw: float, spacing: float, rng, noise: float = 0.0, bottom: bool = True) -> np.ndarray:
    """Points on the faces of a box (``size`` full extents, rotated by ``yaw`` about z),
    about ``spacing`` apart, with Gaussian ``noise``; the bottom face only if ``bottom``."""
    size = np.asarray(size, float)
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            if axis == 2 and sign < 0 and not bottom:
                continue
            a, b = [i for i in range(3) if i != axis]
            n_a = max(2, int(math.ceil(size[a] / spacing)))
            n_b = max(2, int(math.ceil(size[b] / spacing)))
            ua, ub = _surface_grid(n_a, n_b, rng)
            f = np.zeros((ua.size, 3))
            f[:, a] = (ua.reshape(-1) - 0.5) * size[a]
            f[:, b] = (ub.reshape(-1) - 0.5) * size[b]
            f[:, axis] = sign * size[axis] / 2
            faces.append(f)
    pts = np.concatenate(faces, 0)
    c, s_ = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    pts = pts @ R.T + np.asarray(center, float)
    return pts + rng.normal(0, noise, pts.shape) if noise > 0 else pts


def can_points(context, spacing: float = 0.006, rng=None, noise: float = 0.0015) -> np.ndarray:
    """The can's point cloud (side and top) for a can whose base centre is ``context``."""
    rng = rng if rng is not None else np.random.default_rng(0)
    return cylinder_points(context, CAN_RADIUS, CAN_HEIGHT, spacing, rng, noise)


def _at_phase(path: np.ndarray, phase: float) -> tuple[np.ndarray, np.ndarray]:
    """Point and unit tangent of a path (N, 3) at normalized time ``phase``."""
    N = len(path)
    s = phase * (N - 1)
    i = min(int(s), N - 2)
    a = s - i
    p = (1 - a) * path[i] + a * path[i + 1]
    t = path[min(i + 2, N - 1)] - path[max(i - 1, 0)]
    return p, t / max(np.linalg.norm(t), 1e-12)


def scene_obstacles(kind: str, context, mean_ee: np.ndarray, loop: tuple[float, float], params: dict | None = None) -> list[dict]:
    """Obstacle descriptions placed relative to the predicted TCP path ``mean_ee`` (N, 3).

    ``mid`` (the paper's Fig. 7(a)): a box standing next to the can where the loop is at
    ``params["loop_fraction"]`` of its way round (default 0.5, the middle of the motion); its top
    is ``top`` above the loop plane and it reaches ``depth`` inside the loop radius, so the
    predicted fingers pass through it. ``end`` (Fig. 7(b)): a bottle and a tall box on the table
    beside the retreat (on the side away from the robot), at motion phases ``phases``, each
    reaching ``depth`` across the predicted TCP path (0: touching it; the hand is 5 cm wide
    around the TCP) and ``above`` over its height. Every obstacle is ``{"type": "box", center, size, yaw}`` or ``{"type": "cylinder",
    base, radius, height}``."""
    params = dict(params or {})
    c = np.asarray(context, float)
    if kind == "mid":
        frac = params.get("loop_fraction", 0.5)
        phase = loop[0] + frac * (loop[1] - loop[0])
        p, _ = _at_phase(mean_ee, phase)
        radial = p[:2] - c[:2]
        ang = math.atan2(radial[1], radial[0])
        r_path = float(np.linalg.norm(radial))
        depth = params.get("depth", 0.02)
        thick = params.get("thickness", 0.06)
        width = params.get("width", 0.12)
        top = p[2] + params.get("top", 0.01)
        rc = r_path - depth + thick / 2
        centre = np.array([c[0] + rc * math.cos(ang), c[1] + rc * math.sin(ang), top / 2])
        return [{"type": "box", "center": centre.tolist(), "size": [thick, width, float(top)], "yaw": ang, "phase": phase}]
    if kind == "end":
        phases = params.get("phases", [0.84, 0.9])
        depth = params.get("depth", [0.0, 0.0])
        above = params.get("above", 0.0)
        out = []
        for j, ph in enumerate(phases):
            p, t = _at_phase(mean_ee, ph)
            horiz = np.array([-t[1], t[0]])
            horiz = horiz / max(np.linalg.norm(horiz), 1e-9)
            if horiz @ p[:2] < 0:  # on the side away from the robot's base
                horiz = -horiz
            dep = depth[j % len(depth)] if isinstance(depth, (list, tuple)) else depth
            if j % 2 == 1:  # a tall box (a cereal box), its wide side facing the path
                size = np.array(params.get("box_size", [0.07, 0.08, 0.0]), float)
                size[2] = p[2] + above
                off = size[0] / 2 - dep
                ctr = np.array([p[0] + off * horiz[0], p[1] + off * horiz[1], size[2] / 2])
                out.append({"type": "box", "center": ctr.tolist(), "size": size.tolist(), "yaw": math.atan2(horiz[1], horiz[0]), "phase": ph})
            else:  # a bottle
                rad = params.get("bottle_radius", 0.04)
                off = rad - dep
                base = [float(p[0] + off * horiz[0]), float(p[1] + off * horiz[1]), 0.0]
                out.append({"type": "cylinder", "base": base, "radius": rad, "height": float(p[2] + above), "phase": ph})
        return out
    raise ValueError(f"scene: unknown obstacle layout '{kind}', expected 'mid' or 'end'")


def obstacle_points(obstacles: list[dict], spacing: float = 0.006, rng=None, noise: float = 0.0015) -> np.ndarray:
    """One point cloud (K, 3) of all obstacles (boxes and bottles standing on the table)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    parts = []
    for ob in obstacles:
        if ob["type"] == "box":
            on_table = ob["center"][2] - ob["size"][2] / 2 <= 1e-6
            parts.append(box_points(ob["center"], ob["size"], ob.get("yaw", 0.0), spacing, rng, noise, bottom=not on_table))
        elif ob["type"] == "cylinder":
            parts.append(cylinder_points(ob["base"], ob["radius"], ob["height"], spacing, rng, noise, bottom=ob["base"][2] > 1e-6))
        else:
            raise ValueError(f"scene: unknown obstacle type {ob['type']!r}")
    return np.concatenate(parts, 0) if parts else np.zeros((0, 3))


def scene_clouds(kind: str, context, mean_ee, loop, params=None, seed: int = 0, spacing: float = 0.006, noise: float = 0.0015):
    """(can points, obstacle points, obstacle descriptions) of one scene, as a depth camera would
    give them (``noise``: Gaussian, m)."""
    rng = np.random.default_rng(seed)
    obstacles = scene_obstacles(kind, context, mean_ee, loop, params)
    return can_points(context, spacing, rng, noise), obstacle_points(obstacles, spacing, rng, noise), obstacles


def draw_layout(layout: str, rng: np.random.Generator) -> dict:
    """Random parameters of a ``mid`` or ``end`` obstacle layout (:func:`scene_obstacles`) for the
    seeded benchmark scenes."""
    if layout == "mid":
        return {
            "loop_fraction": float(rng.uniform(0.3, 0.7)),
            "depth": float(rng.uniform(0.0, 0.04)),
            "top": float(rng.uniform(0.0, 0.02)),
            "width": float(rng.uniform(0.08, 0.16)),
            "thickness": float(rng.uniform(0.04, 0.08)),
        }
    p1 = float(rng.uniform(0.82, 0.86))
    return {
        "phases": [p1, p1 + float(rng.uniform(0.05, 0.07))],
        "depth": [float(rng.uniform(-0.01, 0.02)), float(rng.uniform(-0.01, 0.02))],
        "above": float(rng.uniform(-0.02, 0.02)),
        "bottle_radius": float(rng.uniform(0.03, 0.05)),
        "box_size": [float(rng.uniform(0.05, 0.08)), float(rng.uniform(0.06, 0.10)), 0.0],
    }
