"""Batched damped-least-squares IK (:mod:`tgo.robot.ik`), checked against planar3's closed-form kinematics."""

import math

import pytest
import torch

import tgo
from tgo.robot.ik import inverse_kinematics

from common import generator

ROBOT = tgo.Robot.builtin("planar3")
LENGTHS = (0.5, 0.5, 0.4)  # planar3.urdf
REST = torch.tensor([-0.3, 1.2, 1.0], dtype=torch.float64)


def closed_form_fk(q: torch.Tensor) -> torch.Tensor:
    """End effector of planar3 (..., 2): Σ_i l_i (cos, sin)(q_1 + ... + q_i)."""
    a = q.cumsum(-1)
    return torch.stack([(torch.tensor(LENGTHS, dtype=q.dtype) * a.cos()).sum(-1),
                        (torch.tensor(LENGTHS, dtype=q.dtype) * a.sin()).sum(-1)], -1)


def targets(B: int = 3, T: int = 40) -> torch.Tensor:
    """B semicircles (B, T, 2) inside the reach, a different centre and radius each."""
    s = torch.linspace(0, 1, T, dtype=torch.float64)
    c = 0.5 + 0.4 * torch.rand(B, 1, 2, generator=generator(), dtype=torch.float64)
    r = 0.1 + 0.1 * torch.rand(B, 1, 1, generator=generator(1), dtype=torch.float64)
    return c + r * torch.stack([torch.cos(math.pi * s), torch.sin(math.pi * s)], -1)


def test_reaches_the_targets_by_the_closed_form_kinematics():
    x = targets()
    sol = inverse_kinematics(ROBOT, x, REST, tolerance=1e-9)
    assert sol.q.shape == (3, 40, 3) and bool(sol.converged.all())
    assert float((closed_form_fk(sol.q) - x).norm(dim=-1).max()) < 1e-9
    assert bool(ROBOT.within_limits(sol.q).all())
    # starting every target from the rest posture gives a continuous joint path along a smooth one
    assert float((sol.q[:, 1:] - sol.q[:, :-1]).abs().max()) < 0.1


def test_batch_equals_one_target_at_a_time():
    x = targets(2, 6)
    kw = dict(iterations=60, tolerance=1e-300)  # no early stop: every solve takes the same steps
    batch = inverse_kinematics(ROBOT, x, REST, **kw).q
    for b in range(2):
        for t in range(6):
            one = inverse_kinematics(ROBOT, x[b, t], REST, **kw).q
            torch.testing.assert_close(one, batch[b, t], rtol=0, atol=1e-12)


def test_float32_is_close_to_float64_and_keeps_its_dtype():
    x = targets(1, 10)
    q64 = inverse_kinematics(ROBOT, x, REST).q
    sol = inverse_kinematics(ROBOT, x.float(), REST, tolerance=1e-5)
    assert sol.q.dtype == torch.float32
    assert float((closed_form_fk(sol.q.double()) - x).norm(dim=-1).max()) < 1e-5
    torch.testing.assert_close(sol.q.double(), q64, rtol=0, atol=1e-3)


def test_unreachable_target_is_reported_not_converged():
    x = torch.tensor([[2.0, 0.0], [0.6, 0.6]], dtype=torch.float64)
    start = float((closed_form_fk(REST) - x[0]).norm())
    sol = inverse_kinematics(ROBOT, x, REST, iterations=200)
    assert sol.converged.tolist() == [False, True]
    # beyond the reach: the error stays above the distance past it, but the arm moved toward it
    assert 2.0 - sum(LENGTHS) <= float(sol.error[0]) < 0.6 * start


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match=r"expected targets \(..., 2\) for robot 'planar3'"):
        inverse_kinematics(ROBOT, torch.zeros(4, 3, dtype=torch.float64), REST)
    with pytest.raises(ValueError, match="expected damping > 0"):
        inverse_kinematics(ROBOT, torch.zeros(4, 2, dtype=torch.float64), REST, damping=0.0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_follows_the_inputs_and_matches_the_cpu():
    x = targets(2, 10)
    cpu = inverse_kinematics(ROBOT, x, REST)
    gpu = inverse_kinematics(ROBOT, x.cuda(), REST)
    assert gpu.q.device.type == "cuda" and bool(gpu.converged.all())
    torch.testing.assert_close(gpu.q.cpu(), cpu.q, rtol=0, atol=1e-6)
