"""The C++ chain (stess_torch/robot/kinematics/_chain.cpp, compiled_chain.CompiledChain, kinematics mode
"compiled") against pytorch-kinematics, Pinocchio and PyBullet, its Kinematics against the torch path and
finite differences, when Robot uses it, and its input checks."""

from __future__ import annotations

import pickle
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from stess_torch.errors import ConfigError, InputError
from stess_torch.robot import Robot
from stess_torch.robot.kinematics import Kinematics
from stess_torch.robot.kinematics.compiled_chain import CompiledChain, load_extension
from stess_torch.robot.kinematics.compiled_kinematics import CompiledKinematics
from stess_torch.robot.kinematics.pinocchio_chain import PinocchioChain, pinocchio_available
from stess_torch.robot.urdf import build_chain_quietly

sys.path.insert(0, str(Path(__file__).parent))
from conftest import require_compiled_chain, require_compiled_clearance  # noqa: E402
from test_robot import ROBOTS, YUMI_URDF, BulletArm, fd_jacobian, load, random_q  # noqa: E402

require_compiled_chain()   # CI builds it (pip install -e .): there this module runs, or fails

TOL = 1e-12
needs_pinocchio = pytest.mark.skipif(not pinocchio_available(),
                                     reason="the 'fast' extra (package pin) is not installed")


@pytest.fixture(scope="module")
def robots():
    """name -> (torch robot, compiled robot); ROBOTS: the known robots and yumi_finger, YuMi's chain down to a
    finger, whose last joint is prismatic."""
    return {name: (load(name).use_kinematics("torch"), load(name).use_kinematics("compiled")) for name in ROBOTS}


def toy_urdf(tmp_path) -> Path:
    """A chain with unaligned revolute (one unnormalised) and prismatic axes, rpy offsets and a fixed joint.
    The prismatic axes are unit vectors: PyBullet moves a prismatic joint along its axis as written."""
    def link(name):
        return (f'<link name="{name}"><inertial><origin xyz="0.01 0.02 0.03"/><mass value="1"/>'
                f'<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>')

    def joint(name, kind, parent, child, xyz, rpy, axis):
        lim = '<limit lower="-0.3" upper="0.4" effort="1" velocity="3"/>' if kind != "fixed" else ""
        return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
                f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{lim}</joint>')

    urdf = tmp_path / "toy.urdf"
    urdf.write_text('<robot name="toy">' + "".join(link(n) for n in "abcdef")
                    + joint("j1", "revolute", "a", "b", "0 0 0.2", "0.1 0.2 0.3", "0.3 -0.5 0.8")
                    + joint("j2", "prismatic", "b", "c", "0.1 0 0.3", "0.3 -0.2 0.1", "0.6 0.8 0")
                    + joint("j3", "fixed", "c", "d", "0 0.05 0.1", "0 1.2 0", "0 0 1")
                    + joint("j4", "revolute", "d", "e", "0 0.25 0", "1.5707963267948966 0 0", "0 -1 0")
                    + joint("j5", "prismatic", "e", "f", "0.02 0 0.05", "0 0 0.7", "0 0.6 -0.8")
                    + "</robot>")
    return urdf


def toy_robot(tmp_path) -> Robot:
    spheres = {"c": [((0.0, 0.0, 0.05), 0.03)], "e": [((0.02, 0.0, 0.1), 0.02)], "f": [((0.0, 0.01, 0.0), 0.01)]}
    return Robot.from_urdf(toy_urdf(tmp_path), end_link="f", tcp_offset=(0.05, 0.0, 0.1), collision_spheres=spheres)


def kinematics_checks(robot, B):
    """name -> fn(kin): every output of the Kinematics API."""
    idx = torch.randint(0, len(robot.collision_spheres), (B, 3), generator=torch.Generator().manual_seed(2))
    checks = {"ee_position": lambda k: k.ee_position(), "ee_jacobian": lambda k: k.ee_jacobian(),
              "sphere_centers": lambda k: k.sphere_centers(), "sphere_jacobians": lambda k: k.sphere_jacobians(),
              "chosen sphere_jacobians": lambda k: k.sphere_jacobians(idx)}
    for link in robot.link_names:
        checks[f"transform {link}"] = lambda k, lk=link: k.transform(lk)
        checks[f"position {link}"] = lambda k, lk=link: k.position(lk, [0.01, -0.02, 0.03])
        checks[f"point_jacobian {link}"] = lambda k, lk=link: k.point_jacobian(lk, [0.01, -0.02, 0.03])
        checks[f"axis_jacobian {link}"] = lambda k, lk=link: k.axis_jacobian(lk, [0.0, 0.6, 0.8])
    return checks


