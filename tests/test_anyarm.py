"""Reach experiments placed in each arm's workspace: the YuMi's geometry as written, others moved and scaled."""

import pytest
import torch
from hydra import compose, initialize_config_module

import stess_torch as st
from stess_torch.experiments.reach import build_reach, place_for_robot
from stess_torch.experiments.specs import ReachSpec


def spec(exp="reach3d_avoid"):
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        return ReachSpec.from_config(compose("config", overrides=[f"exp={exp}"]).exp)


def test_the_yumi_gets_its_geometry_untouched():
    s = spec()
    assert s.geometry_robot == "yumi_right"
    assert place_for_robot(s, st.Robot.load("yumi_right")) is s


@pytest.mark.parametrize("name", ["panda", "iiwa"])
def test_other_arms_get_the_same_problem_at_their_home(name):
    robot = st.Robot.load(name)
    moved = place_for_robot(spec(), robot)
    setup = build_reach(moved, robot)
    p0 = robot.kinematics(robot.q_home).ee_position()
    plate = setup.scene.obstacles["plate"]
    # the straight line start -> target passes through the plate, as on the YuMi (Exp 2's point)
    line = p0 + torch.linspace(0, 1, 201, dtype=torch.float64)[:, None] * (setup.target - p0)
    assert float(plate.signed_distance(line).min()) < 0
    # the target is as far from the start, relative to the arm's reach, as the YuMi's
    yumi = st.Robot.load("yumi_right")
    ys = spec()
    d_yumi = (torch.tensor(ys.target, dtype=torch.float64) - yumi.kinematics(yumi.q_home).ee_position()).norm() / yumi.reach()[1]
    assert float((setup.target - p0).norm() / robot.reach()[1]) == pytest.approx(float(d_yumi), rel=1e-9)
    # and the arm starts clear of the plate
    c = robot.kinematics(robot.q_home).sphere_centers()
    assert float((plate.signed_distance(c) - robot.sphere_radii).min()) > 0
