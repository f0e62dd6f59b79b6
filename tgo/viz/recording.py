"""Write Rerun ``.rrd`` files for tgo experiments (never a viewer, never a socket).

A :class:`Recording` wraps one :class:`rerun.RecordingStream` whose only sink is a
file (``RecordingStream.save(path)``, the file sink of rerun-sdk 0.41;
:class:`tgo.viz.rerun_stream.TaskSpaceStream`). Nothing here spawns a viewer or opens a network
connection; open the file afterwards with ``rerun file.rrd``. Inputs are numpy arrays or torch tensors. The first task-space input
fixes the recording's P: a planar robot (P = 2) is logged with 2-D archetypes
(``Points2D``, ``LineStrips2D``; covariance ellipses as closed line strips), a spatial one
(P = 3) with 3-D ones; mixing the two raises ``ValueError``.

On :meth:`Recording.close` a blueprint (:meth:`Recording.blueprint`) is sent with the data,
so the native and the web viewer open the file the same way: the scene view (2-D or 3-D,
framed on the logged data) takes three quarters of the width, one plot per planner with its
weighted cost terms and their total stacks on the right, and the time panel opens on ``iteration``.
:func:`read_blueprint` reads it back (both in :mod:`tgo.viz.blueprint`).

Example::

    import tgo
    from tgo.viz.recording import Recording, read_blueprint, read_recording

    with Recording("planar.rrd", recording_name="planar3 demo") as rec:
        rec.log_demonstrations(demo_ee)                     # (M, N, P) -> world/demos/{m}
        rec.log_distribution(mean_ee, cov_ee, n_sigma=2.0)  # (N, P), (N, P, P)
        rec.log_spheres(scene_centers, scene_radii)         # (K, P), (K,) -> world/obstacles
        rec.log_iterations("tgo", ee_history)               # (T, N, P) on timeline "iteration"
        rec.log_costs("tgo", {"smooth": s, "obs": o, "man": m}, weights={"man": 0.0})  # man: not logged
        rec.log_arm("tgo", link_points)                     # (N, L, P) on timeline "waypoint"
        rec.log_body("tgo", body_spheres, radii)             # (N, U, P), (U,) on timeline "waypoint"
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

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import rerun as rr

from tgo.viz.blueprint import read_blueprint
from tgo.viz.drawing import (
    COLORS,
    PLAN_COLORS,
    ArrayLike,
    box_outlines,
    check_ndim,
    as_numpy,
    rotmat_to_quat_xyzw,
    rotation_z_to,
    covariance_ellipsoids,
    covariance_outlines,
)
from tgo.viz.rerun_stream import TaskSpaceStream

__all__ = ["COLORS", "PLAN_COLORS", "Recording", "read_blueprint", "read_recording"]


class Recording(TaskSpaceStream):
    """tgo's entities in one Rerun recording written to ``path`` (an ``.rrd`` file); see the module
    docstring for their layout. ``path``, ``application_id``, ``recording_name``, ``line_radius``
    and ``dims`` are those of :class:`tgo.viz.rerun_stream.TaskSpaceStream`."""

    # ------------------------------------------------------------------ static data
    def log_path(self, name: str, path: ArrayLike, entity: str | None = None, color: Sequence[int] | None = None,
                 radius: float | None = None) -> str:
        """Static line strip of an (N, P) path at ``entity`` (default ``world/paths/{name}``)."""
        p = self._task(path, "path", 2, "(N, P)")
        entity = entity or f"world/paths/{name}"
        col = color if color is not None else self.plan_color(name) if name.lower() in PLAN_COLORS else COLORS["path"]
        self._extend(p)
        self._rec().log(entity, self._strips([p], col, radius or self.line_radius, "path", labels=[name]), static=True)
        return entity

    def log_demonstrations(self, ee_paths: ArrayLike, entity: str = "world/demos",
                           color: Sequence[int] | None = None) -> None:
        """Static EE paths of M demonstrations (M, N, P): one line strip per demo at ``{entity}/{m}``."""
        d = self._task(ee_paths, "ee_paths", 3, "(M, N, P)")
        col = color if color is not None else COLORS["demo"]
        self._extend(d)
        rec = self._rec()
        for m, path in enumerate(d):
            rec.log(f"{entity}/{m}", self._strips([path], col, 0.75 * self.line_radius, "demo"), static=True)

    def log_distribution(self, mean: ArrayLike, cov: ArrayLike, entity: str = "world/distribution",
                         n_sigma: float = 1.0, every: int = 1, mean_color: Sequence[int] | None = None,
                         cov_color: Sequence[int] | None = None, flat_half_size: float = 1e-3) -> None:
        """Static mean path (N, P) at ``{entity}/mean`` and covariances (N, P, P) at ``{entity}/covariance``.

        At every ``every``-th waypoint the ``n_sigma`` ellipsoid (3-D: ``rr.Ellipsoids3D``, half
        sizes ``n_sigma * sqrt(eigenvalues)``, rotations from the eigenvectors) or ellipse (2-D:
        a closed ``LineStrips2D`` outline, :func:`covariance_outlines`). ``flat_half_size`` (m)
        is kept for callers of the 3-D lifting in :func:`covariance_ellipsoids`.
        """
        mu = self._task(mean, "mean", 2, "(N, P)")
        C = as_numpy(cov)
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

    def log_spheres(self, centers: ArrayLike, radii: ArrayLike, entity: str = "world/obstacles",
                    color: Sequence[int] | None = None) -> None:
        """Static spheres: centers (K, P), radii (K,) or a scalar (points with radii, see ``_spheres``)."""
        c = self._task(centers, "centers")
        c = c.reshape(-1, c.shape[-1])
        r = np.broadcast_to(as_numpy(radii).reshape(-1), (c.shape[0],)) if c.shape[0] else np.zeros(0)
        self._extend(c, r)
        self._rec().log(entity, self._spheres(c, r, color if color is not None else COLORS["obstacle"]), static=True)

    def log_points(self, points: ArrayLike, entity: str = "world/points", color: Sequence[int] | None = None,
                   radii: float | ArrayLike | None = None) -> None:
        """Static point cloud (K, P) as ``Points3D`` / ``Points2D`` (radii: scalar or (K,); default 2x line radius)."""
        p = self._task(points, "points")
        p = p.reshape(-1, p.shape[-1])
        r = 2.0 * self.line_radius if radii is None else as_numpy(radii).reshape(-1)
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
            valid = as_numpy(params["valid"][0]).astype(bool)
            if not valid.any():
                continue
            c = self._task(as_numpy(params["centers"][0])[valid], "centers")
            ent = f"{entity}/{kind}"
            if kind == "sphere":
                self.log_spheres(c, as_numpy(params["radii"][0])[valid], entity=ent, color=col)
            elif kind == "box":
                h = as_numpy(params["half_sizes"][0])[valid]
                R = as_numpy(params["rotations"][0])[valid]
                self._extend(c, np.linalg.norm(h, axis=1))
                if self.dims == 2:
                    arch = self._strips(list(box_outlines(c, h, R)), col, self.line_radius, "obstacle")
                else:
                    arch = rr.Boxes3D(centers=c, half_sizes=h, quaternions=rotmat_to_quat_xyzw(R), colors=[col],
                                      fill_mode=rr.components.FillMode.Solid)
                self._rec().log(ent, arch, static=True)
            elif kind == "cylinder":
                u = as_numpy(params["axes"][0])[valid]
                hl = as_numpy(params["half_lengths"][0])[valid]
                r = as_numpy(params["radii"][0])[valid]
                self._extend(c, np.hypot(r, hl))
                quat = rotmat_to_quat_xyzw(np.stack([rotation_z_to(a) for a in u]))
                self._rec().log(ent, rr.Cylinders3D(centers=c, radii=r, lengths=2 * hl, quaternions=quat,
                                                    colors=[col]), static=True)
            out.append(ent)
        return out

    # ------------------------------------------------------------------ temporal data
    def log_iterations(self, name: str, ee_history: ArrayLike, entity_root: str = "world/plans",
                       color: Sequence[int] | None = None, start: int = 0) -> str:
        """EE path per iteration (T, N, P) at ``{entity_root}/{name}/ee`` on timeline ``iteration``.

        Iteration ``t`` of the history is logged at sequence ``start + t``.
        """
        h = self._task(ee_history, "ee_history")
        if h.ndim == 2:
            h = h[None]
        check_ndim(h, 3, "ee_history", "(T, N, P)")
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

    def log_costs(self, name: str, costs: Mapping[str, ArrayLike], entity_root: str = "costs", start: int = 0,
                  weights: Mapping[str, float] | None = None, plot: str | None = None,
                  given_weights: Mapping[str, float] | None = None) -> list[str]:
        """Cost curves ``{term: (T,)}`` as ``rr.Scalars`` at ``{entity_root}/{name}/{term}``, timeline ``iteration``.

        ``weights`` ``{term: λ}``: a weighted term is logged as λ·C (named ``"{name}: λ × {term}"``),
        so that the terms add up to the total; one with λ = 0 does not shape the plan and is left
        out. Terms without a weight (the total) are logged as given. ``given_weights`` ``{term: θ}``:
        the weights the user gave, of which ``weights`` are the ones applied (``cost_scale:
        normalized`` scales them); the names then carry θ, and ``(normalized)`` where λ ≠ θ:
        ``"tgo: 1 × smooth (normalized)"`` is the curve λ·C of the term whose given weight is 1.
        The blueprint draws the curves of one call in one plot, ``plot`` (default
        ``"{name} cost per iteration"``).
        """
        rec = self._rec()
        out = []
        for term, values in costs.items():
            v = as_numpy(values).reshape(-1)
            label = f"{name}/{term}"
            if weights is not None and term in weights:
                w = float(weights[term])
                if w == 0.0:
                    continue
                theta = float(given_weights[term]) if given_weights and term in given_weights else w
                label = f"{name}: {theta:g} × {term}" + ("" if math.isclose(theta, w, rel_tol=1e-9) else " (normalized)")
                v = w * v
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

    def log_arm(self, name: str, link_points: ArrayLike, entity_root: str = "world/arm",
                color: Sequence[int] | None = None, ee_trace: bool = True, iteration: int | None = None,
                joints: bool = True) -> str:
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

    def log_body(self, name: str, centers: ArrayLike, radii: ArrayLike, entity_root: str = "world/arm",
                 color: Sequence[int] | None = None, iteration: int | None = None) -> str:
        """The robot's body spheres along a motion: centers (N, U, P), radii (U,), one entry per
        waypoint on timeline ``waypoint`` at ``{entity_root}/{name}/links`` (in a light tint of the
        plan's color; 2-D: discs; ``iteration`` as in :meth:`log_arm`)."""
        c = self._task(centers, "centers", 3, "(N, U, P)")
        N, U, P = c.shape
        r = as_numpy(radii).reshape(-1)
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

    def log_plan(self, name: str, robot, result, b: int = 0, final_entity: str | None = None, body: bool = True) -> None:
        """Problem ``b`` of a :class:`tgo.PlanResult` of ``robot``: the EE path per iteration (if
        ``result.history``), the cost curves (``total`` and the terms, zero-weight ones left out),
        the final EE path (static, at ``final_entity``, default ``world/plans/{name}/final``), and
        the arm along the final trajectory (timeline ``waypoint``): its skeleton, and the body
        spheres (``body``) or else the link origins."""
        q = result.trajectory[b]  # (N, D)
        if result.history is not None:
            self.log_iterations(name, as_numpy(robot.kinematic_state(result.history[b], validate=False).positions[..., 0, :]))
        self.log_costs(name, {"total": result.cost[b], **{k: v[b] for k, v in result.term_costs.items()}},
                       weights=result.term_weights(b), given_weights=result.term_weights(b, given=True))
        points = as_numpy(robot.kinematic_state(q, validate=False).positions)  # (N, 1 + U, P): EE, then the body spheres
        self.log_path(name, points[:, 0], entity=final_entity or f"world/plans/{name}/final")
        self.log_arm(name, robot.skeleton(q), ee_trace=False, joints=not body)  # the final EE path is static
        if body:
            self.log_body(name, points[:, 1:], robot.body_radii)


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
