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
    yumi_start = yumi.kinematics(yumi.q_home).ee_position()
    d_yumi = (torch.tensor(ys.target, dtype=torch.float64) - yumi_start).norm() / yumi.reach()[1]
    assert float((setup.target - p0).norm() / robot.reach()[1]) == pytest.approx(float(d_yumi), rel=1e-9)
    # and the arm starts clear of the plate
    c = robot.kinematics(robot.q_home).sphere_centers()
    assert float((plate.signed_distance(c) - robot.sphere_radii).min()) > 0


def test_summary_counts_self_contacts_only_when_asked(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]

    def run(name, *extra):
        out = subprocess.run([sys.executable, str(root / "scripts" / "train.py"), "exp=reach3d_avoid", "robot=panda",
                              "sim=kinematic", "trials=1", "exp.rollouts=4", "exp.horizon_s=1.0", "exp.gamma=4000",
                              "progress=false", "workers=1", f"hydra.run.dir={tmp_path / name}", *extra],
                             cwd=root, env=dict(os.environ, PYTHONPATH=str(root)), capture_output=True, text=True,
                             timeout=600, check=False)
        assert out.returncode == 0, out.stderr[-2000:]
        return json.loads((tmp_path / name / "summary.json").read_text())

    plain = run("plain")
    assert "self_contact_trials" not in plain and "self_contact_rollouts" not in plain["trials"][0]
    wild = run("wild", "sim.self_collision=true")                  # γ × 1000, no self level: the arm hits itself
    assert wild["trials"][0]["self_contact_rollouts"] > 0 and wild["self_contact_trials"] == 1
    safe = run("safe", "sim.self_collision=true", "exp.self_collision=true")
    assert safe["trials"][0]["self_contact_rollouts"] == 0 and safe["self_contact_trials"] == 0
