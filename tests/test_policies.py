"""Policies (RBF network of eq. 6, MLP) and kernel layouts, checked against hand-computed values."""

import math

import pytest
import torch

from stess_torch.policies import (
    MLPPolicy,
    Policy,
    RBFPolicy,
    cylinder_grid,
    grid_centers,
    grid_for_count,
    plane_basis,
    plane_coordinates,
    plane_grid,
)

F64 = torch.float64


def t(x):
    return torch.tensor(x, dtype=F64)


# ---------------------------------------------------------------------- RBFPolicy
def test_rbf_two_kernels_by_hand():
    pol = RBFPolicy(t([[0.0], [1.0]]), out_dim=1)
    # d_max = 1, N = 2: sigma = 1 / sqrt(4)
    assert torch.allclose(pol.sigma, t([0.5, 0.5]))
    pol.set_flat(t([1.0, 3.0]))
    x = 0.25
    rho0 = math.exp(-(x - 0.0) ** 2 / (2 * 0.5**2))
    rho1 = math.exp(-(x - 1.0) ** 2 / (2 * 0.5**2))
    expected = (1.0 * rho0 + 3.0 * rho1) / (rho0 + rho1)
    y = pol(t([[x]]))
    assert y.shape == (1, 1)
    assert y.item() == pytest.approx(expected, rel=1e-12)
    phi = pol.activations(t([x]))
    assert phi.shape == (2,)
    assert phi.tolist() == pytest.approx([rho0 / (rho0 + rho1), rho1 / (rho0 + rho1)], rel=1e-12)


def test_rbf_theta_starts_at_zero_and_output_is_zero():
    pol = RBFPolicy(grid_centers([0, 0], [1, 1], [4, 3]), out_dim=2)
    assert pol.theta.shape == (12, 2) and pol.n_params == 24
    assert torch.count_nonzero(pol.get_flat()) == 0
    assert torch.count_nonzero(pol(torch.rand(5, 2, dtype=F64))) == 0


def test_rbf_sigma_on_3x3_grid_uses_diagonal():
    pol = RBFPolicy(grid_centers([0, 0], [1, 1], [3, 3]), out_dim=1)
    # d_max is the unit square's diagonal sqrt(2); N = 9: sqrt(2)/sqrt(18) = 1/3
    assert torch.allclose(pol.sigma, torch.full((9,), 1.0 / 3.0, dtype=F64))


def test_rbf_explicit_sigma_and_single_kernel_needs_it():
    pol = RBFPolicy(t([[0.0, 0.0], [2.0, 0.0]]), 1, sigma=0.3)
    assert torch.allclose(pol.sigma, t([0.3, 0.3]))
    with pytest.raises(ValueError, match="sigma"):
        RBFPolicy(t([[0.0, 0.0]]), 1)
    assert RBFPolicy(t([[0.0, 0.0]]), 1, sigma=1.0).n_params == 1
    with pytest.raises(ValueError, match="sigma"):
        RBFPolicy(t([[0.0], [1.0]]), 1, sigma=-1.0)


def test_rbf_far_away_is_finite_and_equals_nearest_kernel():
    pol = RBFPolicy(t([[0.0], [1.0]]), out_dim=1)
    pol.set_flat(t([-2.0, 5.0]))
    y = pol(t([[1e3], [-1e3]]))
    assert torch.isfinite(y).all()
    assert y[:, 0].tolist() == [5.0, -2.0]
    # In 2-D as well, where a naive ratio of Gaussians gives 0/0.
    pol2 = RBFPolicy(grid_centers([0, 0], [1, 1], [2, 2]), out_dim=1)
    pol2.set_flat(t([1.0, 2.0, 3.0, 4.0]))  # centers (0,0), (0,1), (1,0), (1,1)
    far = pol2(t([[1e3, 1e3], [-1e3, 1e3]]))
    assert torch.isfinite(far).all()
    assert far[:, 0].tolist() == [4.0, 2.0]


def test_rbf_most_active_is_nearest_center():
    centers = t([[0.0], [0.25], [0.5], [0.75], [1.0]])
    pol = RBFPolicy(centers, 1)
    x = t([[-3.0], [0.1], [0.2], [0.49], [0.8], [7.0]])
    assert pol.most_active(x).tolist() == [0, 0, 1, 2, 3, 4]
    assert pol.most_active(t([0.374])).item() == 1
    assert pol.most_active(t([0.376])).item() == 2
    assert pol.most_active(x).dtype == torch.long


