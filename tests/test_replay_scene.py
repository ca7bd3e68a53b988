"""A run directory replays exactly anywhere: scene.json rebuilds the robot and world the run had."""

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pybullet as pb
import pytest
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

import stess_torch
from stess_torch.cli.replay import load_run, replay_reach
from stess_torch.errors import InputError
from stess_torch.robot import Robot
from stess_torch.runs.run import run_experiment
from stess_torch.sim import BulletSim
from stess_torch.sim.scene import Scene
from stess_torch.sim.scene_robot import resolve_urdf

ROOT = Path(__file__).resolve().parents[1]
FINGERS = ("gripper_r_joint", "gripper_r_joint_m")
# PyBullet, exploration off (γ = 0): every roll-out is the noise-free policy a replay runs, so the
# run's recorded min clearance is the replay's own. The plate is nearest the gripper's fingers.
RUN_ARGS = ["exp=reach3d_avoid", "sim=bullet", "solver=daqp", "trials=1", "workers=1", "exp.rollouts=2",
            "exp.gamma=0", "progress=false"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bullet_run")
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        cfg = compose("config", overrides=RUN_ARGS)
    run_experiment(cfg, out)
    (out / ".hydra").mkdir()
    (out / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(cfg))   # what train.py leaves for replay
    return out


def copy_run(run_dir: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "run"
    shutil.copytree(run_dir, dst)
    return dst


def finger_positions(sim: BulletSim) -> dict[str, float]:
    """The finger joints' values as PyBullet holds them (world 0)."""
    w = sim._worlds[0]
    cid, body = w["cid"], w["robot"]
    out = {}
    for j in range(pb.getNumJoints(body, physicsClientId=cid)):
        name = pb.getJointInfo(body, j, physicsClientId=cid)[1].decode()
        if name in FINGERS:
            out[name] = pb.getJointState(body, j, physicsClientId=cid)[0]
    return out


def test_scene_json_of_a_run_round_trips_and_needs_no_checkout(run_dir):
    data = json.loads((run_dir / "scene.json").read_text())
    rob = data["robot"]
    assert rob["urdf"] == {"package": "stess_torch", "resource": "assets/yumi/yumi_right.urdf"}
    assert resolve_urdf(rob["urdf"]) == Path(stess_torch.__file__).resolve().parent / "assets/yumi/yumi_right.urdf"
    assert rob["ee_link"] == "gripper_r_tcp" and rob["off_chain_joint_positions"] == dict.fromkeys(FINGERS, 0.025)
    assert rob["base_position"] == [0.0, 0.0, 0.0] and rob["base_orientation"] == [0.0, 0.0, 0.0, 1.0]
    assert str(ROOT) not in (run_dir / "scene.json").read_text()   # nothing tied to this checkout

    scene = Scene.from_json(run_dir / "scene.json")
    robot = scene.load_robot()
    assert scene.to_dict(robot) == data
    ref = Robot.load("yumi_right")
    assert robot.joint_names == ref.joint_names and robot.ee_link == ref.ee_link
    assert robot.off_chain_joint_positions == ref.off_chain_joint_positions
    assert [(s.link, s.center.tolist(), s.radius) for s in robot.collision_spheres] == \
        [(s.link, s.center.tolist(), s.radius) for s in ref.collision_spheres]


def test_rebuilt_bullet_sim_holds_the_recorded_finger_positions(run_dir, tmp_path):
    original = Robot.load("yumi_right")
    scene = Scene.from_json(run_dir / "scene.json")
    with BulletSim(original, scene) as run_sim, \
            BulletSim(scene.load_robot(), scene, passive_positions=scene.off_chain_joint_positions) as rebuilt:
        a, b = finger_positions(run_sim), finger_positions(rebuilt)
    assert set(a) == set(FINGERS) and a == pytest.approx(dict.fromkeys(FINGERS, 0.025), abs=1e-9)
    assert b == pytest.approx(a, abs=1e-12)

    # The record, not a default, decides: another recorded opening is what the rebuilt world holds.
    data = json.loads((run_dir / "scene.json").read_text())
    data["robot"]["off_chain_joint_positions"] = dict.fromkeys(FINGERS, 0.01)
    other = Scene.from_dict(data)
    with BulletSim(other.load_robot(), other, passive_positions=other.off_chain_joint_positions) as sim:
        assert finger_positions(sim) == pytest.approx(dict.fromkeys(FINGERS, 0.01), abs=1e-9)


def test_replay_clearance_equals_the_runs_recorded_min_clearance(run_dir, tmp_path):
    run = copy_run(run_dir, tmp_path)
    recorded = json.loads((run / "summary.json").read_text())["trials"][0]
    cfg, saved = load_run(run / "trial_00")
    got = replay_reach(run / "trial_00", cfg, saved, frames_n=2)
    # Same world, same PyBullet settings, same commands: equal to rounding (observed: bit for bit).
    assert got["min_clearance"] == pytest.approx(recorded["min_clearance"], abs=1e-9)
    assert got["final_distance"] == pytest.approx(recorded["final_distance"], abs=1e-9)

    # The fingers' recorded opening matters to the plate clearance, and replay takes it from scene.json.
    data = json.loads((run / "scene.json").read_text())
    data["robot"]["off_chain_joint_positions"] = dict.fromkeys(FINGERS, 0.0)
    (run / "scene.json").write_text(json.dumps(data))
    closed = replay_reach(run / "trial_00", cfg, saved, frames_n=2)
    assert abs(closed["min_clearance"] - recorded["min_clearance"]) > 1e-3


def test_an_older_scene_json_still_replays(run_dir, tmp_path):
    run = copy_run(run_dir, tmp_path)
    data = json.loads((run / "scene.json").read_text())
    for key in ("ee_link", "tcp_offset", "off_chain_joint_positions"):
        del data["robot"][key]
    data["robot"]["urdf"] = "stess_torch/assets/yumi/yumi_right.urdf"   # the old checkout-relative form
    (run / "scene.json").write_text(json.dumps(data))
    scene = Scene.from_json(run / "scene.json")
    assert scene.off_chain_joint_positions is None and scene.ee_link is None
    assert scene.load_robot().off_chain_joint_positions == Robot.load("yumi_right").off_chain_joint_positions
    recorded = json.loads((run / "summary.json").read_text())["trials"][0]
    cfg, saved = load_run(run / "trial_00")
    assert replay_reach(run / "trial_00", cfg, saved, frames_n=2)["min_clearance"] == \
        pytest.approx(recorded["min_clearance"], abs=1e-9)


def test_pybullet_data_robots_and_a_users_own_urdf(tmp_path):
    for name, resource in (("panda", "franka_panda/panda.urdf"), ("iiwa", "kuka_iiwa/model.urdf")):
        robot = Robot.load(name)
        data = Scene(name).to_dict(robot)
        assert data["robot"]["urdf"] == {"package": "pybullet_data", "resource": resource}
        assert Scene.from_dict(data).load_robot().joint_names == robot.joint_names
    # A user's URDF outside every package: recorded by absolute path, rebuilt from it.
    urdf = tmp_path / "my_arm.urdf"
    yumi_urdf = Path(stess_torch.__file__).parent / "assets" / "yumi" / "yumi_right.urdf"
    shutil.copy(yumi_urdf, urdf)   # the URDF has no meshes to carry along
    mine = Robot.from_urdf(urdf, "gripper_r_tcp", name="my_arm", off_chain_joint_positions={"gripper_r_joint": 0.02})
    data = Scene("my_arm").to_dict(mine)
    assert data["robot"]["urdf"] == str(urdf.resolve())
    back = Scene.from_dict(data).load_robot()
    assert back.urdf_path == mine.urdf_path and back.joint_names == mine.joint_names
    assert back.off_chain_joint_positions == {"gripper_r_joint": 0.02}


def test_a_urdf_robot_with_its_own_home_and_sphere_fit_is_rebuilt_with_the_same_spheres(tmp_path):
    """A robot from a user's URDF with a q_home and fit options of its own: scene.json records both, and the
    replay's robot has the run's q_home and the same collision and static spheres (not the defaults)."""
    from dataclasses import asdict

    from stess_torch.robot.spheres import FitOptions

    urdf = Robot.load("panda").urdf_path
    home = [0.1, -0.3, 0.0, -2.0, 0.0, 1.8, 0.7]
    fit = FitOptions(max_excess=0.02)
    mine = Robot.from_urdf(urdf, "panda_hand", name="my_panda", q_home=home, sphere_fit=fit)
    default = Robot.from_urdf(urdf, "panda_hand", name="my_panda")
    data = json.loads(json.dumps(Scene("my_panda").to_dict(mine)))   # through JSON, as scene.json
    assert data["robot"]["q_home"] == home and data["robot"]["sphere_fit"] == asdict(fit)
    back = Scene.from_dict(data).load_robot()

    def spheres(r, attr):
        return [(s.link, s.center.tolist(), s.radius) for s in getattr(r, attr)]

    assert back.q_home.tolist() == home
    for attr in ("collision_spheres", "static_spheres"):
        assert spheres(back, attr) == spheres(mine, attr)
    assert spheres(default, "collision_spheres") != spheres(mine, "collision_spheres")
    assert "q_home" not in Scene("panda").to_dict(Robot.load("panda"))["robot"]   # a built-in robot brings its own


def test_bad_scene_json_entries_name_the_key(tmp_path):
    base = {"robot": {"name": "yumi_right"}, "obstacles": []}
    with pytest.raises(InputError, match=r"robot\.urdf: package 'os' is not one of \['pybullet_data', 'stess_torch'\]"):
        bad_package = {"name": "yumi_right", "urdf": {"package": "os", "resource": "x"}}
        Scene.from_dict({**base, "robot": bad_package}).load_robot()
    with pytest.raises(InputError, match=r"robot\.urdf: resource '\.\./\.\./setup\.py' must be a path inside"):
        resolve_urdf({"package": "stess_torch", "resource": "../../setup.py"})
    with pytest.raises(InputError, match=r"robot\.urdf .*no file at"):
        resolve_urdf({"package": "stess_torch", "resource": "assets/none.urdf"})
    with pytest.raises(InputError, match=r"off_chain_joint_positions\['gripper_r_joint'\] must be a finite number"):
        Scene.from_dict({**base, "robot": {"name": "yumi_right",
                                           "off_chain_joint_positions": {"gripper_r_joint": "open"}}})
    with pytest.raises(InputError, match=r"robot 'my_arm' is not built in .* needs robot\.urdf and robot\.ee_link"):
        Scene.from_dict({**base, "robot": {"name": "my_arm"}}).load_robot()
    bad = tmp_path / "scene.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match=r"scene\.json: not a readable scene\.json"):
        Scene.from_json(bad)
    bad.write_text(json.dumps({"obstacles": []}))
    with pytest.raises(InputError, match=rf"{bad}: scene\.json lacks key 'robot'"):
        Scene.from_json(bad)


def test_stess_replay_is_an_installed_entry_point():
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["stess-replay"] == "stess_torch.cli.replay:main"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-m", "stess_torch.cli.replay", "--help"], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0 and done.stdout.startswith("usage: stess-replay"), done.stdout + done.stderr


def test_replay_of_a_folder_that_is_no_trial_is_one_error_line(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "replay.py"), str(tmp_path)], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert done.returncode == 2 and len(errors) == 1 and str(tmp_path) in errors[0], done.stderr
