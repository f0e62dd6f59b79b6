"""One-pass forward kinematics of a URDF tree with float64 constants.

:class:`KinematicTree` is a drop-in replacement for pytorch-kinematics'
``chain.forward_kinematics_tensor``: the same joint order
(``chain.get_joint_parameter_names()``), the same frames in the same order (``chain.idx_to_frame``,
i.e. the values of ``chain.frame_to_idx``), the same (F, Bf, 4, 4) world transforms. The
difference is precision: every constant (joint origins, axes) is parsed from the URDF text as a
Python float, so float64 FK is exact to rounding (pytorch-kinematics stores its constants in
float32 first: for the Panda ~3e-8 m in positions, ~9e-8 in rotation entries).

How it is computed (:meth:`KinematicTree.forward_columns`, which the others reshape):

* fixed joints are folded into constants: a frame's pose is its *anchor*'s (the nearest ancestor
  moved by a joint, or the root) times a constant product of fixed origins and link offsets;
* a pose [R | t] is kept as its 4 columns of 3 with the batch inside, ``(4, Bf, 3)``, so that
  "anchor pose times a constant" is one GEMM over the whole batch, and the joint motion
  (Rodrigues, R Rot(a, q) = R + sin q · R K + (1 - cos q) · R K², or a translation q · a) is two
  or three elementwise operations on contiguous rows;
* joint frames are composed level by level of the tree (one Python step per tree level, all
  frames of a level and the whole batch in one GEMM); frames behind fixed joints come last, one
  GEMM per anchor. No 4 x 4 products are formed; :meth:`~KinematicTree.forward` adds the
  ``[0, 0, 0, 1]`` rows at the end.

Example::

    import torch, tgo
    from tgo.robot.kinematic_tree import KinematicTree
    robot = tgo.Robot.builtin("panda")
    tree = KinematicTree.from_urdf(robot.urdf)
    q = torch.zeros(8, tree.dof, dtype=torch.float64)      # (Bf, D)
    T = tree.forward(q)                                    # (F, Bf, 4, 4)
    R, t = tree.forward_rt(q)                              # (F, Bf, 3, 3), (F, Bf, 3)
    T[tree.frame_to_idx["panda_hand_tcp"]]                 # (Bf, 4, 4)
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from torch import Tensor

from tgo.robot.joint_motions import mimic_leader, motion_matrix, skew
from tgo.robot.pk_chain import build_chain, chain_frames
from tgo.robot.urdf import parse_urdf_joints

__all__ = ["KinematicTree"]


# ---------------------------------------------------------------------- the tree
class KinematicTree:
    """Forward kinematics of a tree of frames with revolute/prismatic/fixed joints.

    Parameters
    ----------
    frame_names : (F,) frame (link) names, parents before children; frame 0 is the root.
    parents : (F,) parent frame index, -1 for the root (only frame 0).
    joint_names : (D,) movable joints, the order of the columns of ``q``.
    frame_joint : (F,) index into ``joint_names`` of the joint that moves each frame, -1 for fixed.
    origins : (F, 4, 4) float64 pose of each frame in its parent's frame at zero joint values
        (for the root: its pose in the world).
    axes : (D, 3) unit joint axes in the moved frame's coordinates.
    is_revolute : (D,) True for revolute joints, False for prismatic ones.
    mimic : frames moved by a ``<mimic>`` joint (their ``frame_joint`` is -1): tuples
        ``(frame, leader joint index, multiplier, offset, axis (3,), revolute)``; the frame moves
        by multiplier·q[leader] + offset about (along) its own axis, so the leader stays one DOF.
    compile : wrap the inner function in ``torch.compile(dynamic=True)`` (lazily, at first use).

    Use :meth:`from_urdf` to get the frame and joint orders of pytorch-kinematics. Besides
    :meth:`forward` (F, Bf, 4, 4) there are :meth:`forward_rt` (rotations and positions, no copy)
    and :meth:`forward_columns` (the internal (F, 4, Bf, 3) layout). The structure pytorch-kinematics
    keeps in private attributes is public here: ``dof_frame_idx`` (D,), ``ancestor_mask`` (D, F),
    ``is_revolute`` (D,), ``axes`` (D, 3) float64, ``parents`` (F,), ``frame_to_idx``.

    Every frame a joint moves is a *motion* m: the D joints' own frames first (m = j), then the
    mimic frames. ``motion_frame_idx`` (M,), ``motion_joint`` (M,), ``motion_scale`` (M,),
    ``motion_axes`` (M, 3), ``motion_revolute`` (M,) and ``motion_ancestor_mask`` (M, F) describe
    them; ``motion_map`` (M, D) holds the multipliers (the identity without mimic joints), so a
    Jacobian over the motions times ``motion_map`` is the Jacobian over the joints.
    """

    def __init__(
        self,
        frame_names: Sequence[str],
        parents: Sequence[int],
        joint_names: Sequence[str],
        frame_joint: Sequence[int],
        origins,
        axes,
        is_revolute: Sequence[bool],
        compile: bool = False,
        mimic: Sequence[tuple] = (),
    ):
        self.frame_names: list[str] = list(frame_names)
        self.joint_names: list[str] = list(joint_names)
        F, D = len(self.frame_names), len(self.joint_names)
        parents = [int(p) for p in parents]
        frame_joint = [int(j) for j in frame_joint]
        origins = np.asarray(origins, dtype=np.float64).reshape(F, 4, 4)
        axes = np.asarray(axes, dtype=np.float64).reshape(D, 3)
        is_revolute = [bool(r) for r in is_revolute]
        if F == 0 or len(parents) != F or len(frame_joint) != F or len(is_revolute) != D:
            raise ValueError(
                f"kinematics: expected F >= 1 frames with F parents and F frame joints and D joint types, got "
                f"{F}, {len(parents)}, {len(frame_joint)}, {len(is_revolute)} (D = {D})"
            )
        if parents[0] != -1 or any(not 0 <= p < i for i, p in enumerate(parents[1:], 1)):
            raise ValueError(f"kinematics: expected frame 0 as the only root and parents before children, got parents {parents}")
        moved = sorted(j for j in frame_joint if j >= 0)
        if moved != list(range(D)) or frame_joint[0] != -1:
            raise ValueError(f"kinematics: expected each of the {D} joints to move exactly one non-root frame, got {frame_joint}")
        if len(set(self.frame_names)) != F:
            raise ValueError("kinematics: frame names must be unique")
        # motions: the joints' own frames, then the mimic frames
        m_frame = [frame_joint.index(j) for j in range(D)]
        m_joint, m_scale, m_offset = list(range(D)), [1.0] * D, [0.0] * D
        m_axes, m_rev = [a for a in axes], list(is_revolute)
        for f, j, mult, off, ax, rev in mimic:
            f, j = int(f), int(j)
            if not 0 < f < F or frame_joint[f] >= 0 or f in m_frame or not 0 <= j < D:
                raise ValueError(f"kinematics: mimic frame {f} of joint {j}: expected a frame no other joint moves and a joint index < {D}")
            ax = np.asarray(ax, dtype=np.float64).reshape(3)
            m_frame.append(f), m_joint.append(j), m_scale.append(float(mult)), m_offset.append(float(off))
            m_axes.append(ax), m_rev.append(bool(rev))
        M = len(m_frame)
        fmotion = [-1] * F
        for m, f in enumerate(m_frame):
            fmotion[f] = m
        self.num_motions = M
        self.motion_frame_idx = torch.tensor(m_frame, dtype=torch.long)  # (M,)
        self.motion_joint = torch.tensor(m_joint, dtype=torch.long)  # (M,)
        self.motion_scale = torch.tensor(m_scale, dtype=torch.float64)  # (M,)
        self.motion_offset = torch.tensor(m_offset, dtype=torch.float64)  # (M,)
        self.motion_axes = torch.as_tensor(np.stack(m_axes) if M else np.zeros((0, 3)))  # (M, 3)
        self.motion_revolute = torch.tensor(m_rev, dtype=torch.bool)  # (M,)
        motion_map = torch.zeros(M, D, dtype=torch.float64)
        motion_map[torch.arange(M), self.motion_joint] = self.motion_scale
        self.motion_map = motion_map  # (M, D)
        self.has_mimic = M > D
        self.frame_to_idx: dict[str, int] = {n: i for i, n in enumerate(self.frame_names)}
        self.num_frames, self.dof = F, D
        self.parents = torch.tensor(parents, dtype=torch.long)  # (F,)
        self.frame_joint = torch.tensor(frame_joint, dtype=torch.long)  # (F,)
        self.origins = torch.as_tensor(origins.copy())  # (F, 4, 4) float64
        self.axes = torch.as_tensor(axes.copy())  # (D, 3) float64, in the moved frames
        self.is_revolute = torch.tensor(is_revolute, dtype=torch.bool)  # (D,)
        dof_frame = [0] * D
        for f, j in enumerate(frame_joint):
            if j >= 0:
                dof_frame[j] = f
        self.dof_frame_idx = torch.tensor(dof_frame, dtype=torch.long)  # (D,) frame moved by joint j
        ancestors = np.zeros((M, F), dtype=bool)  # [m, f]: motion m moves frame f
        for f in range(F):
            g = f
            while g >= 0:
                if fmotion[g] >= 0:
                    ancestors[fmotion[g], f] = True
                g = parents[g]
        self.motion_ancestor_mask = torch.as_tensor(ancestors)  # (M, F) bool
        joint_moves = np.zeros((D, F), dtype=bool)  # [j, f]: joint j moves frame f (itself or through a mimic)
        for m in range(M):
            joint_moves[m_joint[m]] |= ancestors[m]
        self.ancestor_mask = torch.as_tensor(joint_moves)  # (D, F) bool
        self.compile = bool(compile)
        self._compiled = None
        self._cache: dict = {}
        self._plan(parents, fmotion, origins, m_axes, m_rev, m_joint, m_scale, m_offset)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(cls, urdf: str, compile: bool = False, chain=None) -> "KinematicTree":
        """The tree of a URDF text, in pytorch-kinematics' joint and frame orders.

        The pytorch-kinematics chain (``chain``, or built from the text by
        :func:`tgo.robot.pk_chain.build_chain`) gives only the orders (``get_joint_parameter_names``,
        ``idx_to_frame``, ``parents_indices``); every number comes from a float64 parse of the
        text (:func:`tgo.robot.urdf.parse_urdf_joints`). A movable joint with a ``<mimic>`` tag is not a
        DOF: its frame follows the leader joint (multiplier·q + offset); pytorch-kinematics would
        treat it as an independent joint, so it is taken out of the joint order."""
        joints, link_origins = parse_urdf_joints(urdf)
        if chain is None:
            try:
                chain = build_chain(urdf)
            except ValueError as exc:
                raise ValueError(f"kinematics: {exc}") from exc
        names, parents = chain_frames(chain)
        F = len(names)
        mimics = {s.name: s.mimic for s in joints.values() if s.mimic is not None and s.kind != "fixed"}
        joint_names = [n for n in chain.get_joint_parameter_names() if n not in mimics]
        frame_joint, origins, mimic = [-1] * F, np.zeros((F, 4, 4)), []
        by_name = {s.name: s for s in joints.values()}
        for f, name in enumerate(names):
            link = link_origins.get(name, np.eye(4))
            if parents[f] < 0:
                origins[f] = link
                continue
            spec = joints.get(name)
            if spec is None or spec.parent != names[parents[f]]:
                raise ValueError(f"kinematics: frame '{name}': no joint from '{names[parents[f]]}' to it in the URDF")
            if spec.kind != "fixed":
                if spec.name in mimics:
                    leader, mult, off = mimic_leader(spec.name, by_name, mimics)
                    if leader is None:  # the leader is fixed: the follower is fixed at its offset
                        origins[f] = link @ spec.origin @ motion_matrix(spec, off)
                        continue
                    mimic.append((f, joint_names.index(leader), mult, off, spec.axis, spec.kind == "revolute"))
                else:
                    frame_joint[f] = joint_names.index(spec.name)
            origins[f] = link @ spec.origin
        axes = np.stack([by_name[n].axis for n in joint_names]) if joint_names else np.zeros((0, 3))
        is_revolute = [by_name[n].kind == "revolute" for n in joint_names]
        return cls(names, parents, joint_names, frame_joint, origins, axes, is_revolute, compile=compile, mimic=mimic)

    def _plan(self, parents, frame_joint, origins, axes, is_revolute, node_joint, scale, offset) -> None:
        """Precompute the evaluation order and the float64 constants (see the module docstring).

        Internally a pose [R | t] is stored as its 4 columns of 3: ``W[k, b, i]`` = (R|t)[i, k] of
        batch element b, so a product with a constant is one GEMM over all of the batch, and the
        joint motions are elementwise operations on contiguous rows."""
        F = self.num_frames
        # anchor[f]: nearest ancestor that is the root or moved by a joint; acc[f]: pose of f in
        # the anchor's frame at zero joint values (fixed origins and f's own origin).
        anchor, acc = [-1] * F, [np.eye(4)] * F
        for f in range(1, F):
            p = parents[f]
            node = p == 0 or frame_joint[p] >= 0
            anchor[f] = p if node else anchor[p]
            acc[f] = (np.eye(4) if node else acc[p]) @ origins[f]
        root = origins[0]
        acc = [root @ a if anchor[f] == 0 else a for f, a in enumerate(acc)]  # the root is folded in
        acc[0] = root
        level = [0] * F
        for f in range(1, F):
            if frame_joint[f] >= 0:
                level[f] = level[anchor[f]] + 1
        movable = sorted((f for f in range(F) if frame_joint[f] >= 0), key=lambda f: (level[f], f))
        # H (Dn, 4, 4, 4): blocks b of the child's columns from the anchor's, X_b = H_b W (W the
        # anchor's 4 columns): X_0 = W C, X_1 = (W C)[:, :3] K, X_2 = (W C)[:, :3] K² (rotation
        # columns), X_3 = (W C)[:, :3] a (position column); the child is
        # X_0 + sin q X_1 + (1 - cos q) X_2 + q X_3 (Rodrigues, or a translation along a).
        H = np.zeros((len(movable), 4, 4, 4))
        for k, f in enumerate(movable):
            C, j = acc[f], frame_joint[f]
            H[k, 0] = C.T
            if is_revolute[j]:
                K = skew(axes[j])
                H[k, 1, :3] = (C[:, :3] @ K).T
                H[k, 2, :3] = (C[:, :3] @ K @ K).T
            else:
                H[k, 3, 3] = C[:, :3] @ axes[j]
        # Levels: contiguous runs of ``movable``. mode: "root" (children of the root: X is a
        # constant), "one" (the previous level is one frame), "same" (one child per frame of the
        # previous level, in order), "gather" (parents indexed in the previous level).
        self._levels: list[tuple] = []
        H_levels = []
        start, prev = 0, []
        for lv in range(1, max([level[f] for f in movable], default=0) + 1):
            members = [f for f in movable if level[f] == lv]
            par = [prev.index(anchor[f]) for f in members] if lv > 1 else []
            if lv == 1:
                mode = "root"
            elif len(prev) == 1:
                mode = "one"
            elif par == list(range(len(prev))):
                mode = "same"
            else:
                mode = "gather"
            rev = any(is_revolute[frame_joint[f]] for f in members)
            pris = not all(is_revolute[frame_joint[f]] for f in members)
            blocks = [0] + ([1, 2] if rev else []) + ([3] if pris else [])
            H_levels.append(H[start : start + len(members)][:, blocks])  # (n, nb, 4, 4)
            self._levels.append((start, start + len(members), mode, par, tuple(blocks), members))
            start, prev = start + len(members), members
        # Frames fixed to a joint frame: one GEMM per anchor, Y = P W with P (4m, 4).
        self._fixed_groups: list[tuple[int, list[int]]] = []
        for a in movable:
            group = [f for f in range(1, F) if frame_joint[f] < 0 and anchor[f] == a]
            if group:
                self._fixed_groups.append((int(a), [int(f) for f in group]))  # plain ints: constants under torch.compile
        self._const_frames = [0] + [f for f in range(1, F) if frame_joint[f] < 0 and anchor[f] == 0]
        self._node_joint = [node_joint[frame_joint[f]] for f in movable]
        node_scale = [scale[frame_joint[f]] for f in movable]
        node_offset = [offset[frame_joint[f]] for f in movable]
        # mimic frames: angle = multiplier·q[leader] + offset (None: every frame is its joint's own)
        self._node_affine = None if all(a == 1.0 and b == 0.0 for a, b in zip(node_scale, node_offset)) else (node_scale, node_offset)
        self._const64 = dict(
            const=torch.as_tensor(np.stack([acc[f][:3].T for f in self._const_frames])),  # (Nc, 4, 3)
            **{f"H{lv}": torch.as_tensor(h) for lv, h in enumerate(H_levels)},  # (n, nb, 4, 4)
            **{f"P{a}": torch.as_tensor(np.concatenate([acc[f].T for f in g])) for a, g in self._fixed_groups},  # (4m, 4)
        )

    def __repr__(self) -> str:
        return f"KinematicTree(frames={self.num_frames}, dof={self.dof}, levels={len(self._levels)})"

    # ------------------------------------------------------------------ constants per device/dtype
    def to(self, dtype: torch.dtype | None = None, device: torch.device | str | None = None) -> "KinematicTree":
        """Prepare (cache) the constants for ``dtype`` (default float64) and ``device`` (default
        CPU); returns self. :meth:`forward` does this itself for its input's dtype and device."""
        self._device_constants(torch.empty(0, dtype=dtype or torch.float64, device=device or "cpu"))
        return self

    def _device_constants(self, like: Tensor) -> dict:
        key = (like.device, like.dtype)
        if key not in self._cache:
            kw = dict(device=like.device)
            c = {k: v.to(dtype=like.dtype, **kw) for k, v in self._const64.items()}
            c["node_joint"] = torch.tensor(self._node_joint, dtype=torch.long, **kw)
            if self._node_affine is not None:
                c["node_scale"], c["node_offset"] = (torch.tensor(v, dtype=like.dtype, **kw)[:, None] for v in self._node_affine)
            c["parents"] = [torch.tensor(lv[3], dtype=torch.long, **kw) for lv in self._levels]
            self._cache[key] = c
        return self._cache[key]

    # ------------------------------------------------------------------ forward kinematics
    def _check(self, q: Tensor) -> None:
        if not isinstance(q, Tensor) or q.ndim != 2 or q.shape[-1] != self.dof or not q.is_floating_point():
            shape = tuple(q.shape) if isinstance(q, Tensor) else type(q).__name__
            raise ValueError(f"kinematics: expected floating-point joint values (Bf, {self.dof}), got {shape}")

    def forward_columns(self, q: Tensor) -> Tensor:
        """World poses of every frame in the internal layout (F, 4, Bf, 3): ``[f, k, b, i]`` is
        entry (i, k) of frame f's [R | t] for batch element b (k = 3: the position), for ``q``
        (Bf, D). ``[:, 3]`` are the frame origins (F, Bf, 3)."""
        self._check(q)
        c = self._device_constants(q)
        if not self.compile:
            return self._forward_impl(q, c)
        if self._compiled is None:
            self._compiled = torch.compile(self._forward_impl, dynamic=True)
        return self._compiled(q, c)

    def forward_rt(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """World rotations (F, Bf, 3, 3) and positions (F, Bf, 3) of every frame for ``q`` (Bf, D).

        Both are views of :meth:`forward_columns` (no copy): the positions are contiguous, the
        rotations are strided (``R.contiguous()`` where a caller needs that)."""
        W = self.forward_columns(q)  # (F, 4, Bf, 3)
        return W[:, :3].permute(0, 2, 3, 1), W[:, 3]

    def forward(self, q: Tensor) -> Tensor:
        """World transforms (F, Bf, 4, 4) of every frame for ``q`` (Bf, D), in ``q``'s dtype and
        device; interchangeable with pytorch-kinematics' ``chain.forward_kinematics_tensor(q)``."""
        W = self.forward_columns(q)  # (F, 4, Bf, 3)
        F, _, Bf, _ = W.shape
        bottom = W.new_zeros(4)
        bottom[3] = 1.0
        return torch.cat([W.permute(0, 2, 3, 1).contiguous(), bottom.expand(F, Bf, 1, 4)], -2)  # (F, Bf, 4, 4)

    __call__ = forward

    def _forward_impl(self, q: Tensor, c: dict) -> Tensor:
        """(F, 4, Bf, 3) column poses for ``q`` (Bf, D) (see :meth:`_plan`)."""
        Bf = q.shape[0]
        frames: list = [None] * self.num_frames
        for f, Wc in zip(self._const_frames, c["const"].unbind(0)):
            frames[f] = Wc[:, None].expand(4, Bf, 3)
        if self._levels:
            # joint values repeated for the 3 rows of a column, (Dn, 1, Bf·3)
            qn = q.t().index_select(0, c["node_joint"])  # (Dn, Bf)
            if "node_scale" in c:
                qn = torch.addcmul(c["node_offset"], c["node_scale"], qn)
            q3 = qn[:, None, :, None].expand(-1, 1, Bf, 3).reshape(-1, 1, Bf * 3)
            coef = {1: torch.sin(q3), 2: 1 - torch.cos(q3), 3: q3}
            prev = None
            for lv, ((a, b, mode, _, blocks, members), par) in enumerate(zip(self._levels, c["parents"])):
                n, H = b - a, c[f"H{lv}"]  # (n, nb, 4, 4)
                nb = len(blocks)
                if mode == "root":  # the anchor is the world: X = H's first 3 columns
                    X = H[..., :3][..., None, :].expand(n, nb, 4, Bf, 3).reshape(n, nb, 4, Bf * 3)
                elif mode == "one":
                    X = (H.reshape(n * nb * 4, 4) @ prev.reshape(4, -1)).reshape(n, nb, 4, Bf * 3)
                else:
                    Wp = prev if mode == "same" else prev.index_select(0, par)
                    X = torch.bmm(H.reshape(n, nb * 4, 4), Wp.reshape(n, 4, -1)).reshape(n, nb, 4, Bf * 3)
                W = X[:, 0]  # (n, 4, Bf·3)
                for i, blk in enumerate(blocks[1:], 1):
                    W = torch.addcmul(W, coef[blk][a:b], X[:, i])
                prev = W.reshape(n, 4, Bf, 3)
                for i, f in enumerate(members):
                    frames[f] = prev[i]
            for a, group in self._fixed_groups:
                Y = c[f"P{a}"] @ frames[a].reshape(4, -1)  # (4m, Bf·3)
                for i, f in enumerate(group):
                    frames[f] = Y[4 * i : 4 * i + 4].reshape(4, Bf, 3)
        return torch.stack(frames)  # (F, 4, Bf, 3)
