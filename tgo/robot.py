"""Robot models: a URDF through pytorch-kinematics, an end effector, and body spheres.

One forward-kinematics pass gives every link frame; end-effector and body-point positions,
their Jacobians and the vector-Jacobian products that cost gradients need all come from
those frames, for joint configurations of any leading batch shape.

Example::

    import torch, tgo
    robot = tgo.Robot.builtin("planar3")
    q = torch.zeros(4, 50, robot.dof, dtype=torch.float64)   # (B, N, D)
    x, J = robot.end_effector(q)                             # (B, N, P), (B, N, P, D)
    xb, Jb = robot.body_points(q)                            # (B, N, U, P), (B, N, U, P, D)
"""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import yaml
from torch import Tensor

import pytorch_kinematics as pk
from pytorch_kinematics.urdf_parser_py.xml_reflection import core as _urdf_core

__all__ = ["Robot", "BodySpheres", "KinematicState"]

# pytorch-kinematics' URDF parser prints a warning for every tag it does not know.
_urdf_core.on_error = lambda message: None

BUILTIN_ROBOTS = ("planar3",)


@dataclasses.dataclass(frozen=True)
class BodySpheres:
    """Spheres fixed in link frames: ``links[u]``, ``offsets[u]`` (3,) in metres, ``radii[u]``."""

    links: tuple[str, ...]
    offsets: np.ndarray  # (U, 3)
    radii: np.ndarray  # (U,)

    def __post_init__(self):
        offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        radii = np.asarray(self.radii, dtype=np.float64).reshape(-1)
        if not (len(self.links) == offsets.shape[0] == radii.shape[0]):
            raise ValueError(
                f"body points: expected equal counts of links, offsets and radii, got "
                f"{len(self.links)}, {offsets.shape[0]}, {radii.shape[0]}"
            )
        if not np.all(np.isfinite(offsets)) or not np.all(np.isfinite(radii)):
            raise ValueError("body points: offsets and radii must be finite")
        if np.any(radii < 0):
            bad = int(np.flatnonzero(radii < 0)[0])
            raise ValueError(f"body points: expected radii >= 0, got radius {radii[bad]} for point {bad} on '{self.links[bad]}'")
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "radii", radii)

    @classmethod
    def from_spec(cls, spec: Sequence[dict]) -> "BodySpheres":
        """Build from a list of entries, each either a single sphere
        ``{link, offset: [x, y, z], radius}`` or a segment ``{link, start, end, count, radius}``
        that places ``count`` spheres evenly on (start, end]."""
        links, offsets, radii = [], [], []
        for i, entry in enumerate(spec):
            if "link" not in entry or "radius" not in entry:
                raise ValueError(f"body points entry {i}: expected keys 'link' and 'radius', got {sorted(entry)}")
            if "offset" in entry:
                pts = np.asarray(entry["offset"], dtype=np.float64).reshape(1, 3)
            elif {"start", "end", "count"} <= set(entry):
                start = np.asarray(entry["start"], dtype=np.float64)
                end = np.asarray(entry["end"], dtype=np.float64)
                count = int(entry["count"])
                if count < 1:
                    raise ValueError(f"body points entry {i}: expected count >= 1, got {count}")
                frac = np.arange(1, count + 1, dtype=np.float64)[:, None] / count
                pts = start + frac * (end - start)
            else:
                raise ValueError(f"body points entry {i}: expected 'offset' or 'start'/'end'/'count', got {sorted(entry)}")
            links += [str(entry["link"])] * len(pts)
            offsets.append(pts)
            radii += [float(entry["radius"])] * len(pts)
        return cls(tuple(links), np.concatenate(offsets, 0), np.asarray(radii))