def assert_same_kinematics(ref_robot, fast_robot, q):
    ref, fast = ref_robot.kinematics(q), fast_robot.kinematics(q)
    assert type(ref) is Kinematics and type(fast) is CompiledKinematics
    for what, fn in kinematics_checks(ref_robot, len(q)).items():
        a, b = fn(ref), fn(fast)
        assert a.shape == b.shape and b.dtype == torch.float64, what
        assert (a - b).abs().max().item() <= TOL, what


# ---- frames ----------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("B", [1, 5, 1024])
def test_frames_equal_pytorch_kinematics(robots, name, B):
    robot = robots[name][0]
    q = random_q(robot, B, seed=B)
    ref = robot.tables.chain.forward_kinematics_tensor(q).numpy()
    out = CompiledChain(robot.tables).frames(q.numpy())
    assert out.shape == ref.shape == (len(robot.link_names), B, 4, 4) and out.dtype == np.float64
    assert np.abs(out - ref).max() <= TOL
    assert (out[..., 3, :] == [0.0, 0.0, 0.0, 1.0]).all()


@needs_pinocchio
@pytest.mark.parametrize("name", ROBOTS)
def test_frames_equal_pinocchio(robots, name):
    robot = robots[name][0]
    q = random_q(robot, 5, seed=7).numpy()
    assert np.abs(CompiledChain(robot.tables).frames(q) - PinocchioChain(robot.tables).frames(q)).max() <= TOL


def test_frames_match_pybullet(robots):
    robot = robots["yumi_finger"][1]   # the one known chain with a prismatic joint
    import pybullet as p

    cid = p.connect(p.DIRECT)
    try:
        arm = BulletArm(robot, cid)
        q = random_q(robot, 5, seed=11)
        kin = robot.kinematics(q)
        assert type(kin) is CompiledKinematics
        for b in range(len(q)):
            arm.set(q[b])
            for link in robot.link_names:   # PyBullet keeps link poses in ~float32
                assert np.abs(kin.transform(link)[b].numpy() - arm.frame(link)).max() < 1e-6, link
    finally:
        p.disconnect(cid)


def test_prismatic_joints_and_unaligned_axes(tmp_path):
    robot = toy_robot(tmp_path).use_kinematics("torch")
    assert robot.tables.axis_column is None and not robot.tables.all_revolute   # the general Jacobian branches
    fast = toy_robot(tmp_path).use_kinematics("compiled")
    q = random_q(robot, 6, seed=5)
    ref = robot.tables.chain.forward_kinematics_tensor(q).numpy()
    assert np.abs(CompiledChain(robot.tables).frames(q.numpy()) - ref).max() <= TOL
    assert_same_kinematics(robot, fast, q)
    if pinocchio_available():   # an independent implementation of unaligned joints
        # pytorch-kinematics 0.10 keeps the axes normalised in float32 (norms 1 +- 2e-8), which the C++ takes
        # as they are, while PinocchioChain normalises them again in float64: fed those, the two agree.
        c = robot.tables.chain
        axes = c.axes.numpy() / np.linalg.norm(c.axes.numpy(), axis=1, keepdims=True)
        assert np.abs(np.linalg.norm(c.axes.numpy(), axis=1) - 1).max() > 1e-9   # else this proves nothing new
        chain = load_extension().Chain(np.ascontiguousarray(c._static_offsets.numpy()), c._direct_parent_idx.numpy(),
                                       c.joint_type_indices.numpy(), c._joint_indices_clamped.numpy(), axes)
        pin = PinocchioChain(robot.tables).frames(q.numpy())
        assert np.abs(chain.frames(q.numpy()) - pin).max() <= TOL
        assert np.abs(pin - ref).max() < 1e-7
    import pybullet as p

    cid = p.connect(p.DIRECT)
    try:
        arm = BulletArm(fast, cid)
        kin = fast.kinematics(q)
        for b in range(len(q)):
            arm.set(q[b])
            for link in "bcdef":
                assert np.abs(kin.transform(link)[b].numpy() - arm.frame(link)).max() < 1e-6, link
    finally:
        p.disconnect(cid)


