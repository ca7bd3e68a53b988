"""The compiled (Pinocchio) kinematics against pytorch-kinematics, and when Robot uses which."""

import pickle

import pytest
import torch

pytest.importorskip("pinocchio", reason="the 'fast' extra (package pin) is not installed")

from stess_torch.errors import InputError  # noqa: E402
from stess_torch.robot import KNOWN_ROBOTS, Robot  # noqa: E402
from stess_torch.robot.kinematics import Kinematics  # noqa: E402
from stess_torch.robot.kinematics.compiled_kinematics import CompiledKinematics  # noqa: E402


def random_q(robot, B, seed):
    gen = torch.Generator().manual_seed(seed)
    return robot.q_lower + (robot.q_upper - robot.q_lower) * torch.rand(B, robot.n_dof, generator=gen,
                                                                         dtype=torch.float64)


@pytest.fixture(scope="module")
def pairs():
    return {name: (Robot.load(name).use_kinematics("torch"), Robot.load(name).use_kinematics("pinocchio"))
            for name in KNOWN_ROBOTS}


@pytest.mark.parametrize("name", sorted(KNOWN_ROBOTS))
def test_pinocchio_fk_and_jacobians_equal_pytorch_kinematics(pairs, name):
    ref_robot, pin_robot = pairs[name]
    q = random_q(ref_robot, 6, seed=1)
    ref, fast = ref_robot.kinematics(q), pin_robot.kinematics(q)
    assert type(ref) is Kinematics and type(fast) is CompiledKinematics
    n, S = ref_robot.n_dof, len(ref_robot.collision_spheres)
    idx = torch.randint(0, S, (6, 4), generator=torch.Generator().manual_seed(2))
    checks = {"ee_position": lambda k: k.ee_position(), "ee_jacobian": lambda k: k.ee_jacobian(),
              "sphere_centers": lambda k: k.sphere_centers(), "sphere_jacobians": lambda k: k.sphere_jacobians(),
              "chosen sphere_jacobians": lambda k: k.sphere_jacobians(idx)}
    for link in ref_robot.link_names:
        checks[f"transform {link}"] = lambda k, lk=link: k.transform(lk)
        checks[f"point_jacobian {link}"] = lambda k, lk=link: k.point_jacobian(lk, [0.01, -0.02, 0.03])
        checks[f"axis_jacobian {link}"] = lambda k, lk=link: k.axis_jacobian(lk, [0.0, 0.6, 0.8])
    for what, fn in checks.items():
        a, b = fn(ref), fn(fast)
        assert a.shape == b.shape and b.dtype == torch.float64, what
        assert (a - b).abs().max().item() <= 1e-12, what
    # unbatched q gives unbatched outputs, as on the torch path
    one = pin_robot.kinematics(q[3])
    assert one.ee_jacobian().shape == (3, n) and one.sphere_jacobians().shape == (S, 3, n)
    assert (one.ee_position() - ref.ee_position()[3]).abs().max().item() <= 1e-12


def test_auto_uses_pinocchio_for_small_batches_without_gradients_only():
    robot = Robot.load("yumi_right").use_kinematics("torch")
    assert robot.kinematics_mode == "torch"                              # the reference path
    assert type(robot.kinematics(robot.q_home)) is Kinematics
    robot.use_kinematics("auto")
    q = random_q(robot, robot.pinocchio_max_batch + 1, seed=3)
    assert type(robot.kinematics(q[:1])) is CompiledKinematics
    assert type(robot.kinematics(q)) is Kinematics                      # above max_batch
    qg = q[:1].clone().requires_grad_(True)
    kin = robot.kinematics(qg)                                           # gradients: pytorch-kinematics
    assert type(kin) is Kinematics
    kin.ee_position().sum().backward()
    assert qg.grad is not None and torch.isfinite(qg.grad).all()
    assert type(robot.to(dtype=torch.float32).kinematics(q[:1].float())) is Kinematics
    assert type(robot.use_kinematics("torch").kinematics(q[:1])) is Kinematics
    # a pickled robot (worker processes) builds its Pinocchio model again
    again = pickle.loads(pickle.dumps(robot.use_kinematics("auto")))
    assert type(again.kinematics(q[:1])) is CompiledKinematics


