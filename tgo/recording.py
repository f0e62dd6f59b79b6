"""Write Rerun ``.rrd`` files for tgo experiments (never a viewer, never a socket).

A :class:`Recording` wraps one :class:`rerun.RecordingStream` whose only sink is a
file (``RecordingStream.save(path)``, the file sink of rerun-sdk 0.41). Nothing here
spawns a viewer or opens a network connection; open the file afterwards with
``rerun file.rrd``. Inputs are numpy arrays or torch tensors. Task-space data with
P = 2 (planar arm) is lifted to 3-D with z = 0, so planar and spatial (P = 3) robots
share one code path and one 3-D view.

Example::

    import tgo
    from tgo.recording import Recording, read_recording

    with Recording("planar.rrd", recording_name="planar3 demo") as rec:
        rec.log_demonstrations(demo_ee)                     # (M, N, P) -> world/demos/{m}
        rec.log_distribution(mean_ee, cov_ee, n_sigma=2.0)  # (N, P), (N, P, P)
        rec.log_spheres(scene_centers, scene_radii)         # (K, P), (K,) -> world/obstacles
        rec.log_iterations("tgo", ee_history)               # (T, N, P) on timeline "iteration"
        rec.log_costs("tgo", {"smooth": s, "obs": o})       # (T,) each -> costs/tgo/{term}
        rec.log_arm("tgo", link_points)                     # (N, L, P) on timeline "waypoint"
    info = read_recording("planar.rrd")
    # {"entities": ["costs/tgo/obs", ..., "world/plans/tgo/ee"],
    #  "timelines": ["iteration", "log_time", "waypoint"], "num_chunks": 23}

Entity layout (all paths without a leading slash):

* ``world``                          static view coordinates (right-handed, Z up)
* ``world/demos/{m}``                one static line strip per demonstration
* ``world/distribution/mean``        static line strip of the mean path
* ``world/distribution/covariance``  static ``Ellipsoids3D``, one per waypoint (``every``)
* ``world/obstacles``                static ``Ellipsoids3D`` spheres
* ``world/points`` (or any entity)   static ``Points3D`` point cloud
* ``world/scene/{sphere,box,cylinder}`` static primitives of a :class:`tgo.Scene` (:meth:`Recording.log_scene`)
* ``world/plans/{name}/ee``          EE path per optimizer iteration, timeline ``iteration``
* ``world/arm/{name}``               arm line strip through the link origins, timeline ``waypoint``
* ``world/arm/{name}/joints``        ``Points3D`` at the link origins, timeline ``waypoint``
* ``world/arm/{name}/ee_trace``      EE path up to the current waypoint, timeline ``waypoint``
* ``world/paths/{name}``             static line strip (:meth:`Recording.log_path`)
* ``costs/{name}/{term}``            ``Scalars`` on timeline ``iteration``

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

__all__ = ["COLORS", "PLAN_COLORS", "Recording", "read_recording"]

# RGB(A) defaults, uint8.
COLORS: dict[str, tuple[int, ...]] = {
    "demo": (150, 150, 150, 160),
    "mean": (0, 0, 0, 255),
    "covariance": (90, 90, 90, 60),
    "obstacle": (70, 70, 70, 255),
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


def _lift(x: ArrayLike, name: str = "points") -> np.ndarray:
    """Last axis P = 2 -> 3 (z = 0); P = 3 unchanged."""
    a = _np(x)
    if a.ndim == 0 or a.shape[-1] not in (2, 3):
        raise ValueError(f"{name}: last axis must be P = 2 or 3, got shape {a.shape}")
    if a.shape[-1] == 2:
        a = np.concatenate([a, np.zeros(a.shape[:-1] + (1,))], axis=-1)
    return a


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


class Recording:
    """One Rerun recording written to ``path`` (an ``.rrd`` file); see the module docstring.

    Parameters
    ----------
    path:
        Output ``.rrd`` file (parent directories are created).
    application_id:
        Rerun application id (recordings are grouped by it in the viewer).
    recording_name:
        Optional human-readable recording name (a recording property).
    line_radius:
        Default radius (m) of line strips; point radii default to twice this.
    """

    def __init__(
        self,
        path: str | Path,
        application_id: str = "tgo",
        recording_name: str | None = None,
        *,
        line_radius: float = 0.004,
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
        if recording_name is not None:
            self.stream.send_recording_name(recording_name)
        self.stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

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
        """Flush and disconnect the file sink (writes the RRD footer). Idempotent."""
        if self._closed:
            return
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
        p = _lift(path, "path")
        _check_ndim(p, 2, "path", "(N, P)")
        entity = entity or f"world/paths/{name}"
        col = color if color is not None else self.plan_color(name) if name.lower() in PLAN_COLORS else COLORS["path"]
        self._rec().log(
            entity,
            rr.LineStrips3D([p], colors=[col], radii=[radius or self.line_radius], labels=[name]),
            static=True,
        )
        return entity

    def log_demonstrations(
        self,
        ee_paths: ArrayLike,
        entity: str = "world/demos",
        color: Sequence[int] | None = None,
    ) -> None:
        """Static EE paths of M demonstrations (M, N, P): one line strip per demo at ``{entity}/{m}``."""
        d = _lift(ee_paths, "ee_paths")
        _check_ndim(d, 3, "ee_paths", "(M, N, P)")
        col = color if color is not None else COLORS["demo"]
        rec = self._rec()
        for m, path in enumerate(d):
            rec.log(
                f"{entity}/{m}",
                rr.LineStrips3D([path], colors=[col], radii=[0.75 * self.line_radius]),
                static=True,
            )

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
        """Static mean path (N, P) at ``{entity}/mean`` and covariance ellipsoids (N, P, P).

        Ellipsoids (``rr.Ellipsoids3D`` at ``{entity}/covariance``) are drawn at every
        ``every``-th waypoint, with half-sizes ``n_sigma * sqrt(eigenvalues)`` and rotations
        from the eigenvectors; for P = 2 their z half-size is ``flat_half_size`` (m).
        """
        mu = _lift(mean, "mean")
        _check_ndim(mu, 2, "mean", "(N, P)")
        C = _np(cov)
        if C.shape != (mu.shape[0], _np(mean).shape[-1], _np(mean).shape[-1]):
            raise ValueError(f"cov: expected shape (N, P, P) matching mean, got {C.shape}")
        every = max(int(every), 1)
        rec = self._rec()
        rec.log(
            f"{entity}/mean",
            rr.LineStrips3D(
                [mu], colors=[mean_color if mean_color is not None else COLORS["mean"]], radii=[self.line_radius]
            ),
            static=True,
        )
        idx = np.arange(0, mu.shape[0], every)
        half, quat = covariance_ellipsoids(C[idx], n_sigma=n_sigma, flat_half_size=flat_half_size)
        rec.log(
            f"{entity}/covariance",
            rr.Ellipsoids3D(
                centers=mu[idx],
                half_sizes=half,
                quaternions=quat,
                colors=[cov_color if cov_color is not None else COLORS["covariance"]],
                fill_mode=rr.components.FillMode.Solid,
            ),
            static=True,
        )

    def log_spheres(
        self,
        centers: ArrayLike,
        radii: ArrayLike,
        entity: str = "world/obstacles",
        color: Sequence[int] | None = None,
    ) -> None:
        """Static spheres (``rr.Ellipsoids3D``): centers (K, P), radii (K,) or a scalar."""
        c = _lift(centers, "centers").reshape(-1, 3)
        r = np.broadcast_to(_np(radii).reshape(-1), (c.shape[0],)) if c.shape[0] else np.zeros(0)
        self._rec().log(
            entity,
            rr.Ellipsoids3D(
                centers=c,
                radii=r,
                colors=[color if color is not None else COLORS["obstacle"]],
                fill_mode=rr.components.FillMode.Solid,
            ),
            static=True,
        )

    def log_points(
        self,
        points: ArrayLike,
        entity: str = "world/points",
        color: Sequence[int] | None = None,
        radii: float | ArrayLike | None = None,
    ) -> None:
        """Static point cloud (K, P) as ``rr.Points3D`` (radii: scalar or (K,); default 2x line radius)."""
        p = _lift(points, "points").reshape(-1, 3)
        r = 2.0 * self.line_radius if radii is None else _np(radii).reshape(-1)
        self._rec().log(
            entity,
            rr.Points3D(p, colors=[color if color is not None else COLORS["points"]], radii=r),
            static=True,
        )

    def log_scene(self, scene, entity: str = "world/scene", color: Sequence[int] | None = None) -> list[str]:
        """Static primitives of problem 0 of a :class:`tgo.Scene`: spheres as ``Ellipsoids3D``,
        oriented boxes as ``Boxes3D`` and cylinders as ``Cylinders3D`` at ``{entity}/{type}``
        (planar scenes are lifted to z = 0, boxes with a thin z extent). Returns the entities."""
        col = [color if color is not None else COLORS["obstacle"][:3] + (120,)]
        out = []
        for kind, params in scene.primitives.items():
            valid = _np(params["valid"][0]).astype(bool)
            if not valid.any():
                continue
            c = _lift(_np(params["centers"][0])[valid], "centers").reshape(-1, 3)
            ent = f"{entity}/{kind}"
            if kind == "sphere":
                self.log_spheres(c, _np(params["radii"][0])[valid], entity=ent, color=col[0])
            elif kind == "box":
                h = _np(params["half_sizes"][0])[valid]
                R = _np(params["rotations"][0])[valid]
                if h.shape[1] == 2:  # planar: lift to 3-D
                    h = np.concatenate([h, np.full((len(h), 1), 0.005)], 1)
                    R3 = np.tile(np.eye(3), (len(R), 1, 1))
                    R3[:, :2, :2] = R
                    R = R3
                quat = _rotmat_to_quat_xyzw(R)
                self._rec().log(ent, rr.Boxes3D(centers=c, half_sizes=h, quaternions=quat, colors=col,
                                                fill_mode=rr.components.FillMode.Solid), static=True)
            elif kind == "cylinder":
                u = _np(params["axes"][0])[valid]
                quat = _rotmat_to_quat_xyzw(np.stack([_z_to(a) for a in u]))
                self._rec().log(ent, rr.Cylinders3D(centers=c, radii=_np(params["radii"][0])[valid],
                                                    lengths=2 * _np(params["half_lengths"][0])[valid],
                                                    quaternions=quat, colors=col), static=True)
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
        h = _lift(ee_history, "ee_history")
        if h.ndim == 2:
            h = h[None]
        _check_ndim(h, 3, "ee_history", "(T, N, P)")
        entity = f"{entity_root}/{name}/ee"
        col = color if color is not None else self.plan_color(name)
        rec = self._rec()
        try:
            for t, path in enumerate(h):
                rec.set_time("iteration", sequence=int(start) + t)
                rec.log(entity, rr.LineStrips3D([path], colors=[col], radii=[self.line_radius], labels=[name]))
        finally:
            rec.reset_time()
        return entity

    def log_costs(
        self,
        name: str,
        costs: Mapping[str, ArrayLike],
        entity_root: str = "costs",
        start: int = 0,
    ) -> list[str]:
        """Cost curves ``{term: (T,)}`` as ``rr.Scalars`` at ``{entity_root}/{name}/{term}``, timeline ``iteration``."""
        rec = self._rec()
        out = []
        for term, values in costs.items():
            v = _np(values).reshape(-1)
            entity = f"{entity_root}/{name}/{term}"
            rec.log(entity, rr.SeriesLines(names=[f"{name}/{term}"]), static=True)
            rec.send_columns(
                entity,
                indexes=[rr.TimeColumn("iteration", sequence=np.arange(v.shape[0]) + int(start))],
                columns=rr.Scalars.columns(scalars=v),
            )
            out.append(entity)
        return out

    def log_arm(
        self,
        name: str,
        link_points: ArrayLike,
        entity_root: str = "world/arm",
        color: Sequence[int] | None = None,
        ee_trace: bool = True,
    ) -> str:
        """Arm poses (N, L, P) on timeline ``waypoint``: one entry per waypoint.

        At ``{entity_root}/{name}`` a line strip through the L link origins (base ... EE),
        at ``.../joints`` points at the link origins, and (``ee_trace``) at ``.../ee_trace``
        the EE path up to the current waypoint.
        """
        a = _lift(link_points, "link_points")
        _check_ndim(a, 3, "link_points", "(N, L, P)")
        entity = f"{entity_root}/{name}"
        col = color if color is not None else self.plan_color(name)
        rec = self._rec()
        try:
            for n, links in enumerate(a):
                rec.set_time("waypoint", sequence=n)
                rec.log(entity, rr.LineStrips3D([links], colors=[col], radii=[1.5 * self.line_radius]))
                rec.log(f"{entity}/joints", rr.Points3D(links, colors=[COLORS["mean"]], radii=3.0 * self.line_radius))
                if ee_trace:
                    rec.log(
                        f"{entity}/ee_trace",
                        rr.LineStrips3D([a[: n + 1, -1]], colors=[col], radii=[0.75 * self.line_radius]),
                    )
        finally:
            rec.reset_time()
        return entity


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
