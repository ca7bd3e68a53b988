"""The package works installed from a wheel, away from the checkout (select with -m wheel).

Builds a wheel of this tree, installs it with --no-deps into a fresh venv that sees this
environment's site-packages for the heavy dependencies (torch, pybullet, hydra), and runs
an environment, a short training through the stess-train script and a replay from a
folder outside the repository, with no PYTHONPATH.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# One xdist worker takes every test here (--dist loadgroup): the module-scoped wheel and editable builds
# then happen once, not once per worker.
pytestmark = [pytest.mark.wheel, pytest.mark.xdist_group("wheel")]


def run(cmd, **kw):
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=600, check=False, **kw)
    assert res.returncode == 0, f"{cmd}\n{res.stdout[-2000:]}\n{res.stderr[-3000:]}"
    return res


def copy_sources(src: Path) -> None:
    """What a wheel is built from: the metadata, setup.py (the optional C++ extensions), the package and
    the top-level conf/ that setup.py maps into it as stess_torch.conf."""
    for name in ("pyproject.toml", "setup.py", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, src / name)
    skip = shutil.ignore_patterns("__pycache__", "*.pyc", "*.so")
    for tree in ("stess_torch", "conf"):
        shutil.copytree(ROOT / tree, src / tree, ignore=skip)


def parent_site(python: Path, site: Path, tmp: Path) -> dict:
    """Let the fresh venv see this environment's heavy dependencies (torch, pybullet, hydra); returns the
    environment to run it with (no PYTHONPATH, the venv's bin first on PATH)."""
    # This environment's own path entries (site-packages, and what its .pth files add there: proxsuite's
    # cmeel prefix), as plain lines: a plain line runs none of that directory's .pth files, so the
    # editable stess_torch's finder stays off.
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "HYDRA_FULL_ERROR")}
    probe = run([sys.executable, "-c", "import json, sys; print(json.dumps([sys.prefix, sys.path]))"],
                cwd=tmp, env=env)
    prefix, paths = json.loads(probe.stdout)
    parent = [p for p in paths if p.startswith(prefix) and Path(p).is_dir() and not Path(p).samefile(ROOT)]
    (site / "_parent_site.pth").write_text("".join(f"{p}\n" for p in parent))
    env["PATH"] = f"{python.parent}{os.pathsep}{env['PATH']}"
    return env


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    # Build from a copy of what the wheel is made of: setuptools writes build/ and *.egg-info beside it.
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md"):   # setup.py: the optional C++ extensions
        shutil.copy(ROOT / name, src / name)
    copy_sources(src)
    run([sys.executable, "-m", "pip", "wheel", src, "--no-deps", "--no-build-isolation", "-q", "-w", tmp / "dist"])
    (wheel,) = (tmp / "dist").glob("stess_torch-*.whl")

    env_dir = tmp / "venv"
    run([sys.executable, "-m", "venv", "--without-pip", env_dir])
    python = env_dir / "bin" / "python"
    # Installed while the fresh venv sees nothing else, so pip cannot touch this environment's stess_torch.
    run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", "-q", wheel])
    site = Path(run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    env = parent_site(python, site, tmp)
    work = tmp / "elsewhere"   # cwd away from the checkout
    work.mkdir()
    return {"dir": env_dir, "python": python, "site": site, "work": work, "env": env, "wheel": wheel}


@pytest.fixture(scope="module")
def editable(tmp_path_factory):
    """``pip install -e`` of a copy of the checkout into a fresh venv (pure Python: the compile is the wheel
    fixture's business), used from a folder outside it."""
    tmp = tmp_path_factory.mktemp("editable")
    src = tmp / "src"
    src.mkdir()
    copy_sources(src)
    env_dir = tmp / "venv"
    run([sys.executable, "-m", "venv", "--without-pip", env_dir])
    python = env_dir / "bin" / "python"
    site = Path(run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    env = parent_site(python, site, tmp)   # first: the build runs in the fresh venv and needs setuptools
    build_env = dict(env, STESS_TORCH_BUILD_EXTENSIONS="0")
    run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index",
         "--no-build-isolation", "-q", "-e", src], cwd=tmp, env=build_env)
    work = tmp / "elsewhere"
    work.mkdir()
    return {"dir": env_dir, "python": python, "site": site, "work": work, "env": env, "src": src}


def test_wheel_ships_the_configs_and_assets(venv):
    import zipfile

    names = set(zipfile.ZipFile(venv["wheel"]).namelist())
    # the top-level conf/ lands inside the package, as stess_torch/conf/
    trees = {ROOT / "conf": "stess_torch/conf", ROOT / "stess_torch" / "assets": "stess_torch/assets"}
    for tree, inside in trees.items():
        files = [f for f in tree.rglob("*") if f.is_file() and "__pycache__" not in f.parts]
        assert files, tree
        for f in files:
            rel = f"{inside}/{f.relative_to(tree).as_posix()}"
            assert rel in names, f"{rel} is not in the wheel"