def test_a_tree_chain_equals_pytorch_kinematics():
    """Robot chains are serial; the C++ takes any tree whose parents come first (pytorch-kinematics' order):
    YuMi's whole URDF, both fingers branching off the gripper."""
    full = build_chain_quietly(YUMI_URDF.read_text()).to(dtype=torch.float64)
    parents = full._direct_parent_idx.tolist()
    assert len(set(parents)) < len(parents)   # a frame with two children: a tree
    n = len(full.get_joint_parameter_names())
    q = torch.rand(7, n, generator=torch.Generator().manual_seed(3), dtype=torch.float64) * 2 - 1
    ext = load_extension()
    chain = ext.Chain(*(np.ascontiguousarray(t.numpy(), dtype=d) for t, d in (
        (full._static_offsets, np.float64), (full._direct_parent_idx, np.int64), (full.joint_type_indices, np.int64),
        (full._joint_indices_clamped, np.int64), (full.axes, np.float64))))
    assert (chain.num_frames, chain.num_joints) == (len(parents), n)
    assert np.abs(chain.frames(q.numpy()) - full.forward_kinematics_tensor(q).numpy()).max() <= TOL


# ---- the Kinematics API in mode "compiled" ---------------------------------------------------

@pytest.mark.parametrize("name", ROBOTS)
def test_compiled_kinematics_equal_the_torch_path(robots, name):
    ref_robot, fast_robot = robots[name]
    assert_same_kinematics(ref_robot, fast_robot, random_q(ref_robot, 6, seed=1))


def test_unbatched_q_gives_unbatched_outputs(robots):
    ref_robot, fast_robot = robots["yumi_right"]
    q = random_q(ref_robot, 3, seed=4)
    n, S = ref_robot.n_dof, len(ref_robot.collision_spheres)
    one, ref = fast_robot.kinematics(q[1]), ref_robot.kinematics(q[1])
    assert type(one) is CompiledKinematics
    assert one.ee_jacobian().shape == (3, n) and one.sphere_jacobians().shape == (S, 3, n)
    assert one.transform(ref_robot.ee_link).shape == (4, 4)
    for what, fn in kinematics_checks(ref_robot, 1).items():
        if what != "chosen sphere_jacobians":   # its (B,k) index has no unbatched form
            assert (fn(one) - fn(ref)).abs().max().item() <= TOL, what


@pytest.mark.parametrize("name", ["yumi_right", "yumi_finger"])
def test_jacobians_match_central_differences(robots, name):
    robot = robots[name][1]
    q = random_q(robot, 4, seed=8)
    kin = robot.kinematics(q)
    assert type(kin) is CompiledKinematics
    link = robot.link_names[-2]
    for what, ana, fn in [
        ("ee", kin.ee_jacobian(), lambda x: robot.kinematics(x).ee_position()),
        ("point", kin.point_jacobian(link, [0.02, 0.01, -0.03]),
         lambda x: robot.kinematics(x).position(link, [0.02, 0.01, -0.03])),
        ("axis", kin.axis_jacobian(link, [0.6, 0.0, 0.8]), lambda x: robot.kinematics(x).axis(link, [0.6, 0.0, 0.8])),
        ("spheres", kin.sphere_jacobians(), lambda x: robot.kinematics(x).sphere_centers()),
    ]:
        assert (ana - fd_jacobian(fn, q)).abs().max().item() < 1e-8, what


# ---- when Robot uses it ----------------------------------------------------------------------

def test_compiled_mode_dispatch():
    robot = Robot.load("yumi_right").use_kinematics("compiled", max_batch=4)
    q = random_q(robot, 5, seed=3)
    assert type(robot.kinematics(q[:4])) is CompiledKinematics          # B = max_batch
    assert isinstance(robot._compiled_chain, CompiledChain) and robot._pinocchio is None   # no Pinocchio
    assert type(robot.kinematics(q)) is Kinematics                       # B > max_batch: pytorch-kinematics
    qg = q[:1].clone().requires_grad_(True)
    kin = robot.kinematics(qg)                                           # gradients: pytorch-kinematics
    assert type(kin) is Kinematics
    kin.ee_position().sum().backward()
    assert qg.grad is not None and torch.isfinite(qg.grad).all()
    with torch.no_grad():                                                # no gradient wanted: compiled
        assert type(robot.kinematics(qg)) is CompiledKinematics
    assert type(robot.kinematics(q[:4].float())) is CompiledKinematics    # q is cast to the robot's float64
    # a pickled robot (worker processes) builds its chain again; a copy keeps the mode
    again = pickle.loads(pickle.dumps(robot))
    assert again._compiled_chain is None and type(again.kinematics(q[:1])) is CompiledKinematics
    assert robot.to()._kinematics_args() == ("compiled", 4, False)
    # a float32 robot (or one off the CPU) stays on pytorch-kinematics, as "auto" does
    low = robot.to(dtype=torch.float32)
    kin = low.kinematics(q[:1].float())
    assert type(kin) is Kinematics and kin.ee_position().dtype == torch.float32 and low._compiled_chain is None
    assert type(robot.use_kinematics("torch").kinematics(q[:1])) is Kinematics


