"""Robot models: a URDF through pytorch-kinematics, an end effector, and body spheres.

One forward-kinematics pass gives every link frame; end-effector and body-sphere positions,
their Jacobians and the vector-Jacobian products that cost gradients need all come from
those frames, for joint configurations of any leading batch shape.

Body spheres (:class:`tgo.BodySpheres`) are given explicitly or derived from a URDF's
``<collision>`` shapes; spheres on links that no joint moves (the base) are left out of the
body: they cannot react to an obstacle. The URDF is read through :mod:`tgo.robot.urdf`, the
Jacobians come from :class:`tgo.robot.kinematic_state.KinematicState`.

Example::

    import torch, tgo
    robot = tgo.Robot.builtin("planar3")
    q = torch.zeros(4, 50, robot.dof, dtype=torch.float64)   # (B, N, D)
    x, J = robot.end_effector(q)                             # (B, N, P), (B, N, P, D)
    xb, Jb = robot.sphere_centers(q)                            # (B, N, U, P), (B, N, U, P, D)

    panda = tgo.Robot.builtin("panda")     # example-robot-data's panda_collision.urdf, 7 DOF
    panda.num_body_spheres                  # spheres derived from the collision primitives
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import torch
from torch import Tensor

from tgo.robot.spheres.body_spheres import BodySpheres
from tgo.robot.builtin import builtin_arguments
from tgo.robot.kinematic_layout import KinematicLayout
from tgo.robot.kinematic_state import KinematicState
from tgo.robot.kinematic_tree import KinematicTree
from tgo.robot.pk_chain import build_chain
from tgo.robot.urdf import fix_joints, joint_limits, joint_velocity_limits, planning_urdf, set_joint_limits
from tgo.robot.spheres.fit import fit_request, fit_urdf, split_options

__all__ = ["Robot"]

class Robot:
    """A kinematic chain from a URDF with an end effector and body spheres.

    Use :meth:`builtin` or :meth:`from_urdf`; the URDF may also be given as text or bytes in
    any encoding (:func:`planning_urdf`). Joint values follow ``joint_names`` (the URDF's
    movable joints in pytorch-kinematics order, without mimic joints, which follow their
    leader). Positions live in ``task_dim`` = P coordinates (``task_axes`` of the world frame):
    2 for the planar arm, 3 for spatial arms. The root link stays fixed in the world (a floating
    base is fixed; ``notes`` says so). ``unlimited_joints`` names the joints whose URDF gives no
    limits (NaN in ``lower``/``upper``): a :class:`tgo.Planner` refuses the robot until they
    are given.
    """

    def __init__(
        self,
        urdf: str | bytes,
        end_effector: str,
        body: BodySpheres,
        task_axes: Sequence[int] = (0, 1, 2),
        ee_offset: Sequence[float] = (0.0, 0.0, 0.0),
        name: str = "robot",
    ):
        self.name = name
        urdf, self.notes = planning_urdf(urdf)
        self._urdf = urdf
        self.sphere_fit = None  # the tgo.robot.spheres.fit.SphereFit that gave the body spheres, if any
        try:
            chain = build_chain(urdf)
        except ValueError as exc:
            raise ValueError(f"robot '{name}': {exc}") from exc
        self._chain64 = chain
        try:  # the FK that tgo runs: float64 URDF constants, one pass over the tree
            self._tree = KinematicTree.from_urdf(urdf, chain=chain)
        except ValueError as exc:
            raise ValueError(f"robot '{name}': {exc}") from None
        tree = self._tree
        self.joint_names: list[str] = list(tree.joint_names)  # mimic joints follow their leader: not DOFs
        self.link_names: list[str] = list(chain.get_frame_names(exclude_fixed=False))
        self.dof = len(self.joint_names)
        if self.dof == 0:
            raise ValueError(f"robot '{name}': expected at least one movable joint, the URDF has none")
        for link in (end_effector, *body.links):
            if link not in chain.frame_to_idx:
                raise ValueError(f"robot '{name}': unknown link '{link}', expected one of {self.link_names}")
        # Links that no joint moves (the base) are left out of the body: their spheres would add
        # a constant to the obstacle cost and could never be moved out of a collision.
        moving = tree.ancestor_mask.any(0)  # (F,) frame has a movable ancestor joint
        self.static_links = tuple(l for l in self.link_names if not bool(moving[chain.frame_to_idx[l]]))
        keep = np.array([bool(moving[chain.frame_to_idx[l]]) for l in body.links], dtype=bool)
        if body.links and not keep.any():
            raise ValueError(f"robot '{name}': every body sphere is on a link that cannot move ({sorted(set(body.links))}), "
                             "so none would react to an obstacle: give spheres on the moving links with --body-spheres FILE")
        if not keep.all():
            body = body.subset(keep)
        task_axes = tuple(int(a) for a in task_axes)
        if not task_axes or any(a not in (0, 1, 2) for a in task_axes) or len(set(task_axes)) != len(task_axes):
            raise ValueError(f"robot '{name}': expected task_axes as distinct values in (0, 1, 2), got {task_axes}")
        self.task_axes = task_axes
        self.task_dim = len(task_axes)
        self.end_effector_link = end_effector
        self.body = body
        self.num_body_spheres = len(body.links)
        low, high, self.unlimited_joints = joint_limits(urdf, self.joint_names)
        self.lower = torch.tensor(low, dtype=torch.float64)  # (D,) NaN where the URDF gives no limit
        self.upper = torch.tensor(high, dtype=torch.float64)
        # (D,) rad/s or m/s from <limit velocity>, NaN where the URDF gives none (tgo.timing.motion_limits)
        self.max_velocity = torch.tensor(joint_velocity_limits(urdf, self.joint_names), dtype=torch.float64)
        self.body_radii = torch.as_tensor(body.radii, dtype=torch.float64)

        point_links = [end_effector, *body.links]
        self._point_frame_idx = torch.tensor([chain.frame_to_idx[l] for l in point_links], dtype=torch.long)
        offsets = np.concatenate([np.asarray(ee_offset, dtype=np.float64).reshape(1, 3), body.offsets], 0)
        self._point_offsets = torch.as_tensor(offsets)  # (K, 3)
        # Jacobians are built over the M motions (frames a joint moves: the joints' own, then mimic
        # frames) and mapped to the D joints by the (M, D) multipliers (None without mimic joints).
        ancestors = tree.motion_ancestor_mask.to(torch.float64)  # (M, F)
        self._point_mask = ancestors[:, self._point_frame_idx].T.contiguous()  # (K, M)
        self._motion_frame_idx = tree.motion_frame_idx.clone()  # (M,)
        self._is_revolute = tree.motion_revolute.clone()  # (M,)
        self._axes = tree.motion_axes.clone()  # (M, 3) unit axes, parsed in float64
        self._motion_map = tree.motion_map.clone() if tree.has_mimic else None  # (M, D)
        # (M, M): motion i is motion j or one of its ancestors (for derivatives of Jacobians)
        self._joint_ancestor = tree.motion_ancestor_mask[:, tree.motion_frame_idx].to(torch.bool)
        self._cache: dict = {}
        ee_idx = chain.frame_to_idx[end_effector]
        self._skeleton_idx = torch.as_tensor(chain.parents_indices[ee_idx], dtype=torch.long).reshape(-1)
        self._readout = self._readout_matrix()

    def _readout_matrix(self) -> Tensor:
        """(K + 2D, 4F) float64: the point positions, joint axes and joint origins as linear
        combinations of the frames' pose columns (the tree's (F, 4, Bf, 3) layout), so one GEMM
        reads all of them off one FK pass. Row k (a point on frame f with offset o):
        [o, 1] at columns 4f..4f+3 (R o + t); row K + j (joint j moving frame f, axis a):
        [a, 0] (R a); row K + D + j: [0, 0, 0, 1] (t)."""
        K, D, F = len(self._point_frame_idx), self._tree.num_motions, self._tree.num_frames
        S = torch.zeros(K + 2 * D, 4 * F, dtype=torch.float64)
        for k, f in enumerate(self._point_frame_idx.tolist()):
            S[k, 4 * f : 4 * f + 3] = self._point_offsets[k]
            S[k, 4 * f + 3] = 1.0
        for j, f in enumerate(self._motion_frame_idx.tolist()):
            S[K + j, 4 * f : 4 * f + 3] = self._axes[j]
            S[K + D + j, 4 * f + 3] = 1.0
        return S

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        end_effector: str,
        body_spheres: Sequence[dict] | Mapping | BodySpheres | str | Path | None = None,
        task_axes: Sequence[int] = (0, 1, 2),
        ee_offset: Sequence[float] = (0.0, 0.0, 0.0),
        name: str | None = None,
        fixed_joints: Mapping[str, float] | None = None,
        sphere_options: Mapping | None = None,
        package_dirs: Mapping[str, str | Path] | Sequence[str | Path] | None = None,
        limits: Mapping[str, Sequence[float]] | None = None,
        sphere_cache: bool | str | Path = False,
    ) -> "Robot":
        """Load a URDF file (any XML encoding). ``body_spheres`` is a :class:`BodySpheres`, a list
        of entries for :meth:`BodySpheres.from_spec`, a YAML file (see :meth:`BodySpheres.load`),
        ``"auto"``: spheres derived from the URDF's collision shapes (:meth:`BodySpheres.from_urdf`,
        with ``sphere_options``; links with a mesh or box get fitted spheres,
        :func:`tgo.robot.spheres.fit.fit_urdf`, whose figures stay in ``sphere_fit``), or a fit's settings
        ``{budget: N, ...}`` (:class:`tgo.robot.spheres.fit.SphereFitConfig`; also as a YAML file
        ``body_spheres: {budget: N}``). Meshes are looked up relative to the URDF and
        ``package://`` paths through ``package_dirs`` (see :func:`tgo.robot.packages.package_roots`). Without body
        points the end effector alone is checked for collision. ``fixed_joints`` ``{joint:
        value}`` turns joints into fixed ones (:func:`fix_joints`), e.g. a gripper's fingers;
        ``limits`` ``{joint: (lower, upper)}`` sets joint limits (:func:`set_joint_limits`), e.g.
        for a joint whose URDF gives none. ``sphere_cache`` keeps fitted spheres on disk across
        runs (True: the user's cache folder, or a folder; :mod:`tgo.robot.spheres.fit_cache`)."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"robot: URDF file not found: {path}")
        urdf = path.read_bytes()  # bytes: the parser honours the file's encoding declaration
        if fixed_joints:
            urdf = fix_joints(urdf, fixed_joints)
        if limits:
            urdf = set_joint_limits(urdf, limits)
        sphere_fit = None
        if isinstance(body_spheres, (str, Path)) and body_spheres != "auto":
            body_spheres = fit_request(body_spheres) or body_spheres
        if isinstance(body_spheres, Mapping) or (isinstance(body_spheres, str) and body_spheres == "auto"):
            options = {**dict(sphere_options or {}), **(dict(body_spheres) if isinstance(body_spheres, Mapping) else {})}
            cfg, cover = split_options(options)
            sphere_fit = fit_urdf(urdf, base_dir=path.parent, package_dirs=package_dirs, config=cfg, cache=sphere_cache, **cover)
            body = sphere_fit.body
        elif isinstance(body_spheres, (str, Path)):
            body = BodySpheres.load(body_spheres)
        elif body_spheres is None:
            body = BodySpheres((end_effector,), np.zeros((1, 3)), np.zeros(1))
        elif isinstance(body_spheres, BodySpheres):
            body = body_spheres
        else:
            body = BodySpheres.from_spec(body_spheres)
        robot = cls(urdf, end_effector, body, task_axes, ee_offset, name or path.stem)
        robot.sphere_fit = sphere_fit
        return robot

    @classmethod
    def builtin(cls, name: str, **options) -> "Robot":
        """A robot shipped with tgo or found offline: ``"planar3"`` (tgo/robots) or ``"panda"``
        (the Franka Panda of the ``example-robot-data`` package; ``options``: ``body_spheres``,
        ``finger_opening``, ``end_effector``, ``ee_offset``, ``sphere_options``, see
        :func:`tgo.robot.builtin.panda_arguments`). Robots of one's own come from :meth:`from_urdf`."""
        return cls(*builtin_arguments(name, **options))

    def __repr__(self) -> str:
        return f"Robot('{self.name}', dof={self.dof}, task_dim={self.task_dim}, body_spheres={self.num_body_spheres})"

    # ------------------------------------------------------------------ constants per device/dtype
    def layout(self, like: Tensor) -> KinematicLayout:
        """The robot's :class:`KinematicLayout` on ``like``'s device and dtype (built once, then kept)."""
        key = (like.device, like.dtype)
        if key not in self._cache:
            kw = dict(device=like.device)
            self._cache[key] = KinematicLayout(
                point_frame_idx=self._point_frame_idx.to(**kw),
                point_offsets=self._point_offsets.to(like),
                point_mask=self._point_mask.to(like),
                motion_frame_idx=self._motion_frame_idx.to(**kw),
                is_revolute=self._is_revolute.to(**kw),
                joint_ancestor=self._joint_ancestor.to(**kw),
                axes=self._axes.to(like),
                task_index=torch.tensor(self.task_axes, dtype=torch.long, device=like.device),
                task_axes=tuple(self.task_axes),
                lower=self.lower.to(like),
                upper=self.upper.to(like),
                radii=self.body_radii.to(like),
                skeleton_idx=self._skeleton_idx.to(**kw),
                readout=self._readout.to(like),
                motion_map=None if self._motion_map is None else self._motion_map.to(like),
            )
        return self._cache[key]

    @property
    def ee_offset(self) -> tuple[float, ...]:
        """The end-effector point in its link's frame (m), as the robot was built with it."""
        return tuple(self._point_offsets[0].tolist())

    @property
    def tree(self) -> KinematicTree:
        """The robot's kinematic tree (frames, joint origins and axes in float64)."""
        return self._tree

    @property
    def urdf(self) -> str:
        """The URDF text the robot plans with (mimic and fixed joints resolved, see
        :func:`tgo.robot.urdf.planning_urdf`)."""
        return self._urdf

    @property
    def compile_kinematics(self) -> bool:
        """Run the forward kinematics under ``torch.compile`` (off by default; the first call
        compiles, later calls with new shapes may recompile)."""
        return self._tree.compile

    @compile_kinematics.setter
    def compile_kinematics(self, value: bool) -> None:
        self._tree.compile = bool(value)

    def limits(self, like: Tensor) -> tuple[Tensor, Tensor]:
        """Joint limits (D,), (D,) on ``like``'s device and dtype."""
        c = self.layout(like)
        return c.lower, c.upper

    def reach(self) -> float:
        """An upper bound (m) of the distance from the root link's origin (the base) to any point
        of the robot: along the tree, the lengths of the joint origins' offsets, plus the travel
        of prismatic joints (their largest finite limit), plus the farthest body sphere's (or the
        end effector's) offset and radius on its link."""
        tree = self._tree
        travel = np.zeros(tree.num_frames)
        lo, hi = self.lower.numpy(), self.upper.numpy()
        for m, f in enumerate(tree.motion_frame_idx.tolist()):
            if not bool(tree.motion_revolute[m]):
                j = int(tree.motion_joint[m])
                ends = [abs(v) for v in (lo[j], hi[j]) if math.isfinite(v)]
                travel[f] = abs(float(tree.motion_scale[m])) * max(ends, default=0.0) + abs(float(tree.motion_offset[m]))
        out = np.zeros(tree.num_frames)
        steps = np.linalg.norm(tree.origins[:, :3, 3].numpy(), axis=1)
        for f in range(1, tree.num_frames):  # parents come before children
            out[f] = out[int(tree.parents[f])] + steps[f] + travel[f]
        frames = self._point_frame_idx.numpy()
        extent = np.linalg.norm(self._point_offsets.numpy(), axis=1) + np.concatenate([[0.0], self.body.radii])
        return float((out[frames] + extent).max())

    def check_limits(self) -> None:
        """ValueError naming the joints whose URDF gives no limits (``unlimited_joints``):
        planning keeps every joint within its limits, so it needs them."""
        if self.unlimited_joints:
            names = self.unlimited_joints
            raise ValueError(
                f"robot '{self.name}': joint{'s' if len(names) > 1 else ''} {', '.join(repr(n) for n in names)} "
                f"{'have' if len(names) > 1 else 'has'} no <limit lower=... upper=...> in the URDF and planning keeps "
                f"every joint within its limits: pass them with --joint-limit {names[0]}=LOWER,UPPER (rad or m; "
                "tgo.Robot.from_urdf(..., limits={joint: (lower, upper)})), freeze the joint with --fixed-joint "
                f"{names[0]}=VALUE, or add the limits to the URDF (type 'continuous' for an unlimited revolute joint)")

    def radii(self, like: Tensor) -> Tensor:
        """Body-sphere radii (U,) on ``like``'s device and dtype."""
        return self.layout(like).radii

    def check_configuration(self, q: Tensor, what: str = "q") -> None:
        if not isinstance(q, Tensor) or q.ndim < 1 or q.shape[-1] != self.dof:
            shape = tuple(q.shape) if isinstance(q, Tensor) else type(q).__name__
            raise ValueError(f"{what}: expected (..., {self.dof}) joint values for robot '{self.name}', got {shape}")
        if not torch.isfinite(q).all():
            raise ValueError(f"{what}: joint values must be finite, got NaN or inf")

    def within_limits(self, q: Tensor, tol: float = 0.0) -> Tensor:
        """(...,) bool: every joint of ``q`` (..., D) within limits (± tol)."""
        lo, hi = self.limits(q)
        return ((q >= lo - tol) & (q <= hi + tol)).all(-1)

    # ------------------------------------------------------------------ kinematics
    def kinematic_state(self, q: Tensor, validate: bool = True) -> KinematicState:
        """One FK pass for ``q`` (..., D): all points (end effector first, then body spheres).
        ``validate=False`` skips the shape/finiteness check (the optimizer's inner loop)."""
        if validate:
            self.check_configuration(q)
        c = self.layout(q)
        batch_shape = q.shape[:-1]
        qf = q.reshape(-1, self.dof)
        W = self._tree.forward_columns(qf)  # (F, 4, Bf, 3) pose columns of every frame
        Bf, K, D = qf.shape[0], c.point_frame_idx.shape[0], self._tree.num_motions
        out = (c.readout @ W.reshape(-1, Bf * 3)).reshape(-1, Bf, 3)  # one GEMM, (K + 2D, Bf, 3)
        pw, z, o = out[:K], out[K : K + D], out[K + D :]  # points, joint axes, joint origins
        pos = (pw if self.task_axes == (0, 1, 2) else pw[..., c.task_index]).transpose(0, 1)  # (Bf, K, P)
        return KinematicState(
            positions=pos.reshape(*batch_shape, *pos.shape[1:]),
            joint_axes=z,
            joint_origins=o,
            points_world=pw,
            layout=c,
            batch_shape=batch_shape,
        )

    def end_effector(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """End-effector positions (..., P) and Jacobians (..., P, D)."""
        st = self.kinematic_state(q)
        J = st.jacobians()
        return st.positions[..., 0, :], J[..., 0, :, :]

    def sphere_centers(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """Body-sphere positions (..., U, P) and Jacobians (..., U, P, D)."""
        st = self.kinematic_state(q)
        J = st.jacobians()
        return st.positions[..., 1:, :], J[..., 1:, :, :]

    def link_frames(self, q: Tensor) -> dict[str, Tensor]:
        """World transforms (..., 4, 4) of every link, for drawing."""
        self.check_configuration(q)
        T = self._tree.forward(q.reshape(-1, self.dof))
        return {n: T[self._tree.frame_to_idx[n]].reshape(*q.shape[:-1], 4, 4) for n in self.link_names}

    def skeleton(self, q: Tensor) -> Tensor:
        """Origins of the frames from the root to the end-effector link, then the end-effector
        point: (..., L, P), for drawing the arm as a polyline."""
        self.check_configuration(q)
        c = self.layout(q)
        _, t = self._tree.forward_rt(q.reshape(-1, self.dof))
        pts = t[c.skeleton_idx]  # (L, Bf, 3)
        ee = self.kinematic_state(q, validate=False).points_world[:1]  # (1, Bf, 3)
        pts = torch.cat([pts, ee], 0)[..., c.task_index].transpose(0, 1)
        return pts.reshape(*q.shape[:-1], *pts.shape[1:])