def test_explicit_pinocchio_that_cannot_be_had_raises():
    robot = Robot.load("yumi_right")
    with pytest.raises(InputError, match="float64"):
        robot.to(dtype=torch.float32).use_kinematics("pinocchio")
    robot.use_kinematics("pinocchio")
    q = random_q(robot, 64, seed=4)
    assert type(robot.kinematics(q)) is CompiledKinematics                # any batch size
    assert type(robot.kinematics(q[:1].expand(3, -1))) is CompiledKinematics
    with pytest.raises(InputError, match="gradients"):
        robot.kinematics(q.clone().requires_grad_(True))
    with pytest.raises(InputError, match="unknown mode"):
        robot.use_kinematics("fast")
    with pytest.raises(InputError, match="max_batch"):
        robot.use_kinematics("auto", max_batch=0)


def test_pinocchio_missing_raises_for_an_explicit_request(monkeypatch):
    # The import fails as it would without the package (sys.modules entry None).
    import stess_torch.robot.kinematics.pinocchio_chain as kp
    monkeypatch.setattr(kp, "_pin", None)
    monkeypatch.setitem(__import__("sys").modules, "pinocchio", None)
    robot = Robot.load("iiwa")
    with pytest.raises(InputError, match="pip install"):
        robot.use_kinematics("pinocchio")
    robot.use_kinematics("auto")
    assert type(robot.kinematics(robot.q_home)) is Kinematics             # auto falls back


def test_config_kinematics_options_reach_the_robot_and_bad_ones_name_the_key():
    from stess_torch._extensions import available
    from stess_torch.errors import ConfigError
    from stess_torch.runs.config import compose_config
    from stess_torch.runs.factories import use_config_kinematics

    cfg = compose_config(["exp=reach3d_avoid", "robot.kinematics=auto", "robot.max_batch=16",
                          "robot.compiled_rows=true"])
    robot = use_config_kinematics(Robot.load("yumi_right"), cfg.robot)
    q = random_q(robot, 16, seed=5)
    kin = robot.kinematics(q)                                            # 16 arms: within max_batch 16
    assert type(kin) is CompiledKinematics and kin.compiled_rows is True
    assert type(robot.kinematics(random_q(robot, 17, seed=5))) is Kinematics
    assert pickle.loads(pickle.dumps(robot)).compiled_rows is True       # worker processes keep it
    assert robot.to()._kinematics_args() == ("auto", 16, True)
    default = use_config_kinematics(Robot.load("yumi_right"), compose_config(["exp=reach3d_avoid"]).robot)
    fast = available("stess_torch.robot.kinematics._chain") and available("stess_torch.robot.kinematics._clearance")
    assert default._kinematics_args() == (("compiled", None, True) if fast else ("torch", None, False))
    for override, key in (("robot.max_batch=0", "max_batch"), ("robot.compiled_rows=3", "compiled_rows"),
                          ("robot.kinematics=fast", "unknown mode")):
        with pytest.raises(ConfigError, match=rf"robot.kinematics=.*{key}"):
            use_config_kinematics(Robot.load("iiwa"), compose_config(["exp=reach3d_avoid", override]).robot)
    # compiled_rows with the reference kinematics: the C++ rows on pytorch-kinematics' frames
    torch_rows = use_config_kinematics(Robot.load("iiwa"), compose_config(
        ["exp=reach3d_avoid", "robot.kinematics=torch", "robot.compiled_rows=true"]).robot)
    assert torch_rows._kinematics_args() == ("torch", None, True)
    kin = torch_rows.kinematics(random_q(torch_rows, 2, seed=5))
    assert type(kin) is Kinematics and kin.compiled_rows is True