def test_rbf_flat_round_trip_with_learned_centers_and_widths():
    c = grid_centers([0, 0], [1, 1], [2, 3])
    pol = RBFPolicy(c, out_dim=2, learn_centers=True, learn_widths=True)
    N, D, d = 6, 2, 2
    assert pol.n_params == N * D + N * d + N
    flat = pol.get_flat()
    # Layout: weights, then centers, then log sigma.
    assert torch.allclose(flat[N * D : N * D + N * d], c.reshape(-1))
    assert torch.allclose(flat[-N:], pol.sigma.log())
    theta = torch.randn(pol.n_params, dtype=F64, generator=torch.Generator().manual_seed(3))
    pol.set_flat(theta)
    assert torch.equal(pol.get_flat(), theta)
    assert torch.equal(pol.theta.detach(), theta[: N * D].view(N, D))
    # get_flat returns a copy, not a view of the parameters.
    pol.get_flat().zero_()
    assert torch.equal(pol.get_flat(), theta)


def test_rbf_forward_flat_matches_set_flat():
    pol = RBFPolicy(grid_centers([0, 0], [1, 1], [3, 3]), out_dim=2, learn_widths=True)
    g = torch.Generator().manual_seed(0)
    x = torch.rand(4, 2, dtype=F64, generator=g)
    thetas = torch.randn(4, pol.n_params, dtype=F64, generator=g)
    batched = pol.forward_flat(x, thetas)
    ref = []
    for b in range(4):
        pol.set_flat(thetas[b])
        ref.append(pol(x[b]))
    assert torch.allclose(batched, torch.stack(ref), atol=1e-14)
    assert torch.allclose(pol.forward_flat(x, thetas[3]), pol(x), atol=1e-14)


def test_rbf_exploration_mask_selects_most_active_rows():
    pol = RBFPolicy(grid_centers([0], [1], [4]), out_dim=3)
    x = t([[0.05], [0.7]])  # nearest kernels 0 and 2 (centers 0, 1/3, 2/3, 1)
    mask = pol.exploration_mask(x)
    assert mask.shape == (2, 12) and mask.dtype == torch.bool
    rows = mask.view(2, 4, 3)
    assert rows[0, 0].all() and not rows[0, 1:].any()
    assert rows[1, 2].all() and not rows[1, [0, 1, 3]].any()
    assert pol.output_index().tolist() == [0, 1, 2] * 4
    assert pol.exploration_groups().tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3]


def test_rbf_explore_puts_noise_on_the_nearest_kernel_only_and_matches_the_general_path():
    pol = RBFPolicy(grid_centers([0], [1], [4]), out_dim=2)
    x = t([[0.05], [0.7], [0.36]])   # nearest kernels 0, 2, 1
    g = torch.Generator().manual_seed(0)
    base, noise = torch.randn(3, 8, dtype=F64, generator=g), torch.randn(3, 8, dtype=F64, generator=g)
    y, active = pol.explore(x, base, noise)
    assert active.tolist() == [0, 2, 1]
    # By hand: row b uses base_b with noise_b added to kernel active_b's two weights.
    for b in range(3):
        theta = base[b].clone()
        k = int(active[b])
        theta[2 * k:2 * k + 2] += noise[b, 2 * k:2 * k + 2]
        assert torch.allclose(y[b], pol.forward_flat(x[b], theta), atol=1e-15, rtol=0)
    assert torch.equal(y, Policy.explore(pol, x, base, noise)[0])   # the one-pass path = the general one
    assert torch.equal(pol.explore(x, base)[0], pol.forward_flat(x, base))
    with pytest.raises(ValueError, match=r"theta must have shape \(8,\) or \(3, 8\), got \(3, 7\)"):
        pol.explore(x, base, noise[:, :7])


