"""Write Rerun ``.rrd`` files for tgo experiments (never a viewer, never a socket).

A :class:`Recording` wraps one :class:`rerun.RecordingStream` whose only sink is a
file (``RecordingStream.save(path)``, the file sink of rerun-sdk 0.41). Nothing here
spawns a viewer or opens a network connection; open the file afterwards with
``rerun file.rrd``. Inputs are numpy arrays or torch tensors. The first task-space input
fixes the recording's P: a planar robot (P = 2) is logged with 2-D archetypes
(``Points2D``, ``LineStrips2D``; covariance ellipses as closed line strips), a spatial one
(P = 3) with 3-D ones; mixing the two raises ``ValueError``.

On :meth:`Recording.close` a blueprint (:meth:`Recording.blueprint`) is sent with the data,
so the native and the web viewer open the file the same way: the scene view (2-D or 3-D,
framed on the logged data) takes three quarters of the width, one plot per planner with its
weighted cost terms and their total stacks on the right, and the time panel opens on ``iteration``.
:func:`read_blueprint` reads it back.

Example::

    import tgo
    from tgo.recording import Recording, read_blueprint, read_recording

    with Recording("planar.rrd", recording_name="planar3 demo") as rec:
        rec.log_demonstrations(demo_ee)                     # (M, N, P) -> world/demos/{m}
        rec.log_distribution(mean_ee, cov_ee, n_sigma=2.0)  # (N, P), (N, P, P)
        rec.log_spheres(scene_centers, scene_radii)         # (K, P), (K,) -> world/obstacles
        rec.log_iterations("tgo", ee_history)               # (T, N, P) on timeline "iteration"
        rec.log_costs("tgo", {"smooth": s, "obs": o, "man": m}, weights={"man": 0.0})  # man: not logged
        rec.log_arm("tgo", link_points)                     # (N, L, P) on timeline "waypoint"
        rec.log_body("tgo", body_points, radii)             # (N, U, P), (U,) on timeline "waypoint"
        rec.log_plan("chomp", robot, result)                # a tgo.PlanResult: its history, costs, final path, arm, body
    info = read_recording("planar.rrd")
    # {"entities": ["costs/tgo/obs", ..., "world/plans/tgo/ee"],
    #  "timelines": ["iteration", "log_time", "waypoint"], "num_chunks": 23}
    read_blueprint("planar.rrd")["views"][0]
    # {"kind": "2D", "name": "scene ...", "origin": "/", "contents": ["world/**"], "area": 0.75}

Entity layout (all paths without a leading slash):

* ``world``                          static: 3-D view coordinates (right-handed, Z up); 2-D: a
                                     y mirror, since 2-D views draw y downwards (the data keep
                                     their task-space coordinates)
* ``world/demos/{m}``                one static line strip per demonstration
* ``world/distribution/mean``        static line strip of the mean path
* ``world/distribution/covariance``  static ellipsoids (3-D) or ellipse outlines (2-D), one per waypoint (``every``)
* ``world/obstacles``                static spheres (``Points3D`` / ``Points2D`` with radii)
* ``world/points`` (or any entity)   static point cloud
* ``world/scene/{sphere,box,cylinder}`` static primitives of a :class:`tgo.Scene` (:meth:`Recording.log_scene`)
* ``world/plans/{name}/ee``          EE path per optimizer iteration, timeline ``iteration``
* ``world/arm/{name}``               arm line strip through the link origins, timeline ``waypoint``
* ``world/arm/{name}/joints``        points at the link origins, timeline ``waypoint``
* ``world/arm/{name}/ee_trace``      EE path up to the current waypoint, timeline ``waypoint``
* ``world/arm/{name}/links``         body spheres, timeline ``waypoint`` (:meth:`Recording.log_body`)
* ``world/paths/{name}``             static line strip (:meth:`Recording.log_path`)
* ``costs/{name}/{term}``            ``Scalars`` on timeline ``iteration``

The arm and body spheres are also logged at the last iteration on ``iteration`` (the latest
``iteration`` logged before them, or ``iteration=``), so the viewer, which opens on
``iteration``, shows the final plan's arm at its last waypoint; ``waypoint`` plays it.

Temporal data also carries rerun's automatic ``log_time`` timeline (except data sent
column-wise, i.e. the costs). Notes on rerun-sdk 0.41: the scalar archetype is
``rr.Scalars`` (``rr.Scalar`` no longer exists); reading back uses
``rerun.chunk.RrdReader(path).stream()``, which yields ``Chunk`` objects with
``entity_path`` (leading ``/``), ``timeline_names`` and ``is_static``.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import Any, Mapping, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

__all__ = ["COLORS", "PLAN_COLORS", "Recording", "read_blueprint", "read_recording"]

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
_PALETTE: tuple[tuple[int, ...], ...] = (
    (230, 150, 0, 255),
    (0, 160, 160, 255),
    (140, 90, 40, 255),
    (120, 60, 200, 255),
)

ArrayLike = Any  # numpy array, torch tensor, or nested sequence


def _np(x: ArrayLike) -> np.ndarray:
    """numpy float64 copy of a numpy array / torch tensor / sequence."""
    if hasattr(x, "detach"):  # torch tensor, without importing torch here
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _check_ndim(a: np.ndarray, ndim: int, name: str, layout: str) -> None:
    if a.ndim != ndim:
        raise ValueError(f"{name}: expected shape {layout}, got {a.shape}")


def _rotmat_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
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


def _z_to(a: np.ndarray) -> np.ndarray:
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
    C = _np(cov)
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
    return half, _rotmat_to_quat_xyzw(R)


def covariance_outlines(mean: ArrayLike, cov: ArrayLike, n_sigma: float = 1.0, segments: int = 32) -> np.ndarray:
    """Closed outlines (K, segments + 1, 2) of the ``n_sigma`` ellipses of (K, 2, 2) covariances
    centred at ``mean`` (K, 2): the points mu + V diag(n_sigma sqrt(eigenvalues)) (cos t, sin t)."""
    mu, C = _np(mean), _np(cov)
    if C.ndim != 3 or C.shape[1:] != (2, 2) or mu.shape != (C.shape[0], 2):
        raise ValueError(f"cov: expected (K, 2, 2) with mean (K, 2), got {C.shape} and {mu.shape}")
    evals, evecs = np.linalg.eigh(0.5 * (C + np.swapaxes(C, 1, 2)))
    half = float(n_sigma) * np.sqrt(np.clip(evals, 0.0, None))  # (K, 2)
    t = np.linspace(0.0, 2.0 * np.pi, int(segments) + 1)
    circle = np.stack([np.cos(t), np.sin(t)], -1)  # (S+1, 2)
    return mu[:, None, :] + np.einsum("kij,kj,sj->ksi", evecs, half, circle)


def _box_outlines(centers: np.ndarray, half_sizes: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Closed outlines (K, 5, 2) of oriented 2-D boxes: centers (K, 2), half sizes (K, 2), rotations (K, 2, 2)."""
    signs = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [1.0, 1.0]])
    return centers[:, None, :] + np.einsum("kij,ckj->kci", rotations, signs[:, None, :] * half_sizes[None])