@dataclasses.dataclass
class KinematicState:
    """Link frames from one FK pass and the points derived from them.

    Points are ordered ``[end effector, body point 0, ..., body point U-1]`` (K = U + 1)
    and already reduced to the robot's P task axes.
    """

    positions: Tensor  # (..., K, P)
    joint_axes: Tensor  # (D, Bf, 3) world joint axes
    joint_origins: Tensor  # (D, Bf, 3) world joint origins
    points_world: Tensor  # (K, Bf, 3) world point positions
    robot: "Robot"
    batch_shape: torch.Size

    def jacobians(self) -> Tensor:
        """Positional Jacobians of every point, (..., K, P, D)."""
        r = self.robot._consts(self.points_world)
        z, o, p = self.joint_axes, self.joint_origins, self.points_world
        lever = p[:, None] - o[None]  # (K, D, Bf, 3)
        rev = torch.linalg.cross(z[None].expand_as(lever), lever, dim=-1)
        cols = torch.where(r["is_revolute"][None, :, None, None], rev, z[None].expand_as(lever))
        cols = cols * r["point_mask"][:, :, None, None]  # (K, D, Bf, 3)
        cols = cols[..., r["task_axes"]]  # (K, D, Bf, P)
        J = cols.permute(2, 0, 3, 1)  # (Bf, K, P, D)
        return J.reshape(*self.batch_shape, *J.shape[1:])

    def vjp(self, point_grads: Tensor) -> Tensor:
        """Σ_k J_kᵀ g_k for task-space gradients ``point_grads`` (..., K, P) -> (..., D),
        without forming the Jacobians."""
        r = self.robot._consts(self.points_world)
        Bf = self.points_world.shape[1]
        g = point_grads.reshape(Bf, -1, point_grads.shape[-1])  # (Bf, K, P)
        g3 = g.new_zeros(Bf, g.shape[1], 3)
        g3[..., r["task_axes"]] = g
        g3 = g3.transpose(0, 1)  # (K, Bf, 3)
        mask = r["point_mask"].transpose(0, 1)  # (D, K)
        p = self.points_world
        sum_g = torch.einsum("dk,kbi->dbi", mask, g3)  # (D, Bf, 3)
        sum_pxg = torch.einsum("dk,kbi->dbi", mask, torch.linalg.cross(p, g3, dim=-1))
        rev = (self.joint_axes * (sum_pxg - torch.linalg.cross(self.joint_origins, sum_g, dim=-1))).sum(-1)
        pris = (self.joint_axes * sum_g).sum(-1)
        out = torch.where(r["is_revolute"][:, None], rev, pris).transpose(0, 1)  # (Bf, D)
        return out.reshape(*self.batch_shape, -1)


