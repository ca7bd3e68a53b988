"""Experiments from typed specs: plain Python builds what the configs build; bad values are named."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from stess_torch import Robot
from stess_torch.errors import ConfigError
from stess_torch.experiments.grasp import build_grasp
from stess_torch.experiments.reach import build_reach
from stess_torch.experiments.specs import BoxSpec, GraspSpec, KernelGrid, ReachSpec
from stess_torch.runs.config import compose_config, load_exp
from stess_torch.runs.runner import TrialRunner


@pytest.fixture(scope="module")
def yumi():
    return Robot.load("yumi_right")


def test_a_reach_spec_written_in_python_builds_the_configs_setup(yumi):
    spec = ReachSpec(target=(0.46, -0.20, 0.12), plate=BoxSpec((0.413, -0.256, 0.231), (0.07, 0.07, 0.004), 50.0),
                     kernels=KernelGrid(lower=(-0.15, -0.35), upper=(0.30, 0.10), counts=(7, 7)),
                     avoidance=True, projection=True, clearance_rows=8)
    mine = build_reach(spec, yumi, solver="daqp")
    theirs = build_reach(load_exp("reach2d_plane"), yumi, solver="daqp")
    assert torch.equal(mine.kernel_centers, theirs.kernel_centers) and mine.kernel_counts == theirs.kernel_counts
    assert torch.equal(mine.target, theirs.target) and torch.equal(mine.q0, theirs.q0)
    assert [t.name for lvl in mine.hierarchy.levels for t in lvl] == \
        [t.name for lvl in theirs.hierarchy.levels for t in lvl]
    q = yumi.q_home.unsqueeze(0)
    assert torch.equal(mine.hierarchy(q), theirs.hierarchy(q))


def test_grasp_spec_from_config_round_trips_the_box_experiment(yumi):
    exp = load_exp("grasp_box")
    spec = GraspSpec.from_config(exp)
    assert spec.envelope.plane_height == pytest.approx(0.06) and not spec.envelope.axial
    assert spec.object.name == "box" and spec.kernel_counts == (11,)
    a, b = build_grasp(spec, yumi, solver="daqp"), build_grasp(exp, yumi, solver="daqp")
    assert torch.equal(a.kernel_centers, b.kernel_centers) and torch.equal(a.principal.point, b.principal.point)


@pytest.mark.parametrize("drop,key", [("plate.center", "exp.plate.center"), ("kernels.lower", "exp.kernels.lower"),
                                      ("target", "exp.target")])
def test_a_missing_value_is_named(drop, key):
    exp = OmegaConf.to_container(load_exp("reach3d_avoid"))
    node = exp
    *path, last = drop.split(".")
    for k in path:
        node = node[k]
    del node[last]
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        ReachSpec.from_config(OmegaConf.create(exp))


def test_a_target_beyond_the_arm_is_an_error(tmp_path):
    cfg = compose_config(["exp=reach3d_avoid", "sim=kinematic", "exp.target=[5,5,5]", "trials=1", "workers=1"])
    with pytest.raises(ConfigError, match=r"exp\.target=\[5\.0, 5\.0, 5\.0\] is 8\.66 m .* beyond its reach"):
        TrialRunner(cfg, tmp_path)


def test_a_kernel_box_partly_beyond_the_arm_warns(yumi):
    spec = ReachSpec.from_config(load_exp("reach3d"))
    far = ReachSpec(spec.target, spec.plate, KernelGrid(lower=(0.26, -0.42, 0.02), upper=(2.0, 2.0, 2.0), count=27))
    with pytest.warns(UserWarning, match=r"exp\.kernels: a corner .* beyond its reach"):
        build_reach(far, yumi, solver="daqp")
