"""Gradients through the cascade (hierarchy/differentiable.py) against finite differences.

Random hierarchies are built so that inequality rows are active at every level
(a row pushed past its bound carries a slack; frozen rows sit at their frozen
bounds). Two checks: gradcheck of the replay's own value (exact KKT solutions
at a fixed active set, so central differences are accurate), and the gradient
of the numeric answer (what users get) against central differences of the
numeric solve itself (DAQP: an active-set solver, exact to rounding).
"""

from __future__ import annotations

import pytest
import torch

from stess_torch.hierarchy import CascadeSolver, Level, TaskHierarchy, solve_cascade
from stess_torch.hierarchy.differentiable import replay_cascade

F64 = torch.float64
N = 6


def random_inputs(seed: int, B: int = 3):
    g = torch.Generator().manual_seed(seed)

    def rn(*s):
        return torch.randn(*s, dtype=F64, generator=g)

    A0 = rn(B, 3, N)
    u0 = -0.2 - 0.5 * torch.rand(B, 3, dtype=F64, generator=g)          # A0 q̇ <= u0 < 0: active at q̇ = 0
    A1, t1 = rn(B, 2, N), rn(B, 2)                                       # equality rows
    A2, l2 = rn(B, 4, N), rn(B, 4)                                       # a band: some rows end up outside it
    u2 = l2 + 0.3
    return [A0, u0, A1, t1, A2, l2, u2]


def levels_of(A0, u0, A1, t1, A2, l2, u2):
    inf = torch.full_like(u0, -float("inf"))
    return [Level(A0, inf, u0, name="ineq"), Level(A1, t1, t1, name="eq"), Level(A2, l2, u2, name="band")]


def replay_value(solver_name, *xs):
    """The replay's own (q̇, slacks) at the active set of a fresh numeric solve."""
    levels = levels_of(*xs)
    solver = CascadeSolver(solver_name)
    sol = solver.solve(levels)
    q, w, _ = replay_cascade(levels, xs[0].shape[0], sol.qdot.detach().numpy(),
                             [s.detach().numpy() for s in sol.slacks], sol.info, solver.backend.level_qdots,
                             solver.damping, straight_through=False)
    return (q, *w)


@pytest.mark.parametrize("seed,solver", [(0, "daqp"), (1, "proxsuite")])
def test_gradcheck_replay_with_active_inequalities(seed, solver):
    xs = [x.requires_grad_(True) for x in random_inputs(seed, B=2)]
    sol = solve_cascade(levels_of(*xs), solver=solver)
    # The hierarchy is not trivial: inequality rows carry slacks at level 0 and 2.
    assert (sol.slacks[0].detach().abs() > 1e-6).any() and (sol.slacks[2].detach().abs() > 1e-6).any()
    assert sol.replay_error < 1e-6
    assert torch.autograd.gradcheck(lambda *a: replay_value(solver, *a), xs, eps=1e-6, atol=1e-7, rtol=1e-5)


def test_forward_is_the_numeric_solve():
    xs = random_inputs(3)
    with torch.no_grad():
        ref = solve_cascade(levels_of(*xs), solver="proxsuite")
    xg = [x.clone().requires_grad_(True) for x in xs]
    sol = solve_cascade(levels_of(*xg), solver="proxsuite")
    assert sol.qdot.requires_grad and ref.replay_error is None
    # (ProxSuite itself repeats to ~1e-16, not bit for bit, between two solves.)
    assert torch.allclose(sol.qdot.detach(), ref.qdot, rtol=0, atol=1e-12)
    for a, b in zip(sol.slacks, ref.slacks, strict=True):
        assert torch.allclose(a.detach(), b, rtol=0, atol=1e-12)


def test_gradient_of_numeric_solve_matches_central_differences():
    xs = [x.requires_grad_(True) for x in random_inputs(5)]
    sol = solve_cascade(levels_of(*xs), solver="daqp")
    g = torch.Generator().manual_seed(9)
    weights = torch.randn(sol.qdot.shape, dtype=F64, generator=g)
    (sol.qdot * weights).sum().backward()
    for i, x in enumerate(xs):
        d = torch.randn(x.shape, dtype=F64, generator=g)
        eps = 1e-5
        with torch.no_grad():
            plus = [y + eps * d if j == i else y for j, y in enumerate(xs)]
            minus = [y - eps * d if j == i else y for j, y in enumerate(xs)]
            fd = ((solve_cascade(levels_of(*plus), solver="daqp").qdot
                   - solve_cascade(levels_of(*minus), solver="daqp").qdot) * weights).sum() / (2 * eps)
        an = (x.grad * d).sum()
        assert abs(float(fd - an)) <= 1e-5 * max(1.0, abs(float(fd))), f"input {i}: fd {fd}, autograd {an}"