def test_wheel_carries_the_compiled_cascade_where_it_can_be_built(venv):
    """setup.py compiles backends/_cascade.cpp when this environment has pybind11 (the test extra
    brings it, and cmeel-eigen); the installed copy then solves with compiled=True."""
    import zipfile

    pytest.importorskip("pybind11", reason="no pybind11 here: the wheel is built without the C++ cascade")
    names = zipfile.ZipFile(venv["wheel"]).namelist()
    assert any(n.startswith("stess_torch/hierarchy/backends/_cascade") and n.endswith(".so") for n in names), names
    code = ("from stess_torch.hierarchy import CascadeSolver, Level; import numpy as np; "
            "s = CascadeSolver('proxsuite', compiled=True).solve([Level(np.eye(3, 7), np.zeros(3), np.ones(3) * 0)]); "
            "print(float(s.qdot.abs().max()))")
    res = run([venv["python"], "-c", code], cwd=venv["work"], env=venv["env"])
    assert float(res.stdout.strip().splitlines()[-1]) == 0.0


def test_wheel_carries_the_compiled_clearance_rows_where_they_can_be_built(venv):
    """setup.py compiles robot/kinematics/_clearance.cpp wherever pybind11 is (it needs no other headers); the
    installed copy's module then computes SphereClearance's rows on Pinocchio's frames."""
    import zipfile

    pytest.importorskip("pybind11", reason="no pybind11 here: the wheel is built without the C++ clearance rows")
    names = zipfile.ZipFile(venv["wheel"]).namelist()
    assert any(n.startswith("stess_torch/robot/kinematics/_clearance") and n.endswith(".so") for n in names), names
    pytest.importorskip("pinocchio", reason="compiled_rows needs Pinocchio's frames (the 'fast' extra)")
    code = ("import stess_torch.robot.kinematics._clearance as ext; from stess_torch.robot import Robot; "
            "from stess_torch.geometry import Box; from stess_torch.tasks.clearance import SphereClearance; "
            "r = Robot.load('yumi_right').use_kinematics('pinocchio', compiled_rows=True); "
            "rows = SphereClearance.for_robot(r, [Box([0.4, -0.2, 0.2], [0.1, 0.1, 0.1])], n_closest=4)"
            ".compute(r.kinematics(r.q_home[None])); "
            "print(ext.__file__); print(list(rows.J.shape), bool((rows.e[0, 1:] >= rows.e[0, :-1]).all()))")
    res = run([venv["python"], "-c", code], cwd=venv["work"], env=venv["env"])
    where, shape_sorted = res.stdout.strip().splitlines()[-2:]
    assert where.startswith(str(venv["site"].resolve())), where
    assert shape_sorted == "[1, 4, 7] True", shape_sorted


def test_wheel_carries_the_compiled_chain_where_it_can_be_built(venv):
    """setup.py compiles robot/kinematics/_chain.cpp wherever pybind11 is (it needs no other headers); the
    installed copy's module then gives the frames of kinematics mode 'compiled', equal to pytorch-kinematics'
    to rounding."""
    import zipfile

    pytest.importorskip("pybind11", reason="no pybind11 here: the wheel is built without the C++ chain")
    names = zipfile.ZipFile(venv["wheel"]).namelist()
    assert any(n.startswith("stess_torch/robot/kinematics/_chain") and n.endswith(".so") for n in names), names
    code = ("import torch, stess_torch.robot.kinematics._chain as ext; from stess_torch.robot import Robot; "
            "r = Robot.load('yumi_right').use_kinematics('compiled'); q = r.q_home[None]; kin = r.kinematics(q); "
            "fk = r.tables.chain.forward_kinematics_tensor(q); "
            "print(ext.__file__); print(type(kin).__name__, float((kin._frames - fk).abs().max()) <= 1e-12)")
    res = run([venv["python"], "-c", code], cwd=venv["work"], env=venv["env"])
    where, kind_equal = res.stdout.strip().splitlines()[-2:]
    assert where.startswith(str(venv["site"].resolve())), where
    assert kind_equal == "CompiledKinematics True", kind_equal


CHECK = """
import json, sys
import gymnasium as gym
import numpy as np
from importlib.resources import files
import stess_torch, stess_torch.envs
from stess_torch.robot import Robot
out = {"package": stess_torch.__file__, "conf": str(files("stess_torch.conf") / "config.yaml")}
for sim in ("kinematic", "bullet"):
    env = gym.make("stess_torch/ReachAvoid-v0", sim=sim)
    obs, _ = env.reset(seed=0)
    obs2, reward, *_ = env.step(np.full(env.action_space.shape, 0.1, dtype=np.float32))
    out[sim] = [bool(np.isfinite(obs2).all()), float(np.abs(obs2 - obs).max()), float(reward)]
    env.close()
out["yumi"] = str(env.unwrapped.robot.urdf_path)
out["panda"] = str(Robot.load("panda").urdf_path)   # pybullet_data, from the pybullet package
print(json.dumps(out))
"""