def test_rbf_explore_with_many_kernels_skips_the_cached_identity_and_gives_the_same_values():
    # Above _EYE_MAX kernels the noise row comes from one_hot, not from a kept (N, N, 1) identity
    # (N² numbers); both paths must agree with each other and with the general explore.
    pol = RBFPolicy(grid_centers([0, 0], [1, 1], [33, 33]), out_dim=3)   # 1,089 kernels
    assert pol.n_kernels > RBFPolicy._EYE_MAX
    g = torch.Generator().manual_seed(1)
    x = torch.rand(4, 2, dtype=F64, generator=g)
    base = torch.randn(4, pol.n_params, dtype=F64, generator=g)
    noise = torch.randn(4, pol.n_params, dtype=F64, generator=g)
    y, active = pol.explore(x, base, noise)
    assert "_eye_cache" not in pol.__dict__
    assert torch.equal(y, Policy.explore(pol, x, base, noise)[0])
    pol._EYE_MAX = pol.n_kernels   # the identity path on the same policy
    y_eye, active_eye = pol.explore(x, base, noise)
    assert pol.__dict__["_eye_cache"].shape == (pol.n_kernels, pol.n_kernels, 1)
    assert torch.equal(y, y_eye) and torch.equal(active, active_eye)


@pytest.mark.parametrize("d", [1, 2, 3, 4])
def test_rbf_logits_fast_layout_gives_the_autograd_path_bits(d):
    """Without autograd the squared distances are summed over a (B, d, N) layout (fast); with it over
    (B, N, d) as before. The results must be the same bits, at B = 1 and batched, and the cached
    transpose must follow an in-place change of the centers."""
    g = torch.Generator().manual_seed(d)
    for B, N in [(1, 249), (10, 252), (1024, 37), (3, 1)]:
        c = 0.3 * torch.randn(N, d, generator=g, dtype=torch.float64)
        pol = RBFPolicy(c, 2, sigma=0.2)
        x = 0.3 * torch.randn(B, d, generator=g, dtype=torch.float64)
        with torch.inference_mode():
            fast = pol._logits(x, pol.centers, pol.log_sigma)
        slow = pol._logits(x.clone().requires_grad_(), pol.centers, pol.log_sigma).detach()
        assert torch.equal(fast, slow), (B, N, d)
        with torch.no_grad():
            pol.centers.add_(0.01)
        with torch.inference_mode():
            moved = pol._logits(x, pol.centers, pol.log_sigma)
        assert torch.equal(moved, pol._logits(x.clone().requires_grad_(), pol.centers, pol.log_sigma).detach())
        assert not torch.equal(moved, fast)


def test_mlp_explore_perturbs_every_parameter():
    pol = MLPPolicy(2, 1, hidden=(4,))
    x = t([[0.1, 0.2], [0.3, -0.1]])
    base = pol.get_flat().expand(2, -1).clone()
    noise = 0.1 * torch.ones_like(base)
    y, active = pol.explore(x, base, noise)
    assert active.tolist() == [0, 0]
    assert torch.equal(y, pol.forward_flat(x, base + noise))


def test_policy_input_shape_errors_name_shapes():
    pol = RBFPolicy(grid_centers([0, 0], [1, 1], [2, 2]), out_dim=1)
    with pytest.raises(ValueError, match=r"\(B, 2\).*\(4, 3\)"):
        pol(torch.zeros(4, 3, dtype=F64))
    with pytest.raises(ValueError, match=r"\(3,\)"):
        pol(torch.zeros(3, dtype=F64))
    with pytest.raises(ValueError, match=r"\(4,\).*\(5,\)"):
        pol.set_flat(torch.zeros(5, dtype=F64))
    mlp = MLPPolicy(2, 1, hidden=(3,))
    with pytest.raises(ValueError, match=r"\(B, 2\).*\(2, 2, 2\)"):
        mlp(torch.zeros(2, 2, 2))


def test_rbf_is_differentiable_in_state():
    pol = RBFPolicy(t([[0.0], [1.0]]), out_dim=1)
    pol.set_flat(t([0.0, 1.0]))
    x = t([[0.3]]).requires_grad_(True)
    pol(x).sum().backward()
    # y = s(x) with s the logistic of the logit difference: dy/dx = phi0 phi1 / sigma^2
    phi = pol.activations(t([0.3]))
    assert x.grad.item() == pytest.approx(float(phi[0] * phi[1]) / 0.25, rel=1e-10)


