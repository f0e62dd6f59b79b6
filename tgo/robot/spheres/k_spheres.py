"""Fits of k spheres to one link's samples: refined k-means and a medial-axis set cover.

:func:`fit_k` places k spheres by k-means and refines them (every sample goes to the sphere of
least power distance |p - c|² - r², each centre moves towards the centre of the smallest ball
around its samples, the radius reaches its farthest sample); :func:`set_cover` picks interior
samples as centres, with their distance to the surface plus a margin as radius, greedily;
:func:`grow` widens radii until every point lies within a slack of the union. :mod:`tgo.robot.spheres.fit`
tries both fits per sphere count and keeps the better one.

Example::

    import numpy as np
    from tgo.robot.spheres.k_spheres import fit_k, grow
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.1, 0.1, (500, 3)) * [3, 1, 1]      # a slab 0.6 x 0.2 x 0.2 m
    c, r = fit_k(pts, pts, 3, rng, iterations=10, slack=0.002)  # (3, 3), (3,)
    r = grow(pts, c, r, 0.002)                               # every point within 2 mm of the union
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["fit_k", "set_cover", "grow"]

_BC_STEPS = 12  # Bădoiu–Clarkson steps per refinement round
_CANDIDATES = 300  # interior samples tried as sphere centres by the set cover
_SET_COVER_POINTS = 2000  # samples the set cover covers
_MARGINS = tuple(0.002 * 1.4**i for i in range(12))  # δ of the set cover, 2 mm .. 8 cm


def _kmeans(points: np.ndarray, k: int, rng, iterations: int = 20) -> np.ndarray:
    """k-means++ seeding then Lloyd iterations; (k', 3) centres (k' <= k for few points)."""
    k = min(k, len(points))
    centres = [points[rng.integers(len(points))]]
    d2 = np.sum((points - centres[0]) ** 2, 1)
    for _ in range(1, k):
        if d2.sum() <= 0:
            break
        centres.append(points[rng.choice(len(points), p=d2 / d2.sum())])
        d2 = np.minimum(d2, np.sum((points - centres[-1]) ** 2, 1))
    c = np.asarray(centres)
    for _ in range(iterations):
        lab = np.argmin(np.sum((points[:, None] - c[None]) ** 2, -1), 1)
        sums = np.zeros_like(c)
        np.add.at(sums, lab, points)
        cnt = np.bincount(lab, minlength=len(c))
        c = np.where(cnt[:, None] > 0, sums / np.maximum(cnt, 1)[:, None], c)
    return c


def fit_k(cover: np.ndarray, interior: np.ndarray, k: int, rng, iterations: int, slack: float) -> tuple[np.ndarray, np.ndarray]:
    """k spheres (or fewer) whose radii + slack reach every point of ``cover``, refined to a small
    Σ r³: each point goes to the sphere of least power distance |p - c|² - r², then each centre moves to
    the centre of the smallest ball around its points (Bădoiu–Clarkson steps towards the
    farthest point, all spheres at once)."""
    from scipy import ndimage
    from scipy.spatial.distance import cdist

    c = _kmeans(interior if len(interior) >= k else cover, k, rng).copy()
    r = np.zeros(len(c))
    best = None
    for _ in range(iterations):
        d = cdist(cover, c)  # (n, k)
        lab = np.argmin(d * d - r[None] ** 2, 1)  # power distance: the sphere it sticks out of least
        used = np.bincount(lab, minlength=len(c)) > 0
        r = np.zeros(len(c))
        np.maximum.at(r, lab, d[np.arange(len(cover)), lab])
        cost = float(np.sum(r ** 3))
        if best is None or cost < best[0] * (1 - 1e-4):
            best, stale = (cost, c[used].copy(), r[used].copy()), 0
        else:
            stale += 1
            if stale >= 4:
                break
        ids = np.flatnonzero(used)
        for i in range(_BC_STEPS):  # smallest enclosing balls of the current assignment
            dd = np.linalg.norm(cover - c[lab], axis=1)  # (n,) to the own centre
            far = np.asarray(ndimage.maximum_position(dd, lab, ids)).reshape(-1)  # each sphere's farthest point
            c[ids] += (cover[far] - c[ids]) / (i + 2)
        dd = np.linalg.norm(cover - c[lab], axis=1)
        r = np.zeros(len(c))
        np.maximum.at(r, lab, dd)
    _, c, r = best
    return c, np.maximum(r - slack, 0.0)


def set_cover(cover: np.ndarray, interior: np.ndarray, surface: np.ndarray, counts: Sequence[int], slack: float, rng) -> dict:
    """Medial-axis style fits: candidate spheres centred on interior samples with radius their
    distance to the surface plus a margin δ; a greedy set cover picks, for each δ of a geometric
    grid, the candidates that reach the most uncovered points. Returns {k: (centres, radii less
    ``slack``)} for the smallest δ whose cover needs at most k spheres."""
    from scipy.spatial import cKDTree
    from scipy.spatial.distance import cdist

    if len(interior) == 0:
        return {}
    idx = rng.choice(len(interior), min(_CANDIDATES, len(interior)), replace=False)
    cand = interior[idx]
    depth = cKDTree(surface).query(cand)[0]  # (M,) distance to the surface
    cover = cover[rng.choice(len(cover), min(_SET_COVER_POINTS, len(cover)), replace=False)]  # the final radii grow anyway
    dist = cdist(cand, cover)  # (M, n)
    out: dict = {}
    kmax = max(counts)
    for delta in _MARGINS:
        reach = dist <= (depth + delta)[:, None]
        left = np.ones(len(cover), dtype=bool)
        picked = []
        while left.any() and len(picked) < kmax:
            i = int(np.argmax(reach[:, left].sum(1)))
            picked.append(i)
            left &= ~reach[i]
        if left.any():
            continue
        for k in counts:
            if k >= len(picked) and k not in out:
                out[k] = (cand[picked], np.maximum(depth[picked] + delta - slack, 0.0))
        if len(picked) <= min(counts):
            break
    return out


def grow(points: np.ndarray, c: np.ndarray, r: np.ndarray, slack: float) -> np.ndarray:
    """Radii grown so that every point lies within ``slack`` of the union: a point farther out
    widens the sphere it is nearest to the surface of."""
    from scipy.spatial.distance import cdist

    gap = cdist(points, c) - r[None]  # (n, k)
    j = np.argmin(gap, 1)
    need = gap[np.arange(len(points)), j] - slack
    out = r.copy()
    np.maximum.at(out, j[need > 0], r[j[need > 0]] + need[need > 0])
    return out
