import pytest
import torch

from tgo.core.trajectory import straight_line, upsample, upsample_transpose
from common import generator


@pytest.mark.parametrize("S", [1, 2, 5])
def test_upsample_keeps_waypoints_and_is_linear(S):
    x = torch.randn(2, 6, 3, generator=generator(), dtype=torch.float64)
    f = upsample(x, S)
    assert f.shape == (2, 5 * S + 1, 3)
    assert torch.equal(f[:, ::S], x)
    if S > 1:  # midpoint of the first segment
        assert torch.allclose(f[:, 1], x[:, 0] + (x[:, 1] - x[:, 0]) / S)


@pytest.mark.parametrize("S", [1, 3, 4])
def test_upsample_transpose_is_the_adjoint(S):
    gen = generator(S)
    x = torch.randn(3, 7, 2, 2, generator=gen, dtype=torch.float64)
    y = torch.randn(3, 6 * S + 1, 2, 2, generator=gen, dtype=torch.float64)
    lhs = (upsample(x, S) * y).sum()
    rhs = (x * upsample_transpose(y, S)).sum()
    assert torch.allclose(lhs, rhs, rtol=1e-12)


def test_straight_line():
    a, b = torch.zeros(2, 3), torch.ones(2, 3)
    t = straight_line(a, b, 11)
    assert t.shape == (2, 11, 3)
    assert torch.allclose(t[:, 5], torch.full((2, 3), 0.5))


def test_straight_line_of_one_configuration_pair():
    a = torch.tensor([0.0, 1.0, -1.0], dtype=torch.float64)
    b = torch.tensor([1.0, 1.0, 1.0], dtype=torch.float64)
    t = straight_line(a, b, 5)
    assert t.shape == (1, 5, 3) and t.dtype == torch.float64
    assert torch.equal(t[0, 0], a) and torch.equal(t[0, -1], b)
    assert torch.allclose(t[0, 2], 0.5 * (a + b))
    assert torch.allclose(torch.diff(t[0], dim=0), ((b - a) / 4).expand(4, 3))
    with pytest.raises(ValueError, match="same shape|one shape"):
        straight_line(a, b[:2], 5)