# ---------------------------------------------------------------------- MLPPolicy
def test_mlp_interface_and_zero_initial_output():
    mlp = MLPPolicy(3, 2, hidden=(8, 5), activation="tanh", output_scale=2.0)
    assert isinstance(mlp, Policy)
    assert (mlp.in_dim, mlp.out_dim) == (3, 2)
    assert mlp.n_params == 3 * 8 + 8 + 8 * 5 + 5 + 5 * 2 + 2
    assert mlp.dtype == F64
    x = torch.randn(7, 3, dtype=F64)
    assert torch.count_nonzero(mlp(x)) == 0
    assert mlp(x[0]).shape == (2,)
    assert mlp.exploration_mask(x).all() and mlp.exploration_mask(x).shape == (7, mlp.n_params)
    assert mlp.n_groups == 1 and not mlp.local_exploration


def test_mlp_flat_round_trip_and_output_scale():
    mlp = MLPPolicy(2, 1, hidden=(4,), output_scale=3.0)
    theta = mlp.get_flat()
    theta[-1] = 0.5  # the output bias
    mlp.set_flat(theta)
    assert torch.equal(mlp.get_flat(), theta)
    assert torch.allclose(mlp(torch.zeros(2, 2, dtype=F64)), torch.full((2, 1), 1.5, dtype=F64))
    # The last layer's rows belong to one output; the hidden layers feed all.
    idx = mlp.output_index()
    assert idx[-1].item() == 0 and (idx[-5:-1] == 0).all() and (idx[:-5] == -1).all()


def test_mlp_forward_flat_batched_matches_set_flat():
    mlp = MLPPolicy(2, 2, hidden=(5,), input_shift=0.5, input_scale=0.25)
    g = torch.Generator().manual_seed(1)
    x = torch.rand(3, 2, dtype=F64, generator=g)
    thetas = torch.randn(3, mlp.n_params, dtype=F64, generator=g)
    batched = mlp.forward_flat(x, thetas)
    for b in range(3):
        mlp.set_flat(thetas[b])
        assert torch.allclose(batched[b], mlp(x[b]), atol=1e-14)


def test_mlp_init_is_seeded_and_activation_checked():
    a, b = MLPPolicy(2, 1, init_seed=4), MLPPolicy(2, 1, init_seed=4)
    assert torch.equal(a.get_flat(), b.get_flat())
    assert not torch.equal(a.get_flat(), MLPPolicy(2, 1, init_seed=5).get_flat())
    for act in ("relu", "elu", "softplus", "sigmoid"):
        assert MLPPolicy(2, 1, hidden=(3,), activation=act)(torch.zeros(2)).shape == (1,)
    with pytest.raises(ValueError, match="activation"):
        MLPPolicy(2, 1, activation="swish")


# ------------------------------------------------------------------ kernel layouts
def test_grid_centers_spread_over_box():
    c = grid_centers([0.0, -1.0, 2.0], [1.0, 1.0, 2.0], [3, 5, 1])
    assert c.shape == (15, 3)
    assert sorted(set(c[:, 0].tolist())) == [0.0, 0.5, 1.0]
    assert sorted(set(c[:, 1].tolist())) == [-1.0, -0.5, 0.0, 0.5, 1.0]
    assert set(c[:, 2].tolist()) == {2.0}
    # The first axis varies slowest.
    assert c[:5, 0].tolist() == [0.0] * 5
    assert grid_centers([0.0], [1.0], [1]).tolist() == [[0.5]]
    with pytest.raises(ValueError, match="counts"):
        grid_centers([0, 0], [1, 1], [2])


def test_grid_for_count_249_in_a_cube_and_a_box():
    centers, counts = grid_for_count([0, 0, 0], [1, 1, 1], 249)
    # Full cubic grids near 249: 6^3 = 216 (off by 33) and 7^3 = 343 (off by 94).
    assert counts == (6, 6, 6) and centers.shape == (216, 3)
    # Box 0.6 x 0.4 x 0.2 at equal spacing, (n - 1) proportional to the sides:
    #   9 along x: (9, 6.33 -> 6, 3.67 -> 4) = 216, off by 33
    #  10 along x: (10, 7, 4) = 280, off by 31   <- nearest
    #  11 along x: (11, 7.67 -> 8, 4.33 -> 4) = 352
    centers, counts = grid_for_count([0, 0, 0], [0.6, 0.4, 0.2], 249)
    assert counts == (10, 7, 4) and centers.shape == (280, 3)
    assert (centers.min(0).values == t([0, 0, 0])).all()
    assert torch.allclose(centers.max(0).values, t([0.6, 0.4, 0.2]))
    # A flat axis gets a single kernel.
    _, counts = grid_for_count([0, 0, 0.3], [1, 1, 0.3], 49)
    assert counts == (7, 7, 1)


