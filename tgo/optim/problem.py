"""Rows of a batch of planning problems: the optimizer's per-problem data (:class:`Problem`)
and the selection of some problems' guides and weights, where a batch of 1 is shared by every
problem (scenes select their rows themselves, :meth:`tgo.Scene.take`).

Example::

    rows = torch.tensor([0, 0, 1, 1])           # two rows per problem of a batch of 2
    scene.take(rows), take_guide(guide, rows, 2), take_weights(weights, rows, 2)
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

from tgo.linalg.banded import BandedCholesky
from tgo.optim.planner_config import Weights

__all__ = ["Problem", "check_guide_batch", "check_guide_robot", "take_guide", "take_weights"]


@dataclasses.dataclass
class Problem:
    """The per-problem data of a batch: cost terms, the metric (band (B, 2, n) over the interior
    waypoints and its factor) and the weights (B, T)."""

    terms: list
    chol: BandedCholesky
    band: Tensor
    weights: Tensor

    def take(self, idx: Tensor) -> "Problem":
        """The problems ``idx``: distinct and ascending, so that all of them means all of them
        in order (use :meth:`rows` for indices that repeat)."""
        if idx.numel() == self.weights.shape[0]:
            return self
        return self.rows(idx)

    def rows(self, idx: Tensor) -> "Problem":
        """The problems ``idx`` in that order, repeats allowed."""
        band = self.band[idx] if self.band.shape[0] > 1 else self.band
        return Problem([t.take(idx) if t is not None else None for t in self.terms], self.chol.take(idx), band,
                       self.weights[idx])



def check_guide_batch(guide, B: int) -> None:
    """A guide distribution (or None) must hold 1 or ``B`` distributions."""
    if guide is not None and guide.mean_ee.shape[0] not in (1, B):
        raise ValueError(f"guide: expected a batch of 1 or {B} distributions, got {guide.mean_ee.shape[0]}")


def check_guide_robot(guide, robot) -> None:
    """A guide distribution (or None) must be one of ``robot``: the robot it was made for
    (:class:`tgo.demos.provenance.RobotSignature`, where it carries one) and its shapes (D joints,
    U body spheres, whose variances set the margins sphere by sphere). Host-side, once per plan."""
    if guide is None:
        return
    if getattr(guide, "robot", None) is not None:
        guide.robot.check(robot, "guide")
    D, U = guide.mean_q.shape[-1], guide.var_max_body.shape[-1]
    if (D, U) != (robot.dof, robot.num_body_spheres):
        raise ValueError(f"guide: expected a distribution of robot '{robot.name}' ({robot.dof} joints, "
                         f"{robot.num_body_spheres} body spheres), got one of {D} joints and {U} body spheres")


def take_guide(guide, problems: Tensor, B: int):
    """The guide's distributions for the rows ``problems`` of a batch of ``B`` (a batch-1 guide
    is shared)."""
    check_guide_batch(guide, B)
    if guide is None or guide.mean_ee.shape[0] == 1:
        return guide
    values = {f.name: getattr(guide, f.name) for f in dataclasses.fields(guide)}
    return type(guide)(**{k: v[problems] if isinstance(v, Tensor) else v for k, v in values.items()})


def take_weights(weights, problems: Tensor, B: int):
    """Per-problem weights (B, 4) for the rows ``problems``; shared weights stay as they are."""
    if weights is None or isinstance(weights, Weights):
        return weights  # the same for every problem
    w = torch.as_tensor(weights)
    if w.ndim == 2 and w.shape[0] == B and B > 1:
        return w[problems.to(w.device)]
    return w  # (4,) or (1, 4): broadcast; a wrong shape is reported by the planner