class Robot:
    """A kinematic chain from a URDF with an end effector and body spheres.

    Use :meth:`builtin` or :meth:`from_urdf`. Joint values follow
    ``joint_names`` (the URDF's movable joints in pytorch-kinematics order).
    Positions live in ``task_dim`` = P coordinates (``task_axes`` of the world frame):
    2 for the planar arm, 3 for spatial arms.
    """

    def __init__(
        self,
        urdf: str,
        end_effector: str,
        body: BodySpheres,
        task_axes: Sequence[int] = (0, 1, 2),
        ee_offset: Sequence[float] = (0.0, 0.0, 0.0),
        name: str = "robot",
    ):
        self.name = name
        self._urdf = urdf
        try:
            chain = pk.build_chain_from_urdf(urdf)
        except Exception as exc:  # the parser raises many kinds of errors
            raise ValueError(f"robot '{name}': could not parse URDF: {exc}") from exc
        self._chain64 = chain
        self.joint_names: list[str] = list(chain.get_joint_parameter_names())
        self.link_names: list[str] = list(chain.get_frame_names(exclude_fixed=False))
        self.dof = len(self.joint_names)
        if self.dof == 0:
            raise ValueError(f"robot '{name}': expected at least one movable joint, the URDF has none")
        for link in (end_effector, *body.links):
            if link not in chain.frame_to_idx:
                raise ValueError(f"robot '{name}': unknown link '{link}', expected one of {self.link_names}")
        task_axes = tuple(int(a) for a in task_axes)
        if not task_axes or any(a not in (0, 1, 2) for a in task_axes) or len(set(task_axes)) != len(task_axes):
            raise ValueError(f"robot '{name}': expected task_axes as distinct values in (0, 1, 2), got {task_axes}")
        self.task_axes = task_axes
        self.task_dim = len(task_axes)
        self.end_effector_link = end_effector
        self.body = body
        self.num_body_points = len(body.links)
        low, high = chain.get_joint_limits()
        self.lower = torch.tensor(low, dtype=torch.float64)
        self.upper = torch.tensor(high, dtype=torch.float64)
        self.body_radii = torch.as_tensor(body.radii, dtype=torch.float64)

        point_links = [end_effector, *body.links]
        self._point_frame_idx = torch.tensor([chain.frame_to_idx[l] for l in point_links], dtype=torch.long)
        offsets = np.concatenate([np.asarray(ee_offset, dtype=np.float64).reshape(1, 3), body.offsets], 0)
        self._point_offsets = torch.as_tensor(offsets)  # (K, 3)
        ancestors = chain._dof_ancestor_mask.to(torch.float64)  # (D, F)
        self._point_mask = ancestors[:, self._point_frame_idx].T.contiguous()  # (K, D)
        self._dof_frame_idx = chain._dof_frame_indices.clone()
        self._is_revolute = chain._dof_is_revolute.clone()
        self._axes = chain.axes.to(torch.float64)
        self._cache: dict = {}
        ee_idx = chain.frame_to_idx[end_effector]
        self._skeleton_idx = torch.as_tensor(chain.parents_indices[ee_idx], dtype=torch.long).reshape(-1)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        end_effector: str,
        body_points: Sequence[dict] | BodySpheres | str | Path | None = None,
        task_axes: Sequence[int] = (0, 1, 2),
        ee_offset: Sequence[float] = (0.0, 0.0, 0.0),
        name: str | None = None,
    ) -> "Robot":
        """Load a URDF file. ``body_points`` is a :class:`BodySpheres`, a list of entries for
        :meth:`BodySpheres.from_spec`, or a YAML file holding such a list (or a dict with key
        ``body_points``). Without body points the end effector alone is checked for collision."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"robot: URDF file not found: {path}")
        if isinstance(body_points, (str, Path)):
            spec = yaml.safe_load(Path(body_points).read_text())
            body_points = spec["body_points"] if isinstance(spec, dict) else spec
        if body_points is None:
            body = BodySpheres((end_effector,), np.zeros((1, 3)), np.zeros(1))
        elif isinstance(body_points, BodySpheres):
            body = body_points
        else:
            body = BodySpheres.from_spec(body_points)
        return cls(path.read_text(), end_effector, body, task_axes, ee_offset, name or path.stem)

    @classmethod
    def builtin(cls, name: str) -> "Robot":
        """A robot shipped with tgo: ``"planar3"``."""
        if name not in BUILTIN_ROBOTS:
            raise ValueError(f"robot: unknown built-in robot '{name}', expected one of {list(BUILTIN_ROBOTS)}")
        root = resources.files("tgo") / "robots"
        spec = yaml.safe_load((root / f"{name}.yaml").read_text())
        body = BodySpheres.from_spec(spec["body_points"])
        return cls(
            (root / spec["urdf"]).read_text(),
            spec["end_effector"],
            body,
            spec.get("task_axes", (0, 1, 2)),
            spec.get("ee_offset", (0.0, 0.0, 0.0)),
            spec.get("name", name),
        )

    def __repr__(self) -> str:
        return f"Robot('{self.name}', dof={self.dof}, task_dim={self.task_dim}, body_points={self.num_body_points})"

    # ------------------------------------------------------------------ constants per device/dtype
    def _consts(self, like: Tensor) -> dict:
        key = (like.device, like.dtype)
        if key not in self._cache:
            chain = pk.build_chain_from_urdf(self._urdf).to(dtype=like.dtype, device=like.device)
            kw = dict(device=like.device)
            self._cache[key] = dict(
                chain=chain,
                point_frame_idx=self._point_frame_idx.to(**kw),
                point_offsets=self._point_offsets.to(like),
                point_mask=self._point_mask.to(like),
                dof_frame_idx=self._dof_frame_idx.to(**kw),
                is_revolute=self._is_revolute.to(**kw),
                axes=self._axes.to(like),
                task_axes=torch.tensor(self.task_axes, dtype=torch.long, device=like.device),
                lower=self.lower.to(like),
                upper=self.upper.to(like),
                radii=self.body_radii.to(like),
                skeleton_idx=self._skeleton_idx.to(**kw),
            )
        return self._cache[key]

    def limits(self, like: Tensor) -> tuple[Tensor, Tensor]:
        """Joint limits (D,), (D,) on ``like``'s device and dtype."""
        c = self._consts(like)
        return c["lower"], c["upper"]

    def radii(self, like: Tensor) -> Tensor:
        """Body-sphere radii (U,) on ``like``'s device and dtype."""
        return self._consts(like)["radii"]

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
    def kinematics(self, q: Tensor, validate: bool = True) -> KinematicState:
        """One FK pass for ``q`` (..., D): all points (end effector first, then body points).
        ``validate=False`` skips the shape/finiteness check (the optimizer's inner loop)."""
        if validate:
            self.check_configuration(q)
        c = self._consts(q)
        batch_shape = q.shape[:-1]
        qf = q.reshape(-1, self.dof)
        T = c["chain"].forward_kinematics_tensor(qf, analytical_grad=False)  # (F, Bf, 4, 4)
        Tp = T[c["point_frame_idx"]]  # (K, Bf, 4, 4)
        pw = (Tp[..., :3, :3] @ c["point_offsets"][:, None, :, None]).squeeze(-1) + Tp[..., :3, 3]  # (K, Bf, 3)
        Td = T[c["dof_frame_idx"]]  # (D, Bf, 4, 4)
        z = (Td[..., :3, :3] @ c["axes"][:, None, :, None]).squeeze(-1)  # (D, Bf, 3)
        o = Td[..., :3, 3]
        pos = pw[..., c["task_axes"]].transpose(0, 1)  # (Bf, K, P)
        return KinematicState(
            positions=pos.reshape(*batch_shape, *pos.shape[1:]),
            joint_axes=z,
            joint_origins=o,
            points_world=pw,
            robot=self,
            batch_shape=batch_shape,
        )

    def end_effector(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """End-effector positions (..., P) and Jacobians (..., P, D)."""
        st = self.kinematics(q)
        J = st.jacobians()
        return st.positions[..., 0, :], J[..., 0, :, :]

    def body_points(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """Body-point positions (..., U, P) and Jacobians (..., U, P, D)."""
        st = self.kinematics(q)
        J = st.jacobians()
        return st.positions[..., 1:, :], J[..., 1:, :, :]

    def link_frames(self, q: Tensor) -> dict[str, Tensor]:
        """World transforms (..., 4, 4) of every link, for drawing."""
        self.check_configuration(q)
        c = self._consts(q)
        T = c["chain"].forward_kinematics_tensor(q.reshape(-1, self.dof), analytical_grad=False)
        return {n: T[c["chain"].frame_to_idx[n]].reshape(*q.shape[:-1], 4, 4) for n in self.link_names}

    def skeleton(self, q: Tensor) -> Tensor:
        """Origins of the frames from the root to the end-effector link, then the end-effector
        point: (..., L, P), for drawing the arm as a polyline."""
        self.check_configuration(q)
        c = self._consts(q)
        T = c["chain"].forward_kinematics_tensor(q.reshape(-1, self.dof), analytical_grad=False)
        pts = T[c["skeleton_idx"], :, :3, 3]  # (L, Bf, 3)
        ee = self.kinematics(q, validate=False).points_world[:1]  # (1, Bf, 3)
        pts = torch.cat([pts, ee], 0)[..., c["task_axes"]].transpose(0, 1)
        return pts.reshape(*q.shape[:-1], *pts.shape[1:])
