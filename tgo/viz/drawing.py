"""How recordings draw tgo's data: colours, the 2-D draw order, and shapes as Rerun takes them.

Inputs are numpy arrays or torch tensors (:func:`as_numpy` makes float64 numpy copies, without
importing torch). :func:`covariance_ellipsoids` gives the half-sizes and quaternions of the
``n_sigma`` ellipsoids of covariances (``rr.Ellipsoids3D``), :func:`covariance_outlines` the
closed outlines of 2-D ones (``rr.LineStrips2D``); oriented boxes and rotation matrices become
outlines and quaternions the same way. :class:`tgo.viz.recording.Recording` draws with them.

Example::

    import numpy as np
    from tgo.viz.drawing import covariance_ellipsoids, covariance_outlines

    cov = np.array([[[4.0, 0.0], [0.0, 1.0]]])                          # (K, P, P), P = 2
    half, quat = covariance_ellipsoids(cov, n_sigma=2.0)                # (1, 3), (1, 4) xyzw
    assert np.allclose(np.sort(half[0, :2]), [2.0, 4.0])
    ring = covariance_outlines(np.zeros((1, 2)), cov, segments=8)       # (1, 9, 2), closed
    assert np.allclose(ring[0, 0], ring[0, -1])
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["COLORS", "PLAN_COLORS", "covariance_ellipsoids", "covariance_outlines"]

# RGB(A) defaults, uint8.
COLORS: dict[str, tuple[int, ...]] = {
    "demo": (150, 150, 150, 160),
    "mean": (0, 0, 0, 255),
    "covariance": (90, 90, 90, 60),
    "covariance_outline": (110, 110, 110, 110),
    "obstacle": (70, 70, 70, 255),
    "scene": (150, 150, 150, 255),
    "points": (40, 170, 60, 255),
    "path": (230, 150, 0, 255),
}
PLAN_COLORS: dict[str, tuple[int, ...]] = {
    "tgo": (220, 30, 30, 255),
    "chomp": (30, 80, 220, 255),
    "initial": (200, 0, 200, 255),
    "init": (200, 0, 200, 255),
}
PALETTE: tuple[tuple[int, ...], ...] = (
    (230, 150, 0, 255),
    (0, 160, 160, 255),
    (140, 90, 40, 255),
    (120, 60, 200, 255),
)

ArrayLike = Any  # numpy array, torch tensor, or nested sequence


def as_numpy(x: ArrayLike) -> np.ndarray:
    """numpy float64 copy of a numpy array / torch tensor / sequence."""
    if hasattr(x, "detach"):  # torch tensor, without importing torch here
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def check_ndim(a: np.ndarray, ndim: int, name: str, layout: str) -> None:
    if a.ndim != ndim:
        raise ValueError(f"{name}: expected shape {layout}, got {a.shape}")


def rotmat_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """(K, 3, 3) proper rotation matrices -> (K, 4) unit quaternions (x, y, z, w)."""
    K = R.shape[0]
    q = np.empty((K, 4))
    tr = np.trace(R, axis1=1, axis2=2)
    for k in range(K):
        m = R[k]
        if tr[k] > 0.0:
            s = 2.0 * np.sqrt(tr[k] + 1.0)
            q[k] = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            s = 2.0 * np.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 1e-300))
            q[k] = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
        elif m[1, 1] > m[2, 2]:
            s = 2.0 * np.sqrt(max(1.0 + m[1, 1] - m[0, 0] - m[2, 2], 1e-300))
            q[k] = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
        else:
            s = 2.0 * np.sqrt(max(1.0 + m[2, 2] - m[0, 0] - m[1, 1], 1e-300))
            q[k] = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def rotation_z_to(a: np.ndarray) -> np.ndarray:
    """A rotation matrix whose third column is the unit vector ``a``."""
    a = a / np.linalg.norm(a)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, a)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(a, x), a], 1)


def covariance_ellipsoids(
    cov: ArrayLike, n_sigma: float = 1.0, flat_half_size: float = 1e-3
) -> tuple[np.ndarray, np.ndarray]:
    """Half-sizes (K, 3) and quaternions (K, 4, xyzw) of ``n_sigma`` ellipsoids of (K, P, P) covariances.

    Half-sizes are ``n_sigma * sqrt(eigenvalues)`` (negative round-off clipped to 0), the
    rotation's columns are the eigenvectors (made right-handed). For P = 2 the ellipse is
    embedded in the z = 0 plane with z half-size ``flat_half_size``.
    """
    C = as_numpy(cov)
    if C.ndim != 3 or C.shape[1] != C.shape[2] or C.shape[1] not in (2, 3):
        raise ValueError(f"cov: expected shape (N, P, P) with P in (2, 3), got {C.shape}")
    K, P, _ = C.shape
    C = 0.5 * (C + np.swapaxes(C, 1, 2))
    evals, evecs = np.linalg.eigh(C)
    half = float(n_sigma) * np.sqrt(np.clip(evals, 0.0, None))
    R = np.zeros((K, 3, 3))
    R[:, :P, :P] = evecs
    if P == 2:
        R[:, 2, 2] = 1.0
        half = np.concatenate([half, np.full((K, 1), float(flat_half_size))], axis=1)
    flip = np.linalg.det(R) < 0.0
    R[flip, :, 0] *= -1.0  # flipping an eigenvector keeps the ellipsoid, fixes det = +1
    return half, rotmat_to_quat_xyzw(R)


def covariance_outlines(mean: ArrayLike, cov: ArrayLike, n_sigma: float = 1.0, segments: int = 32) -> np.ndarray:
    """Closed outlines (K, segments + 1, 2) of the ``n_sigma`` ellipses of (K, 2, 2) covariances
    centred at ``mean`` (K, 2): the points mu + V diag(n_sigma sqrt(eigenvalues)) (cos t, sin t)."""
    mu, C = as_numpy(mean), as_numpy(cov)
    if C.ndim != 3 or C.shape[1:] != (2, 2) or mu.shape != (C.shape[0], 2):
        raise ValueError(f"cov: expected (K, 2, 2) with mean (K, 2), got {C.shape} and {mu.shape}")
    evals, evecs = np.linalg.eigh(0.5 * (C + np.swapaxes(C, 1, 2)))
    half = float(n_sigma) * np.sqrt(np.clip(evals, 0.0, None))  # (K, 2)
    t = np.linspace(0.0, 2.0 * np.pi, int(segments) + 1)
    circle = np.stack([np.cos(t), np.sin(t)], -1)  # (S+1, 2)
    return mu[:, None, :] + np.einsum("kij,kj,sj->ksi", evecs, half, circle)


def box_outlines(centers: np.ndarray, half_sizes: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Closed outlines (K, 5, 2) of oriented 2-D boxes: centers (K, 2), half sizes (K, 2), rotations (K, 2, 2)."""
    signs = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [1.0, 1.0]])
    return centers[:, None, :] + np.einsum("kij,ckj->kci", rotations, signs[:, None, :] * half_sizes[None])


# draw order of the 2-D layers (higher on top): obstacles, covariance, demonstrations, paths, arm
ORDER_2D = {"obstacle": 5.0, "covariance": 10.0, "demo": 15.0, "path": 20.0, "arm": 25.0, "joints": 30.0}