# draw order of the 2-D layers (higher on top): obstacles, covariance, demonstrations, paths, arm
_ORDER_2D = {"obstacle": 5.0, "covariance": 10.0, "demo": 15.0, "path": 20.0, "arm": 25.0, "joints": 30.0}
# 3-D eye: from the front right, above, at this many scene diagonals from the scene's centre
_EYE_DIRECTION = np.array([1.0, -0.8, 0.6])
_EYE_DISTANCE = 0.9
_SCENE_SHARE = 3.0  # the scene view's column share against 1 for the plots


class Recording:
    """One Rerun recording written to ``path`` (an ``.rrd`` file); see the module docstring.

    Parameters
    ----------
    path:
        Output ``.rrd`` file (parent directories are created).
    application_id:
        Rerun application id (recordings are grouped by it in the viewer; the blueprint belongs to it).
    recording_name:
        Optional human-readable recording name (a recording property).
    line_radius:
        Default radius (m) of line strips; point radii default to twice this.
    dims:
        P, the task-space dimension (2 or 3); default: that of the first task-space input.
    """

    def __init__(
        self,
        path: str | Path,
        application_id: str = "tgo",
        recording_name: str | None = None,
        *,
        line_radius: float = 0.004,
        dims: int | None = None,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.line_radius = float(line_radius)
        self._plan_colors: dict[str, tuple[int, ...]] = {}
        # default_enabled=True: written even if the global rerun default is "off"; the
        # RERUN=off environment variable still disables logging (save() then warns).
        self.stream = rr.RecordingStream(application_id, default_enabled=True)
        self.stream.save(self.path)  # file sink only: no viewer, no gRPC
        self._closed = False
        self._blueprint_sent = False
        self.dims: int | None = None
        self._lo: np.ndarray | None = None  # (P,) bounds of the world data
        self._hi: np.ndarray | None = None
        self._plots: dict[str, list[str]] = {}  # plot title -> cost entities
        self._last_iteration: int | None = None
        self._plans_per_iteration = False
        self._waypoints = False
        if recording_name is not None:
            self.stream.send_recording_name(recording_name)
        if dims is not None:
            self._set_dims(int(dims))

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> Recording:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_val: BaseException | None,
        exc_tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Send the blueprint (unless :meth:`send_blueprint` did), flush and disconnect the
        file sink (writes the RRD footer). Idempotent."""
        if self._closed:
            return
        if not self._blueprint_sent:
            self.send_blueprint()
        self._closed = True
        self.stream.flush()
        self.stream.disconnect()

    @property
    def closed(self) -> bool:
        return self._closed

    def _rec(self) -> rr.RecordingStream:
        if self._closed:
            raise RuntimeError(f"Recording {self.path} is closed")
        return self.stream

    def plan_color(self, name: str) -> tuple[int, ...]:
        """Default color of a plan/arm named ``name`` (tgo red, chomp blue, initial magenta, ...)."""
        key = name.lower()
        if key in PLAN_COLORS:
            return PLAN_COLORS[key]
        if key not in self._plan_colors:
            self._plan_colors[key] = _PALETTE[len(self._plan_colors) % len(_PALETTE)]
        return self._plan_colors[key]

    # ------------------------------------------------------------------ task space
    def _set_dims(self, P: int) -> None:
        if P not in (2, 3):
            raise ValueError(f"dims: expected P = 2 or 3, got {P}")
        self.dims = P
        if P == 3:
            view = rr.ViewCoordinates.RIGHT_HAND_Z_UP
        else:  # 2-D views draw y downwards: mirror it so that y points up on screen
            view = rr.Transform3D(mat3x3=np.diag([1.0, -1.0, 1.0]))
        self._rec().log("world", view, static=True)

    def _task(self, x: ArrayLike, name: str, ndim: int | None = None, layout: str = "") -> np.ndarray:
        """``x`` as float64 with last axis P (fixing the recording's P on first use)."""
        a = _np(x)
        if a.ndim == 0 or a.shape[-1] not in (2, 3):
            raise ValueError(f"{name}: last axis must be P = 2 or 3, got shape {a.shape}")
        if self.dims is None:
            self._set_dims(a.shape[-1])
        elif a.shape[-1] != self.dims:
            raise ValueError(f"{name}: this recording has P = {self.dims} task axes, got shape {a.shape}")
        if ndim is not None:
            _check_ndim(a, ndim, name, layout)
        return a

    def _extend(self, points: np.ndarray, radii: np.ndarray | float = 0.0) -> None:
        """Grow the bounds of the world data by ``points`` (..., P) with ``radii`` (...,)."""
        flat = points.reshape(-1, points.shape[-1])
        r = np.broadcast_to(np.asarray(radii, dtype=np.float64), points.shape[:-1]).reshape(-1, 1)
        ok = np.isfinite(flat).all(1)
        if not ok.any():
            return
        lo, hi = (flat[ok] - r[ok]).min(0), (flat[ok] + r[ok]).max(0)
        self._lo = lo if self._lo is None else np.minimum(self._lo, lo)
        self._hi = hi if self._hi is None else np.maximum(self._hi, hi)

    def _strips(self, strips, color, radius: float, layer: str, labels=None):
        """Line strips (each (n, P)) of this recording's dimension."""
        if self.dims == 2:
            return rr.LineStrips2D(strips, colors=[color], radii=[radius], labels=labels, draw_order=_ORDER_2D[layer])
        return rr.LineStrips3D(strips, colors=[color], radii=[radius], labels=labels)

    def _points(self, points: np.ndarray, color, radii, layer: str):
        if self.dims == 2:
            return rr.Points2D(points, colors=[color], radii=radii, draw_order=_ORDER_2D[layer])
        return rr.Points3D(points, colors=[color], radii=radii)

    def _spheres(self, centers: np.ndarray, radii: np.ndarray, color):
        """Spheres as points with radii in metres: shaded spheres in 3-D (``Points3D``, far
        cheaper to draw than ellipsoid meshes), discs in 2-D (``Points2D``)."""
        if self.dims == 2:
            return rr.Points2D(centers, radii=radii, colors=[color], draw_order=_ORDER_2D["obstacle"])
        return rr.Points3D(centers, radii=radii, colors=[color])

    # ------------------------------------------------------------------ static data
    def log_path(
        self,
        name: str,
        path: ArrayLike,
        entity: str | None = None,
        color: Sequence[int] | None = None,
        radius: float | None = None,
    ) -> str:
        """Static line strip of an (N, P) path at ``entity`` (default ``world/paths/{name}``)."""
        p = self._task(path, "path", 2, "(N, P)")
        entity = entity or f"world/paths/{name}"
        col = color if color is not None else self.plan_color(name) if name.lower() in PLAN_COLORS else COLORS["path"]
        self._extend(p)
        self._rec().log(entity, self._strips([p], col, radius or self.line_radius, "path", labels=[name]), static=True)
        return entity

    def log_demonstrations(
        self,
        ee_paths: ArrayLike,
        entity: str = "world/demos",
        color: Sequence[int] | None = None,
    ) -> None:
        """Static EE paths of M demonstrations (M, N, P): one line strip per demo at ``{entity}/{m}``."""
        d = self._task(ee_paths, "ee_paths", 3, "(M, N, P)")
        col = color if color is not None else COLORS["demo"]
        self._extend(d)
        rec = self._rec()
        for m, path in enumerate(d):
            rec.log(f"{entity}/{m}", self._strips([path], col, 0.75 * self.line_radius, "demo"), static=True)

    def log_distribution(
        self,
        mean: ArrayLike,
        cov: ArrayLike,
        entity: str = "world/distribution",
        n_sigma: float = 1.0,
        every: int = 1,
        mean_color: Sequence[int] | None = None,
        cov_color: Sequence[int] | None = None,
        flat_half_size: float = 1e-3,
    ) -> None:
        """Static mean path (N, P) at ``{entity}/mean`` and covariances (N, P, P) at ``{entity}/covariance``.

        At every ``every``-th waypoint the ``n_sigma`` ellipsoid (3-D: ``rr.Ellipsoids3D``, half
        sizes ``n_sigma * sqrt(eigenvalues)``, rotations from the eigenvectors) or ellipse (2-D:
        a closed ``LineStrips2D`` outline, :func:`covariance_outlines`). ``flat_half_size`` (m)
        is kept for callers of the 3-D lifting in :func:`covariance_ellipsoids`.
        """
        mu = self._task(mean, "mean", 2, "(N, P)")
        C = _np(cov)
        P = mu.shape[-1]
        if C.shape != (mu.shape[0], P, P):
            raise ValueError(f"cov: expected shape (N, P, P) matching mean, got {C.shape}")
        every = max(int(every), 1)
        rec = self._rec()
        rec.log(f"{entity}/mean", self._strips([mu], mean_color if mean_color is not None else COLORS["mean"],
                                              self.line_radius, "path"), static=True)
        idx = np.arange(0, mu.shape[0], every)
        col = cov_color if cov_color is not None else COLORS["covariance"]
        if P == 2:
            outlines = covariance_outlines(mu[idx], C[idx], n_sigma)
            self._extend(outlines)
            col = cov_color if cov_color is not None else COLORS["covariance_outline"]
            rec.log(f"{entity}/covariance", self._strips(list(outlines), col, 0.25 * self.line_radius, "covariance"),
                    static=True)
            return
        half, quat = covariance_ellipsoids(C[idx], n_sigma=n_sigma, flat_half_size=flat_half_size)
        self._extend(mu[idx], half.max(1))
        rec.log(
            f"{entity}/covariance",
            rr.Ellipsoids3D(centers=mu[idx], half_sizes=half, quaternions=quat, colors=[col],
                            fill_mode=rr.components.FillMode.Solid),
            static=True,
        )

    def log_spheres(
        self,
        centers: ArrayLike,
        radii: ArrayLike,
        entity: str = "world/obstacles",
        color: Sequence[int] | None = None,
    ) -> None:
        """Static spheres: centers (K, P), radii (K,) or a scalar (points with radii, see ``_spheres``)."""
        c = self._task(centers, "centers")
        c = c.reshape(-1, c.shape[-1])
        r = np.broadcast_to(_np(radii).reshape(-1), (c.shape[0],)) if c.shape[0] else np.zeros(0)
        self._extend(c, r)
        self._rec().log(entity, self._spheres(c, r, color if color is not None else COLORS["obstacle"]), static=True)

    def log_points(
        self,
        points: ArrayLike,
        entity: str = "world/points",
        color: Sequence[int] | None = None,
        radii: float | ArrayLike | None = None,
    ) -> None:
        """Static point cloud (K, P) as ``Points3D`` / ``Points2D`` (radii: scalar or (K,); default 2x line radius)."""
        p = self._task(points, "points")
        p = p.reshape(-1, p.shape[-1])
        r = 2.0 * self.line_radius if radii is None else _np(radii).reshape(-1)
        self._extend(p)
        self._rec().log(entity, self._points(p, color if color is not None else COLORS["points"], r, "path"),
                        static=True)

    def log_scene(self, scene, entity: str = "world/scene", color: Sequence[int] | None = None) -> list[str]:
        """Static primitives of problem 0 of a :class:`tgo.Scene` at ``{entity}/{type}``: spheres
        (:meth:`log_spheres`), oriented boxes (3-D ``Boxes3D``, 2-D closed outlines) and cylinders
        (``Cylinders3D``). Returns the entities."""
        col = color if color is not None else COLORS["scene"]
        out = []
        for kind, params in scene.primitives.items():
            valid = _np(params["valid"][0]).astype(bool)
            if not valid.any():
                continue
            c = self._task(_np(params["centers"][0])[valid], "centers")
            ent = f"{entity}/{kind}"
            if kind == "sphere":
                self.log_spheres(c, _np(params["radii"][0])[valid], entity=ent, color=col)
            elif kind == "box":
                h = _np(params["half_sizes"][0])[valid]
                R = _np(params["rotations"][0])[valid]
                self._extend(c, np.linalg.norm(h, axis=1))
                if self.dims == 2:
                    arch = self._strips(list(_box_outlines(c, h, R)), col, self.line_radius, "obstacle")
                else:
                    arch = rr.Boxes3D(centers=c, half_sizes=h, quaternions=_rotmat_to_quat_xyzw(R), colors=[col],
                                      fill_mode=rr.components.FillMode.Solid)
                self._rec().log(ent, arch, static=True)
            elif kind == "cylinder":
                u = _np(params["axes"][0])[valid]
                hl = _np(params["half_lengths"][0])[valid]
                r = _np(params["radii"][0])[valid]
                self._extend(c, np.hypot(r, hl))
                quat = _rotmat_to_quat_xyzw(np.stack([_z_to(a) for a in u]))
                self._rec().log(ent, rr.Cylinders3D(centers=c, radii=r, lengths=2 * hl, quaternions=quat,
                                                    colors=[col]), static=True)
            out.append(ent)
        return out

    # ------------------------------------------------------------------ temporal data
    def log_iterations(
        self,
        name: str,
        ee_history: ArrayLike,
        entity_root: str = "world/plans",
        color: Sequence[int] | None = None,
        start: int = 0,
    ) -> str:
        """EE path per iteration (T, N, P) at ``{entity_root}/{name}/ee`` on timeline ``iteration``.

        Iteration ``t`` of the history is logged at sequence ``start + t``.
        """
        h = self._task(ee_history, "ee_history")
        if h.ndim == 2:
            h = h[None]
        _check_ndim(h, 3, "ee_history", "(T, N, P)")
        entity = f"{entity_root}/{name}/ee"
        col = color if color is not None else self.plan_color(name)
        self._extend(h)
        rec = self._rec()
        try:
            for t, path in enumerate(h):
                rec.set_time("iteration", sequence=int(start) + t)
                rec.log(entity, self._strips([path], col, self.line_radius, "path", labels=[name]))
        finally:
            rec.reset_time()
        self._note_iteration(int(start) + h.shape[0] - 1)
        self._plans_per_iteration = True
        return entity

    def _note_iteration(self, last: int) -> None:
        self._last_iteration = last if self._last_iteration is None else max(self._last_iteration, last)

    def log_costs(
        self,
        name: str,
        costs: Mapping[str, ArrayLike],
        entity_root: str = "costs",
        start: int = 0,
        weights: Mapping[str, float] | None = None,
        plot: str | None = None,
    ) -> list[str]:
        """Cost curves ``{term: (T,)}`` as ``rr.Scalars`` at ``{entity_root}/{name}/{term}``, timeline ``iteration``.

        ``weights`` ``{term: λ}``: a weighted term is logged as λ·C (named ``"{name}: λ × {term}"``),
        so that the terms add up to the total; one with λ = 0 does not shape the plan and is left
        out. Terms without a weight (the total) are logged as given. The blueprint draws the
        curves of one call in one plot, ``plot`` (default ``"{name} cost per iteration"``).
        """
        rec = self._rec()
        out = []
        for term, values in costs.items():
            v = _np(values).reshape(-1)
            label = f"{name}/{term}"
            if weights is not None and term in weights:
                w = float(weights[term])
                if w == 0.0:
                    continue
                v, label = w * v, f"{name}: {w:g} × {term}"
            entity = f"{entity_root}/{name}/{term}"
            rec.log(entity, rr.SeriesLines(names=[label]), static=True)
            rec.send_columns(
                entity,
                indexes=[rr.TimeColumn("iteration", sequence=np.arange(v.shape[0]) + int(start))],
                columns=rr.Scalars.columns(scalars=v),
            )
            self._plots.setdefault(plot or f"{name} cost per iteration", []).append(entity)
            self._note_iteration(int(start) + v.shape[0] - 1)
            out.append(entity)
        return out

    def log_arm(
        self,
        name: str,
        link_points: ArrayLike,
        entity_root: str = "world/arm",
        color: Sequence[int] | None = None,
        ee_trace: bool = True,
        iteration: int | None = None,
        joints: bool = True,
    ) -> str:
        """Arm poses (N, L, P) on timeline ``waypoint``: one entry per waypoint.

        At ``{entity_root}/{name}`` a line strip through the L link origins (base ... EE),
        (``joints``) at ``.../joints`` points at the link origins, and (``ee_trace``) at ``.../ee_trace``
        the EE path up to the current waypoint. The entries also carry ``iteration``
        (default: the last iteration logged so far, if any; see the module docstring).
        """
        a = self._task(link_points, "link_points", 3, "(N, L, P)")
        N, L, P = a.shape
        entity = f"{entity_root}/{name}"
        col = color if color is not None else self.plan_color(name)
        self._extend(a)
        strips = rr.LineStrips2D if P == 2 else rr.LineStrips3D
        points = rr.Points2D if P == 2 else rr.Points3D
        it = self._last_iteration if iteration is None else int(iteration)
        self._send_waypoints(entity, strips, {"colors": [col], "radii": [1.5 * self.line_radius]}, "arm",
                             strips.columns(strips=list(a)).partition([1] * N), N, it)
        if joints:
            self._send_waypoints(f"{entity}/joints", points, {"colors": [COLORS["mean"]], "radii": [3.0 * self.line_radius]},
                                 "joints", points.columns(positions=a.reshape(-1, P)).partition([L] * N), N, it)
        if ee_trace:
            self._send_waypoints(f"{entity}/ee_trace", strips, {"colors": [col], "radii": [0.75 * self.line_radius]},
                                 "arm", strips.columns(strips=[a[: n + 1, -1] for n in range(N)]).partition([1] * N), N, it)
        return entity

    def log_body(
        self,
        name: str,
        centers: ArrayLike,
        radii: ArrayLike,
        entity_root: str = "world/arm",
        color: Sequence[int] | None = None,
        iteration: int | None = None,
    ) -> str:
        """The robot's body spheres along a motion: centers (N, U, P), radii (U,), one entry per
        waypoint on timeline ``waypoint`` at ``{entity_root}/{name}/links`` (in a light tint of the
        plan's color; 2-D: discs; ``iteration`` as in :meth:`log_arm`)."""
        c = self._task(centers, "centers", 3, "(N, U, P)")
        N, U, P = c.shape
        r = _np(radii).reshape(-1)
        if r.shape[0] != U:
            raise ValueError(f"radii: expected ({U},) for {U} body spheres, got {r.shape}")
        entity = f"{entity_root}/{name}/links"
        base = np.asarray((color if color is not None else self.plan_color(name))[:3], dtype=np.float64)
        col = tuple(int(v) for v in 0.5 * (base + 255.0)) + (255,)  # opaque (points are drawn without blending), lighter
        self._extend(c, np.broadcast_to(r, (N, U)))
        it = self._last_iteration if iteration is None else int(iteration)
        points = rr.Points2D if P == 2 else rr.Points3D  # as in _spheres
        self._send_waypoints(entity, points, {"colors": [col], "radii": r}, "obstacle",
                             points.columns(positions=c.reshape(-1, P)).partition([U] * N), N, it)
        return entity

    def _send_waypoints(self, entity: str, archetype, style: dict, layer: str | None, columns, N: int,
                        iteration: int | None) -> None:
        """One row per waypoint of ``columns`` (partitioned into N rows) on timeline ``waypoint``
        (and at ``iteration`` on ``iteration``), with the ``style`` components logged once, statically."""
        if self.dims == 2 and layer is not None:
            style = {**style, "draw_order": _ORDER_2D[layer]}
        rec = self._rec()
        rec.log(entity, archetype.from_fields(**style), static=True)
        indexes = [rr.TimeColumn("waypoint", sequence=np.arange(N))]
        if iteration is not None:
            indexes.append(rr.TimeColumn("iteration", sequence=np.full(N, iteration)))
        rec.send_columns(entity, indexes=indexes, columns=columns)
        self._waypoints = True

    def log_plan(self, name: str, robot, result, b: int = 0, final_entity: str | None = None, body: bool = True) -> None:
        """Problem ``b`` of a :class:`tgo.PlanResult` of ``robot``: the EE path per iteration (if
        ``result.history``), the cost curves (``total`` and the terms, zero-weight ones left out),
        the final EE path (static, at ``final_entity``, default ``world/plans/{name}/final``), and
        the arm along the final trajectory (timeline ``waypoint``): its skeleton, and the body
        spheres (``body``) or else the link origins."""
        q = result.trajectory[b]  # (N, D)
        if result.history is not None:
            self.log_iterations(name, _np(robot.kinematics(result.history[b], validate=False).positions[..., 0, :]))
        self.log_costs(name, {"total": result.cost[b], **{k: v[b] for k, v in result.costs.items()}},
                       weights=result.term_weights(b))
        points = _np(robot.kinematics(q, validate=False).positions)  # (N, 1 + U, P): EE, then the body spheres
        self.log_path(name, points[:, 0], entity=final_entity or f"world/plans/{name}/final")
        self.log_arm(name, robot.skeleton(q), ee_trace=False, joints=not body)  # the final EE path is static
        if body:
            self.log_body(name, points[:, 1:], robot.body_radii)

    # ------------------------------------------------------------------ blueprint
    def _scene_view(self) -> rrb.View:
        notes = []
        if self._plans_per_iteration:
            notes.append("timeline iteration: the plans per iteration")
        if self._waypoints:
            notes.append("timeline waypoint: the arm along the final plan")
        name = "scene" + (" · " + " · ".join(notes) if notes else "")
        lo = self._lo if self._lo is not None else np.zeros(self.dims or 3)
        hi = self._hi if self._hi is not None else np.ones(self.dims or 3)
        size = float(np.linalg.norm(hi - lo)) or 1.0
        if self.dims == 2:
            pad = 0.05 * size
            bounds = rrb.VisualBounds2D(x_range=[lo[0] - pad, hi[0] + pad], y_range=[-hi[1] - pad, -lo[1] + pad])
            return rrb.Spatial2DView(origin="/", contents=["world/**"], name=name, visual_bounds=bounds)
        center = 0.5 * (lo + hi)
        eye = center + _EYE_DISTANCE * size * _EYE_DIRECTION / np.linalg.norm(_EYE_DIRECTION)
        return rrb.Spatial3DView(origin="world", contents=["$origin/**"], name=name,
                                 eye_controls=rrb.EyeControls3D(position=eye, look_target=center, eye_up=[0, 0, 1]))

    def blueprint(self) -> rrb.Blueprint:
        """The layout the recording opens with: the scene view (2-D for P = 2, 3-D with an eye
        at the front right, above) at three quarters of the width, the cost plots stacked on the
        right (one per entry of ``plot`` in :meth:`log_costs`), the time panel on ``iteration``
        (else ``waypoint``), the blueprint and selection panels collapsed."""
        scene = self._scene_view()
        plots = [rrb.TimeSeriesView(origin="/", contents=ents, name=title) for title, ents in self._plots.items()]
        layout = rrb.Horizontal(scene, rrb.Vertical(*plots), column_shares=[_SCENE_SHARE, 1.0]) if plots else scene
        timeline = "iteration" if self._last_iteration is not None else "waypoint" if self._waypoints else None
        return rrb.Blueprint(
            layout,
            rrb.BlueprintPanel(state="collapsed"),
            rrb.SelectionPanel(state="collapsed"),
            rrb.TimePanel(state="collapsed", timeline=timeline),
            auto_views=False,
        )

    def send_blueprint(self, blueprint: rrb.BlueprintLike | None = None) -> None:
        """Send ``blueprint`` (default :meth:`blueprint`) as the recording's active and default one."""
        self._rec().send_blueprint(blueprint if blueprint is not None else self.blueprint())
        self._blueprint_sent = True


def read_recording(path: str | Path) -> dict[str, Any]:
    """Summarize an ``.rrd`` file with ``rerun.chunk.RrdReader`` (first recording store).

    Returns ``{"entities": sorted list of entity paths (no leading slash, rerun's internal
    ``__properties`` entities left out), "timelines": sorted list of timeline names
    (including rerun's automatic ``log_time``), "num_chunks": number of chunks read}``.
    """
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(path)
    entities: set[str] = set()
    timelines: set[str] = set()
    num_chunks = 0
    for chunk in RrdReader(path).stream():
        num_chunks += 1
        ent = chunk.entity_path.lstrip("/")
        if not ent.startswith("__"):
            entities.add(ent)
        timelines.update(chunk.timeline_names)
    return {"entities": sorted(entities), "timelines": sorted(timelines), "num_chunks": num_chunks}


_CONTAINER_KINDS = {1: "tabs", 2: "horizontal", 3: "vertical", 4: "grid"}


def read_blueprint(path: str | Path) -> dict[str, Any]:
    """The blueprint stored in an ``.rrd`` file (its blueprint store, read with ``RrdReader``).

    Returns ``{"application_id", "timeline": the time panel's timeline (or None), "views":
    [{"kind": "2D" | "3D" | "TimeSeries" | ..., "name", "origin", "contents": [queries],
    "area": the view's fraction of the viewport from the containers' shares}], in layout
    order}``. Raises ``ValueError`` if the file holds no blueprint.
    """
    import uuid

    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(path)
    reader = RrdReader(path)
    stores = reader.blueprints()
    if not stores:
        raise ValueError(f"{path}: no blueprint in this recording")
    fields: dict[str, dict[str, Any]] = {}  # entity -> component -> last value
    for chunk in reader.stream(store=stores[-1]):
        batch = chunk.to_record_batch()
        ent = fields.setdefault(chunk.entity_path.lstrip("/"), {})
        for name, column in zip(batch.schema.names, batch.columns):
            if ":" in name and len(column):
                ent[name.split(":", 1)[1]] = column[len(column) - 1].as_py()

    def first(values):
        return values[0] if isinstance(values, list) and values else values

    views = []

    def walk(ref: str, area: float) -> None:
        node = fields.get(ref, {})
        if ref.startswith("view/"):
            views.append({
                "kind": first(node.get("class_identifier")),
                "name": first(node.get("display_name")),
                "origin": first(node.get("space_origin")),
                "contents": list(fields.get(f"{ref}/ViewContents", {}).get("query") or []),
                "area": area,
            })
            return
        children = list(node.get("contents") or [])
        kind = _CONTAINER_KINDS.get(first(node.get("container_kind")), "grid")
        shares = node.get("col_shares") if kind == "horizontal" else node.get("row_shares") if kind == "vertical" else None
        if not shares or len(shares) != len(children):
            shares = [1.0] * len(children)
        total = float(sum(shares)) or 1.0
        for child, share in zip(children, shares):
            walk(child, area * (1.0 if kind == "tabs" else share / total))

    root = first(fields.get("viewport", {}).get("root_container"))
    if root is not None:
        walk(f"container/{uuid.UUID(bytes=bytes(root))}", 1.0)
    return {
        "application_id": stores[-1].application_id,
        "timeline": first(fields.get("time_panel", {}).get("timeline")),
        "views": views,
    }
