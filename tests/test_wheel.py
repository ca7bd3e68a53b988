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
pytestmark = pytest.mark.wheel


def run(cmd, **kw):
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=300, check=False, **kw)
    assert res.returncode == 0, f"{cmd}\n{res.stdout[-2000:]}\n{res.stderr[-3000:]}"
    return res


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    # Build from a copy of what the wheel is made of: setuptools writes build/ and *.egg-info beside it.
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md"):   # setup.py: the optional C++ extensions
        shutil.copy(ROOT / name, src / name)
    shutil.copytree(ROOT / "stess_torch", src / "stess_torch", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    run([sys.executable, "-m", "pip", "wheel", src, "--no-deps", "--no-build-isolation", "-q", "-w", tmp / "dist"])
    (wheel,) = (tmp / "dist").glob("stess_torch-*.whl")

    env_dir = tmp / "venv"
    run([sys.executable, "-m", "venv", "--without-pip", env_dir])
    python = env_dir / "bin" / "python"
    # Installed while the fresh venv sees nothing else, so pip cannot touch this environment's stess_torch.
    run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", "-q", wheel])
    site = Path(run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    # This environment's own path entries (site-packages, and what its .pth files add there: proxsuite's
    # cmeel prefix), as plain lines: a plain line runs none of that directory's .pth files, so the
    # editable stess_torch's finder stays off.
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "HYDRA_FULL_ERROR")}
    probe = run([sys.executable, "-c", "import json, sys; print(json.dumps([sys.prefix, sys.path]))"],
                cwd=tmp, env=env)
    prefix, paths = json.loads(probe.stdout)
    parent = [p for p in paths if p.startswith(prefix) and Path(p).is_dir() and not Path(p).samefile(ROOT)]
    (site / "_parent_site.pth").write_text("".join(f"{p}\n" for p in parent))
    work = tmp / "elsewhere"   # cwd away from the checkout
    work.mkdir()
    env["PATH"] = f"{env_dir / 'bin'}{os.pathsep}{env['PATH']}"
    return {"dir": env_dir, "python": python, "site": site, "work": work, "env": env, "wheel": wheel}


def test_wheel_ships_the_configs_and_assets(venv):
    import zipfile

    names = set(zipfile.ZipFile(venv["wheel"]).namelist())
    for tree in ("conf", "assets"):
        for f in (ROOT / "stess_torch" / tree).rglob("*"):
            rel = f.relative_to(ROOT).as_posix()
            if f.is_file() and "__pycache__" not in rel:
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
    """setup.py compiles tasks/_clearance.cpp wherever pybind11 is (it needs no other headers); the
    installed copy's module then computes SphereClearance's rows on Pinocchio's frames."""
    import zipfile

    pytest.importorskip("pybind11", reason="no pybind11 here: the wheel is built without the C++ clearance rows")
    names = zipfile.ZipFile(venv["wheel"]).namelist()
    assert any(n.startswith("stess_torch/tasks/_clearance") and n.endswith(".so") for n in names), names
    pytest.importorskip("pinocchio", reason="compiled_rows needs Pinocchio's frames (the 'fast' extra)")
    code = ("import stess_torch.tasks._clearance as ext; from stess_torch.robot import Robot; "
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
    """setup.py compiles _chain.cpp wherever pybind11 is (it needs no other headers); the installed copy's
    module then gives the frames of kinematics mode 'compiled', equal to pytorch-kinematics' to rounding."""
    import zipfile

    pytest.importorskip("pybind11", reason="no pybind11 here: the wheel is built without the C++ chain")
    names = zipfile.ZipFile(venv["wheel"]).namelist()
    assert any(n.startswith("stess_torch/_chain") and n.endswith(".so") for n in names), names
    code = ("import torch, stess_torch._chain as ext; from stess_torch.robot import Robot; "
            "r = Robot.load('yumi_right').use_kinematics('compiled'); q = r.q_home[None]; kin = r.kinematics(q); "
            "print(ext.__file__); print(type(kin).__name__, float((kin._frames - r._chain.forward_kinematics_tensor(q))"
            ".abs().max()) <= 1e-12)")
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
                         text=True, timeout=120, check=False)
    assert bad.returncode == 2 and "error: +exp.typo=1: unknown key 'exp.typo'" in bad.stderr, bad.stderr

    if not (ROOT / "stess_torch" / "cli" / "replay.py").is_file():
        pytest.skip("stess_torch/cli/replay.py is not in this tree yet: replay step not run "
                    "(training through the installed stess-train passed)")
    run([venv["python"], "-m", "stess_torch.cli.replay", run_dir / "trial_00"], cwd=venv["work"], env=venv["env"])
