"""The one-call control step (hierarchy/compiled_step.py, backends/_step.h, ``solver.one_call``).

Its roll-outs equal those of the same stack on the step of separate compiled pieces (the C++ chain,
rows and cascade loop) and on the torch reference path to 1e-12 over closed-loop reaches, on every
known arm and every reach experiment; what it does not know takes the torch path, and an explicit
request names the piece.
"""

from __future__ import annotations

import logging

import pytest
import torch
from torch.testing import assert_close

from stess_torch.errors import InputError
from stess_torch.experiments.grasp import build_grasp
from stess_torch.experiments.reach import build_reach
from stess_torch.experiments.rollout import ExploringCommand, rollout
from stess_torch.geometry import Box
from stess_torch.hierarchy import TaskHierarchy
from stess_torch.hierarchy.compiled_step import CompiledStep, plan_step
from stess_torch.policies.rbf import RBFPolicy
from stess_torch.robot import Robot
from stess_torch.runs.config import compose_config
from stess_torch.sim.bullet import BulletSim
from stess_torch.sim.kinematic import KinematicSim
from stess_torch.tasks import AxisAlignment, PointPosition, Task, safety_tasks
from stess_torch.tasks.dynamics import FirstOrder

pytest.importorskip("stess_torch.hierarchy.backends._cascade")

COMPILED = {"backend": "proxsuite", "compiled": True}
FIELDS = ("q", "ee", "qdot", "final_q", "final_ee", "min_clearance", "safety_slack")


def _robot(name: str, fast: bool = True) -> Robot:
    robot = Robot.load(name)
    return robot.use_kinematics("compiled", 64, True) if fast else robot.use_kinematics("torch")


def _roll(exp: str, name: str, solver: dict, fast: bool = True, steps: int = 50, B: int = 2, scale: float = 0.05,
          overrides: tuple[str, ...] = (), bullet: bool = False):
    cfg = compose_config([f"exp={exp}", "sim=kinematic", f"robot={name}", *overrides])
    robot = _robot(name, fast)
    setup = build_reach(cfg.exp, robot, solver=solver)
    policy = RBFPolicy(setup.kernel_centers.to(torch.float64), setup.out_dim)
    gen = torch.Generator().manual_seed(3)
    base = scale * torch.randn(B, policy.n_params, generator=gen, dtype=torch.float64)
    noise = 0.3 * scale * torch.randn(B, policy.n_params, generator=gen, dtype=torch.float64)
    cmd = ExploringCommand(policy, base, noise)
    dt = float(cfg.sim.dt)
    sim = BulletSim(robot, setup.scene, dt=dt) if bullet else KinematicSim(robot, setup.scene, dt=dt)
    out = rollout(setup, sim, cmd, steps)
    return out, torch.stack(cmd.active, 1), setup


def _same(a, b, atol: float = 1e-12) -> None:
    for f in FIELDS:
        assert_close(getattr(a, f), getattr(b, f), atol=atol, rtol=0, msg=f)
    assert torch.equal(a.collided, b.collided) and torch.equal(a.nan_step, b.nan_step)


@pytest.mark.parametrize("name", ["yumi_right", "panda", "iiwa"])
@pytest.mark.parametrize("exp", ["reach3d", "reach3d_avoid", "reach2d_plane"])
def test_one_call_roll_outs_equal_the_compiled_pieces_and_the_torch_path(exp, name, caplog):
    with caplog.at_level(logging.DEBUG, logger="stess_torch.hierarchy.compiled_step"):
        one, active_one, _ = _roll(exp, name, {**COMPILED, "one_call": True})
    assert "not used" not in caplog.text
    pieces, active_pieces, _ = _roll(exp, name, {**COMPILED, "one_call": False})
    _same(one, pieces)
    assert torch.equal(active_one, active_pieces)
    reference, active_ref, _ = _roll(exp, name, {"backend": "proxsuite", "one_call": False}, fast=False)
    _same(one, reference)
    assert torch.equal(active_one, active_ref)


def test_in_pybullet_too():
    one, active_one, _ = _roll("reach3d_avoid", "yumi_right", {**COMPILED, "one_call": True}, steps=20, bullet=True)
    pieces, active_pieces, _ = _roll("reach3d_avoid", "yumi_right", {**COMPILED, "one_call": False}, steps=20,
                                     bullet=True)
    _same(one, pieces)
    assert torch.equal(active_one, active_pieces)