COMPOSE = """
import json
from importlib.resources import files
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf
import stess_torch
conf = files("stess_torch.conf")
groups = {g: sorted(p.name[:-5] for p in (conf / g).iterdir() if p.name.endswith(".yaml"))
          for g in ("exp", "robot", "policy", "learner", "sim", "solver")}
composed = 0
with initialize_config_module("stess_torch.conf", version_base="1.3"):
    for group, options in groups.items():
        for option in options:
            extra = ["robot.urdf=x.urdf", "robot.end_link=tool"] if (group, option) == ("robot", "urdf") else []
            cfg = compose("config", overrides=[f"{group}={option}", *extra])
            OmegaConf.to_container(cfg, resolve=False)
            composed += 1
rl = OmegaConf.create((conf / "rl.yaml").read_text())
print(json.dumps({"package": stess_torch.__file__, "conf": str(conf / "config.yaml"), "groups": groups,
                  "composed": composed, "rl": sorted(rl.keys())}))
"""


def check_every_group_composes(env: dict, where: str) -> None:
    res = run([env["python"], "-c", COMPOSE], cwd=env["work"], env=env["env"])
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["package"].startswith(where) and out["conf"].startswith(where), (out, where)
    want = {g: sorted(p.stem for p in (ROOT / "conf" / g).glob("*.yaml")) for g in out["groups"]}
    assert out["groups"] == want and out["composed"] == sum(map(len, want.values())) > 6, out
    assert out["rl"], "rl.yaml composed to nothing"


def test_every_config_group_composes_from_the_wheel(venv):
    check_every_group_composes(venv, str(venv["site"].resolve()))


def test_every_config_group_composes_from_an_editable_install(editable):
    # the editable install maps the copy's conf/ (not this checkout's) onto stess_torch.conf
    check_every_group_composes(editable, str(editable["src"].resolve()))


def test_editable_install_runs_an_env_and_stess_train_away_from_the_checkout(editable):
    res = run([editable["python"], "-c", CHECK], cwd=editable["work"], env=editable["env"])
    out = json.loads(res.stdout.strip().splitlines()[-1])
    for key in ("package", "conf", "yumi"):
        assert out[key].startswith(str(editable["src"].resolve())), (key, out[key])
    for sim in ("kinematic", "bullet"):
        finite, moved, _ = out[sim]
        assert finite and moved > 0, (sim, out[sim])
    run_dir = editable["work"] / "run"
    run([editable["dir"] / "bin" / "stess-train", "exp=reach2d_plane", "sim=kinematic", "trials=1", "exp.rollouts=16",
         "workers=1", "progress=false", f"hydra.run.dir={run_dir}"], cwd=editable["work"], env=editable["env"])
    assert json.loads((run_dir / "summary.json").read_text())["trials"][0]["rollouts"] == 16


def test_installed_package_runs_an_env_away_from_the_checkout(venv):
    res = run([venv["python"], "-c", CHECK], cwd=venv["work"], env=venv["env"])
    out = json.loads(res.stdout.strip().splitlines()[-1])
    site = str(venv["site"].resolve())
    # The wheel's copy, not the checkout's (nor the editable install this environment may have).
    for key in ("package", "conf", "yumi"):
        assert out[key].startswith(site), (key, out[key], site)
    assert Path(out["panda"]).is_file()
    for sim in ("kinematic", "bullet"):
        finite, moved, _ = out[sim]
        assert finite and moved > 0, (sim, out[sim])


def test_stess_train_and_replay_from_the_installed_package(venv):
    run_dir = venv["work"] / "run"
    script = venv["dir"] / "bin" / "stess-train"
    assert script.is_file()
    res = run([script, "exp=reach2d_plane", "sim=kinematic", "trials=1", "exp.rollouts=16", "workers=1",
               "progress=false", f"hydra.run.dir={run_dir}"], cwd=venv["work"], env=venv["env"])
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["trials"][0]["rollouts"] == 16, res.stdout[-2000:]
    assert (run_dir / "trial_00" / "rollouts.npz").is_file()
    # A typo is refused by the installed script too.
    bad = subprocess.run([str(script), "+exp.typo=1"], cwd=venv["work"], env=venv["env"], capture_output=True,
                         text=True, timeout=600, check=False)
    assert bad.returncode == 2 and "error: +exp.typo=1: unknown key 'exp.typo'" in bad.stderr, bad.stderr

    if not (ROOT / "stess_torch" / "cli" / "replay.py").is_file():
        pytest.skip("stess_torch/cli/replay.py is not in this tree yet: replay step not run "
                    "(training through the installed stess-train passed)")
    run([venv["python"], "-m", "stess_torch.cli.replay", run_dir / "trial_00"], cwd=venv["work"], env=venv["env"])