def test_skipped_equality_level_still_has_gradient():
    # q̇ = 0 meets every level (zero targets), so every level is skipped numerically; the
    # equality level's targets still move q̇ (the reach slot at the start of a roll-out).
    g = torch.Generator().manual_seed(4)
    A0 = torch.randn(2, 2, N, dtype=F64, generator=g)
    A1 = torch.randn(2, 3, N, dtype=F64, generator=g)
    t = torch.zeros(2, 3, dtype=F64, requires_grad=True)
    inf = torch.full((2, 2), float("inf"), dtype=F64)
    sol = solve_cascade([Level(A0, -inf, torch.ones(2, 2, dtype=F64)), Level(A1, t, t)], solver="proxsuite")
    assert not sol.info[0].solved.any() and not sol.info[1].solved.any()
    assert torch.autograd.gradcheck(lambda tt: solve_cascade([Level(A0, -inf, torch.ones(2, 2, dtype=F64)),
                                                             Level(A1, tt, tt)], solver="daqp").qdot,
                                    (t,), eps=1e-6, atol=1e-5, rtol=1e-4)


def test_skipped_level_and_unbatched_level():
    # Level 1 is met by level 0's answer (skipped numerically): q̇ still depends on level 0's data.
    A0 = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], dtype=F64, requires_grad=True)   # unbatched
    b0 = torch.tensor([0.3, -0.2], dtype=F64, requires_grad=True)
    A1 = torch.tensor([[1.0, 1.0, 0.0]], dtype=F64)
    lo1, up1 = torch.tensor([-1.0], dtype=F64), torch.tensor([1.0], dtype=F64)
    sol = solve_cascade([Level(A0, b0, b0), Level(A1, lo1, up1)], solver="proxsuite")
    assert not sol.info[1].solved.any()
    sol.qdot.sum().backward()
    # q̇ ≈ A0⁺ b0 (damped): d(sum q̇)/d b0 ≈ (1, 1).
    assert torch.allclose(b0.grad, torch.ones(2, dtype=F64), atol=1e-3)
    assert A0.grad is not None and torch.isfinite(A0.grad).all()


def test_dependent_frozen_rows():
    # The same equality rows on two levels (as a reach task stacked twice): rank-deficient frozen block.
    g = torch.Generator().manual_seed(2)
    J = torch.randn(2, 3, N, dtype=F64, generator=g).requires_grad_(True)
    t = torch.randn(2, 3, dtype=F64, generator=g).requires_grad_(True)
    A2 = torch.randn(2, 3, N, dtype=F64, generator=g)
    t2 = torch.randn(2, 3, dtype=F64, generator=g)
    sol = solve_cascade([Level(J, t, t), Level(J, t, t), Level(A2, t2, t2)], solver="proxsuite")
    assert sol.replay_error < 1e-6
    sol.qdot.square().sum().backward()
    assert torch.isfinite(t.grad).all() and torch.isfinite(J.grad).all()


def test_task_hierarchy_gradient_wrt_q():
    """q̇(q) of a YuMi stack with an active joint-limit level, against central differences in q."""
    from stess_torch.robot import Robot
    from stess_torch.tasks import (
        FirstOrder,
        JointLimitDynamics,
        JointPositions,
        PointPosition,
        Task,
    )

    robot = Robot.load("yumi_right")
    target = torch.tensor([0.45, -0.25, 0.2], dtype=F64)
    reach = Task("reach", PointPosition(target), FirstOrder(2.0))
    limits = Task("limits", JointPositions.for_robot(robot, margin=0.05), JointLimitDynamics(5.0, robot.qd_max))
    h = TaskHierarchy(robot, [limits, reach], solver="daqp", differentiable=True)
    q = robot.q_home.clone().unsqueeze(0).repeat(2, 1)
    q[1, 0] = robot.q_upper[0] - 0.04    # inside the margin: the limit row pushes back (active)
    q.requires_grad_(True)
    qd = h(q)
    w = torch.linspace(-1, 1, robot.n_dof, dtype=F64)
    (qd * w).sum().backward()
    d = torch.randn(q.shape, dtype=F64, generator=torch.Generator().manual_seed(0))
    eps = 1e-6
    with torch.no_grad():
        h.differentiable = False
        fd = ((h(q + eps * d) - h(q - eps * d)) * w).sum() / (2 * eps)
    an = (q.grad * d).sum()
    assert abs(float(fd - an)) <= 1e-4 * max(1.0, abs(float(fd)))