def test_the_other_modes_keep_their_chains_bit_for_bit():
    robot = Robot.load("panda")
    q = random_q(robot, 3, seed=6)
    assert robot.kinematics_mode == "compiled"   # the default where it is built; "torch" is the reference
    robot.use_kinematics("torch")
    assert torch.equal(robot.kinematics(q)._frames, robot.tables.chain.forward_kinematics_tensor(q))
    if pinocchio_available():
        for mode in ("auto", "pinocchio"):
            kin = robot.use_kinematics(mode).kinematics(q)
            assert isinstance(robot._pinocchio, PinocchioChain) and robot._compiled_chain is None
            assert np.array_equal(kin._frames_np, PinocchioChain(robot.tables).frames(q.numpy())), mode


def test_compiled_rows_on_the_compiled_chain():
    require_compiled_clearance()
    from stess_torch.geometry import Box
    from stess_torch.tasks.clearance import SphereClearance

    ref = Robot.load("yumi_right").use_kinematics("torch")
    fast = Robot.load("yumi_right").use_kinematics("compiled", compiled_rows=True)
    q = random_q(ref, 3, seed=12)
    task = SphereClearance.for_robot(ref, [Box([0.4, -0.2, 0.2], [0.1, 0.1, 0.1])])
    kin = fast.kinematics(q)
    assert type(kin) is CompiledKinematics and kin.compiled_rows
    a, b = task.compute(ref.kinematics(q)), task.compute(kin)
    assert (a.e - b.e).abs().max().item() <= TOL and (a.J - b.J).abs().max().item() <= TOL


def test_config_selects_the_compiled_chain():
    from stess_torch.runs.config import compose_config
    from stess_torch.runs.factories import use_config_kinematics

    cfg = compose_config(["exp=reach3d_avoid", "robot.kinematics=compiled", "robot.max_batch=16",
                          "robot.compiled_rows=true"])
    robot = use_config_kinematics(Robot.load("yumi_right"), cfg.robot)
    assert robot._kinematics_args() == ("compiled", 16, True)
    kin = robot.kinematics(random_q(robot, 16, seed=5))
    assert type(kin) is CompiledKinematics and kin.compiled_rows and isinstance(robot._compiled_chain, CompiledChain)
    assert type(robot.kinematics(random_q(robot, 17, seed=5))) is Kinematics


# ---- bad input ---------------------------------------------------------------------------------

def test_bad_q_is_an_error_naming_q(robots):
    ref_robot, robot = robots["iiwa"]
    chain = CompiledChain(ref_robot.tables)
    q = random_q(ref_robot, 3, seed=2).numpy()
    for bad, what in [(q[0], r"\(B, 7\).*shape \(7,\)"), (q[:, :6], "shape \\(3, 6\\)"),
                      (q.astype(np.float32), "float32"), (q.astype(np.int64), "int64")]:
        with pytest.raises(InputError, match=rf"argument 'q': .*{what}"):
            chain.frames(bad)
    for value in (np.nan, np.inf, -np.inf):
        bad = q.copy()
        bad[2, 4] = value
        with pytest.raises(InputError, match=r"argument 'q': entry \(2, 4\) is .*finite"):
            chain.frames(bad)
        with pytest.raises(InputError, match="argument 'q'"):
            robot.kinematics(torch.from_numpy(bad))
    # a strided view is copied, not refused
    wide = np.repeat(q, 2, axis=1)[:, ::2]
    assert not wide.flags.c_contiguous and np.array_equal(chain.frames(wide), chain.frames(q))
    with pytest.raises(InputError, match=r"q: expected shape \(7,\) or \(B, 7\)"):
        robot.kinematics(torch.zeros(2, 6, dtype=torch.float64))


