"""The flow-matching path and the Euler integrator (morphik.learn.flow), against closed forms."""
import pytest
import torch

from morphik.learn.flow import euler, sample_path


def test_path_interpolates_and_its_velocity_is_the_difference():
    """x_t = (1 - t) x_0 + t x_1, dx_t = x_1 - x_0; t = 0 and t = 1 give the end points exactly."""
    g = torch.Generator().manual_seed(0)
    x_0, x_1 = torch.randn(3, 4, 9, generator=g), torch.randn(3, 4, 9, generator=g)
    t = torch.rand(3, 4, generator=g)
    t[0, 0], t[0, 1] = 0.0, 1.0
    p = sample_path(x_0, x_1, t)
    assert torch.allclose(p.x_t, x_0 + t[..., None] * (x_1 - x_0), atol=1e-6)
    assert torch.equal(p.dx_t, x_1 - x_0)
    assert torch.equal(p.x_t[0, 0], x_0[0, 0]) and torch.equal(p.x_t[0, 1], x_1[0, 1])


def test_path_checks_shapes():
    """Mismatched x_0 / x_1 / t shapes are a ValueError naming them."""
    with pytest.raises(ValueError, match="must match"):
        sample_path(torch.zeros(2, 3, 9), torch.zeros(2, 3, 8), torch.zeros(2, 3))
    with pytest.raises(ValueError, match="t"):
        sample_path(torch.zeros(2, 3, 9), torch.zeros(2, 3, 9), torch.zeros(2, 4))


def test_euler_is_exact_for_a_constant_field():
    """A constant field v moves x_0 to x_0 + v for any step count."""
    x_0 = torch.randn(2, 5, 9, dtype=torch.float64)
    for steps in (1, 3, 10):
        assert torch.allclose(euler(lambda x, t: torch.full_like(x, 0.3), x_0, steps), x_0 + 0.3, atol=1e-12)


def test_euler_on_a_time_dependent_field():
    """v = 2t integrates to 1 exactly, Euler with n steps gives 1 - 1/n (left Riemann sum); t has shape (B, S)."""
    x_0 = torch.zeros(2, 3, 4, dtype=torch.float64)
    seen = []

    def field(x, t):
        seen.append(t.shape)
        return 2 * t[..., None].expand_as(x)

    for n in (1, 4, 50):
        assert torch.allclose(euler(field, x_0, n), torch.full_like(x_0, 1 - 1 / n), atol=1e-12)
    assert set(seen) == {torch.Size([2, 3])}
    assert torch.equal(euler(field, x_0, 0), x_0)
