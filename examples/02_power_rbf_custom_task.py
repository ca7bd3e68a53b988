"""PoWER + a normalized RBF policy on a task of your own: reach past a ball.

    python examples/02_power_rbf_custom_task.py [--rollouts 60] [--steps 100] [--seed 0]

Not one of the paper's configs: the hand of YuMi's right arm must reach a
target with a 3 cm ball on the straight line to it. The hierarchy is joint
limits, ball clearance (1 cm), then the policy slot: a `PolicyDynamics` whose
ė* is the explored RBF policy of the hand position. PoWER asks for a roll-out,
`Exploration.act` gives each step's command (noise only on the most active
kernel), the reward is told back. Whatever the noise, the safety levels above
hold: the script prints the noise-free return before and after learning, and
the smallest clearance over every roll-out.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import torch

import stess_torch as st

TARGET = [0.50, -0.20, 0.30]   # 0.18 m from the start hand position (0.366, -0.312, 0.342)
BALL = st.Sphere(torch.tensor([0.433, -0.256, 0.321], dtype=torch.float64), 0.03)  # on the straight line


def build(robot: st.Robot) -> tuple[st.TaskHierarchy, st.PolicyDynamics, st.KinematicSim]:
    scene = st.Scene(robot.name, obstacles={"ball": BALL}, target=TARGET)
    slot = st.PolicyDynamics(lambda x: torch.zeros_like(x), lambda kin: kin.ee_position())
    hierarchy = st.TaskHierarchy(robot, [*st.safety_tasks(robot, scene.obstacles, clearance_margin=0.01),
                                         st.Task("move", st.PointCoordinates(), slot)], solver="daqp")
    return hierarchy, slot, st.KinematicSim(robot, scene, dt=0.01)


def rollout(robot: st.Robot, hierarchy: st.TaskHierarchy, slot: st.PolicyDynamics, sim: st.KinematicSim,
            command: Callable[[torch.Tensor], torch.Tensor], steps: int) -> tuple[torch.Tensor, float]:
    """Runs one roll-out with ė* = command(x); returns the reward-to-go Q (T,) and the smallest clearance."""
    slot.set_policy(command)
    target = torch.tensor(TARGET, dtype=torch.float64)
    q, rewards, clearance = sim.reset(robot.q_home.unsqueeze(0)), [], float("inf")
    for _ in range(steps):
        q = sim.step(hierarchy(q))
        d = (robot.kinematics(q).ee_position()[0] - target).norm()
        rewards.append(torch.exp(-100.0 * d**2))   # 1 at the target, e^-1 at 10 cm
        clearance = min(clearance, float(sim.min_clearance()[0]))
    r = torch.stack(rewards) / steps
    return r.flip(0).cumsum(0).flip(0), clearance   # Q_t = Σ_{s≥t} r_s


def train(policy: st.Policy, gamma: float, rollouts: int, steps: int, seed: int) -> dict[str, float]:
    """PoWER over `rollouts` roll-outs; the noise-free return before and after, the smallest clearance."""
    robot = st.Robot.load("yumi_right")
    hierarchy, slot, sim = build(robot)
    learner = st.PoWER(policy, gamma=gamma, n_initial=8, n_best_importance=5, n_best_beta=10, seed=seed,
                     beta_max=1.0)  # our returns are far below 1: uncapped, β = 1/Σr² would blow the noise up
    def noise_free(x: torch.Tensor) -> torch.Tensor:
        return policy(x).detach()

    before = float(rollout(robot, hierarchy, slot, sim, noise_free, steps)[0][0])
    smallest = float("inf")
    for _ in range(rollouts):
        exp = learner.ask()
        Q, clearance = rollout(robot, hierarchy, slot, sim, lambda x, exp=exp: exp.act(policy, x).detach(), steps)
        learner.tell(exp, returns_to_go=Q)
        smallest = min(smallest, clearance)
    after = float(rollout(robot, hierarchy, slot, sim, noise_free, steps)[0][0])
    return {"before": before, "after": after, "min_clearance": smallest}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rollouts", type=int, default=60, help="learning roll-outs (8 initial ones included)")
    ap.add_argument("--steps", type=int, default=100, help="control steps of 10 ms per roll-out")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    # 3 x 3 x 3 kernels over a box round start and target; θ = 0: the hand does not move at first.
    policy = st.RBFPolicy(st.grid_centers([0.33, -0.35, 0.26], [0.53, -0.17, 0.38], [3, 3, 3]), out_dim=3)
    report(train(policy, gamma=0.2, rollouts=args.rollouts, steps=args.steps, seed=args.seed))


def report(res: dict) -> None:
    print(f"noise-free return before: {res['before']:.4f}")
    print(f"noise-free return after: {res['after']:.4f}")
    print(f"smallest clearance over all roll-outs: {res['min_clearance']:.4f} m (margin 0.0100 m)")
    print(f"collided: {res['min_clearance'] < 0}")


if __name__ == "__main__":
    main()