def raw_chain(F=3, n=2):
    """Arrays of a serial chain of F frames, the last n prismatic along x."""
    offsets = np.tile(np.eye(4), (F, 1, 1))
    parents = np.arange(-1, F - 1, dtype=np.int64)
    kinds = np.array([0] * (F - n) + [2] * n, dtype=np.int64)
    joints = np.array([0] * (F - n) + list(range(n)), dtype=np.int64)
    axes = np.tile([1.0, 0.0, 0.0], (n, 1))
    return dict(offsets=offsets, parents=parents, kinds=kinds, joints=joints, axes=axes)


def test_bad_chain_arrays_are_errors_naming_the_argument():
    ext = load_extension()
    ext.Chain(**raw_chain())   # the good one
    turned = np.tile(np.eye(4), (3, 1, 1))
    turned[1, :3, :3] *= 1.01
    shifted = np.tile(np.eye(4), (3, 1, 1))
    shifted[2, 3, 0] = 0.5
    nan = np.tile(np.eye(4), (3, 1, 1))
    nan[0, 0, 3] = np.nan
    cases = [("offsets", np.zeros((3, 3, 4)), r"\(F,4,4\)"),
             ("offsets", np.tile(np.eye(4), (3, 1, 1)).astype(np.float32), "float32"),
             ("offsets", np.asfortranarray(np.tile(np.eye(4), (3, 1, 1))), "not C-contiguous"),
             ("offsets", turned, "frame 1: the rotation block is not orthonormal"),
             ("offsets", shifted, "frame 2: the bottom row"), ("offsets", nan, "frame 0 has a non-finite entry"),
             ("parents", np.array([-1, 1, 1]), "frame 1 has parent 1"),
             ("parents", np.array([-1, 0, 5]), "frame 2 has parent 5"),
             ("parents", np.array([-1, 0, 1], dtype=np.int32), "int64"), ("parents", np.array([-1, 0]), r"\(F,\)"),
             ("kinds", np.array([0, 3, 2]), "frame 1 has joint type 3"),
             ("joints", np.array([0, 2, 1]), "frame 1 is driven by joint 2"),
             ("joints", np.array([0, -1, 1]), "frame 1 is driven by joint -1"),
             ("axes", np.array([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0]]), "joint 1 has an axis of norm 1.414"),
             ("axes", np.array([[1.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]), "joint 1 has a non-finite axis"),
             ("axes", np.ones((2, 2)), r"\(n,3\)")]
    for arg, value, what in cases:
        with pytest.raises(ValueError, match=rf"argument '{arg}': .*{what}"):
            ext.Chain(**{**raw_chain(), arg: value})


def test_finite_q_that_overflows_the_frames_is_an_error_not_nan():
    chain = load_extension().Chain(**raw_chain())
    ok = chain.frames(np.array([[1e307, 1e307]]))
    assert np.isfinite(ok).all() and ok[2, 0, 0, 3] == 2e307
    with pytest.raises(ValueError, match="argument 'q': the frames of batch element 1 overflow"):
        chain.frames(np.array([[1.0, 2.0], [1.5e308, 1.5e308]]))


def test_missing_extension_is_an_input_error_saying_how_to_build_it(monkeypatch):
    from stess_torch.runs.config import compose_config
    from stess_torch.runs.factories import use_config_kinematics

    robot = Robot.load("iiwa").use_kinematics("compiled")
    # the import fails as without the build
    monkeypatch.setitem(sys.modules, "stess_torch.robot.kinematics._chain", None)
    with pytest.raises(InputError, match=r"kinematics='compiled' needs the C\+\+ extension "
                                         r"stess_torch\.robot\.kinematics\._chain.*build_ext --inplace"):
        Robot.load("iiwa").use_kinematics("compiled")
    with pytest.raises(InputError, match="build_ext"):   # a worker that unpickles it without the build
        pickle.loads(pickle.dumps(robot)).kinematics(robot.q_home)
    with pytest.raises(ConfigError, match=r"robot.kinematics='compiled'.*needs the C\+\+ extension"):
        use_config_kinematics(Robot.load("iiwa"),
                              compose_config(["exp=reach3d_avoid", "robot.kinematics=compiled"]).robot)
    assert type(Robot.load("iiwa").use_kinematics("auto").kinematics(robot.q_home)) in (Kinematics, CompiledKinematics)