def test_a_non_finite_policy_output_stops_the_row_as_on_the_torch_path():
    one, _, _ = _roll("reach3d_avoid", "yumi_right", {**COMPILED, "one_call": True}, steps=20, scale=1e308)
    pieces, _, _ = _roll("reach3d_avoid", "yumi_right", {**COMPILED, "one_call": False}, steps=20, scale=1e308)
    assert (one.nan_step >= 0).any()
    _same(one, pieces)


def test_auto_takes_it_with_the_compiled_pieces_only(caplog):
    with caplog.at_level(logging.DEBUG, logger="stess_torch.hierarchy.compiled_step"):
        _roll("reach3d", "yumi_right", COMPILED, steps=3)
        assert "not used" not in caplog.text
        _roll("reach3d", "yumi_right", COMPILED, fast=False, steps=3)
        assert "robot.kinematics=compiled robot.compiled_rows=true" in caplog.text
        caplog.clear()
        _roll("reach3d", "yumi_right", {"backend": "proxsuite", "compiled": False}, steps=3)
        assert "+solver.compiled=true" in caplog.text


def test_self_clearance_takes_the_torch_path_and_an_explicit_request_names_it(caplog):
    over = ("exp.self_collision=true",)
    with caplog.at_level(logging.DEBUG, logger="stess_torch.hierarchy.compiled_step"):
        _roll("reach3d", "panda", COMPILED, steps=2, overrides=over)
    assert "task 'self_clearance': SelfClearance with FirstOrder" in caplog.text
    with pytest.raises(InputError, match="solver.one_call=true: task 'self_clearance': SelfClearance"):
        _roll("reach3d", "panda", {**COMPILED, "one_call": True}, steps=2, overrides=over)


def test_a_users_task_takes_the_torch_path_and_an_explicit_request_names_it():
    robot = _robot("yumi_right")
    plate = Box([0.4, -0.2, 0.2], [0.07, 0.07, 0.004])
    levels = [*safety_tasks(robot, {"plate": plate}, clearance_rows=8),
              Task("tilt", AxisAlignment(robot.ee_link, [0, 0, 1], [0, 0, -1], 1.0), FirstOrder(1.0)),
              Task("reach", PointPosition([0.4, -0.1, 0.3]), FirstOrder(2.0))]
    assert plan_step(TaskHierarchy(robot, levels, solver=COMPILED)) is None
    with pytest.raises(InputError, match="task 'tilt': AxisAlignment with FirstOrder"):
        plan_step(TaskHierarchy(robot, levels, solver={**COMPILED, "one_call": True}))
    # without the axis task: a hierarchy with no policy slot steps in one call, equal to h.step
    h = TaskHierarchy(robot, [levels[0], levels[1], levels[3]], solver=COMPILED)
    plan = plan_step(h)
    assert isinstance(plan, CompiledStep)
    h_ref = TaskHierarchy(robot, [levels[0], levels[1], levels[3]], solver={**COMPILED, "one_call": False})
    q = robot.q_home.unsqueeze(0).repeat(3, 1) + 0.01 * torch.arange(3, dtype=torch.float64)[:, None]
    for _ in range(30):
        a, b = plan.step(q), h_ref.step(q)
        assert_close(a.qdot, b.qdot, atol=1e-12, rtol=0)
        assert_close(a.kinematics.ee_position(), b.kinematics.ee_position(), atol=1e-12, rtol=0)
        assert a.violations.keys() == b.violations.keys()
        q = q + 0.01 * b.qdot
    q[1, 2] = float("nan")
    with pytest.raises(InputError, match=r"argument 'q': entry \(1, 2\) is not finite"):
        plan.step(q)


def test_the_grasp_stacks_take_the_torch_path():
    cfg = compose_config(["exp=grasp_toy", "sim=kinematic"])
    robot = _robot("yumi_right")
    setup = build_grasp(cfg.exp, robot, solver=COMPILED)
    assert plan_step(setup.hierarchy, setup.policy_slot, None) is None
    setup = build_grasp(cfg.exp, robot, solver={**COMPILED, "one_call": True})
    with pytest.raises(InputError, match="solver.one_call=true: task '"):
        plan_step(setup.hierarchy, setup.policy_slot, None)


def test_differentiable_and_bad_switch_values():
    with pytest.raises(InputError, match="solver.one_call must be auto, true or false"):
        build_reach(compose_config(["exp=reach3d"]).exp, _robot("yumi_right"), solver={**COMPILED, "one_call": "yes"})
    _, _, setup = _roll("reach3d", "yumi_right", COMPILED, steps=1)
    setup.hierarchy.differentiable = True
    with pytest.raises(InputError, match="gradients"):
        setup.hierarchy.solver.one_call = True
        plan_step(setup.hierarchy, setup.policy_slot, None)