def test_plane_grid_lies_on_plane_and_coords_map_back():
    origin, u, v = t([0.4, -0.2, 0.3]), t([1.0, 1.0, 0.0]), t([1.0, 0.0, 1.0])  # v not orthogonal to u
    grid = plane_grid(origin, u, v, extent_u=0.3, extent_v=(-0.1, 0.2), counts=(7, 7))
    assert grid.points.shape == (49, 3) and grid.coords.shape == (49, 2) and grid.counts == (7, 7)
    normal = torch.linalg.cross(u, v)
    normal = normal / normal.norm()
    assert torch.allclose((grid.points - origin) @ normal, torch.zeros(49, dtype=F64), atol=1e-14)
    assert grid.coords[:, 0].min() == 0.0 and grid.coords[:, 0].max() == pytest.approx(0.3)
    assert grid.coords[:, 1].min() == pytest.approx(-0.1) and grid.coords[:, 1].max() == pytest.approx(0.2)
    assert torch.allclose(plane_coordinates(grid.points, origin, u, v), grid.coords, atol=1e-14)
    # Neighbouring centers along u are 0.3/6 apart in 3-D, i.e. the basis is orthonormal.
    assert (grid.points[7] - grid.points[0]).norm().item() == pytest.approx(0.05)
    assert (grid.points[1] - grid.points[0]).norm().item() == pytest.approx(0.05)
    with pytest.raises(ValueError, match="parallel"):
        plane_grid(origin, u, 2 * u, 1.0, 1.0, (2, 2))


def test_plane_basis_is_orthonormal():
    n = t([0.3, -0.5, 0.8])
    u, v = plane_basis(n)
    n = n / n.norm()
    for a, b in ((u, v), (u, n), (v, n)):
        assert abs(float(a @ b)) < 1e-14
    assert torch.allclose(torch.linalg.cross(u, v), n)


def test_cylinder_grid_lies_on_cylinder():
    point, axis = t([0.5, 0.1, 0.2]), t([0.0, 1.0, 1.0])
    grid = cylinder_grid(point, axis, radius=0.15, angle_range=(-1.0, 1.0), height_range=(0.0, 0.3), counts=(6, 4))
    a = axis / axis.norm()
    rel = grid.points - point
    height = rel @ a
    radial = rel - height[:, None] * a
    assert grid.points.shape == (24, 3)
    assert torch.allclose(radial.norm(dim=1), torch.full((24,), 0.15, dtype=F64), atol=1e-14)
    assert torch.allclose(height, grid.coords[:, 1], atol=1e-14)
    assert height.min() == pytest.approx(0.0) and height.max() == pytest.approx(0.3)
    assert grid.coords[:, 0].min() == -1.0 and grid.coords[:, 0].max() == 1.0
    # Angles are measured from ref_dir: angle 0 points along it.
    g0 = cylinder_grid(t([0, 0, 0]), t([0, 0, 1]), 1.0, (0.0, math.pi / 2), 0.0, (2, 1), ref_dir=t([1, 0, 0]))
    assert torch.allclose(g0.points, t([[1, 0, 0], [0, 1, 0]]), atol=1e-15)


def test_cylinder_full_turn_has_no_duplicate_kernels():
    grid = cylinder_grid(t([0, 0, 0]), t([0, 0, 1]), 0.2, 2 * math.pi, (0.0, 0.1), (8, 2))
    d = torch.cdist(grid.points, grid.points) + torch.eye(16, dtype=F64)
    assert d.min() > 1e-3
    # Eight kernels around a full turn are 2*pi/8 apart.
    assert grid.coords[1, 0] - grid.coords[0, 0] == 0.0  # same angle, next height
    assert grid.coords[2, 0].item() == pytest.approx(2 * math.pi / 8)
