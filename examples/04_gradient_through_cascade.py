"""A gradient through the cascade of QPs, checked against a finite difference.

    python examples/04_gradient_through_cascade.py [--steps 150] [--h 1e-6]

Example 01's hierarchy (joint limits, 1 cm plate clearance, reach) runs
`--steps` control steps so that the arm presses on the plate's clearance
margin; there q̇(q) is shaped by an active inequality row of level 2. With
`TaskHierarchy(..., differentiable=True)` the numeric q̇ carries the gradient of
the cascade replayed in torch at its active set. We differentiate the hand's
speed towards the target, L(q) = (J_ee(q) q̇(q))·u, along a random direction v
of q, and compare dL/dq·v with the central difference (L(q+hv) − L(q−hv))/2h of
the numeric solves. Prints how many clearance rows are active, both numbers
and their relative difference.
"""

from __future__ import annotations

import argparse

import torch

import stess_torch as st


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=150, help="control steps before the gradient is taken")
    ap.add_argument("--h", type=float, default=1e-6, help="finite-difference step in q (rad)")
    args = ap.parse_args()

    robot = st.Robot.load("yumi_right")
    target = torch.tensor([0.46, -0.20, 0.12], dtype=torch.float64)
    plate = st.Box([0.413, -0.256, 0.231], [0.07, 0.07, 0.004],
                   st.axis_rotation("z", 50.0) @ st.axis_rotation("x", 23.0))
    obstacles = {"plate": plate}
    levels = [*st.safety_tasks(robot, obstacles), st.Task("reach", st.PointPosition(target), st.FirstOrder(2.0))]
    # DAQP: an active-set solver, exact to rounding, so the difference quotient is not drowned in solver tolerance.
    numeric = st.TaskHierarchy(robot, levels, solver="daqp")
    smooth = st.TaskHierarchy(robot, levels, solver="daqp", differentiable=True)

    q = robot.q_home.unsqueeze(0).clone()
    for _ in range(args.steps):                  # plain integration: no simulator needed for this check
        q = q + 0.01 * numeric(q)

    def hand_speed(h: st.TaskHierarchy, q: torch.Tensor) -> torch.Tensor:
        step = h.step(q)
        kin = step.kinematics
        u = target - kin.ee_position()[0]
        return (kin.ee_jacobian()[0] @ step.qdot[0]) @ (u / u.norm())

    # Rows of the clearance level held at their bound (A q̇ = lower): what makes this check non-trivial.
    step = numeric.step(q)
    rows = step.rows["clearance"]
    lower, _ = numeric.task("clearance").dynamics(rows, step.kinematics)
    held = ((rows.J @ step.qdot.unsqueeze(-1)).squeeze(-1) - lower).abs() < 1e-9
    print(f"smallest sphere-plate clearance at q: {float(rows.e.min()):.4f} m (margin 0.0100 m)")
    print(f"active clearance rows: {int(held.sum())}")

    v = torch.randn(q.shape, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    v = v / v.norm()
    qg = q.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(hand_speed(smooth, qg), qg)
    analytic = float((grad * v).sum())
    finite = float((hand_speed(numeric, q + args.h * v) - hand_speed(numeric, q - args.h * v)) / (2 * args.h))
    rel = abs(analytic - finite) / max(abs(finite), 1e-12)
    print(f"autograd dL/dq.v: {analytic:.8e}")
    print(f"central difference: {finite:.8e}")
    print(f"relative difference: {rel:.2e}")


if __name__ == "__main__":
    main()
