"""The fastest available path is the default; where a C++ extension cannot be imported a run says so in one
line and runs the torch path, and an explicit request for it stays an InputError.

The extensions are made unimportable for real: ``sys.modules[name] = None`` (what an import then raises is
what a missing build raises), in this process with monkeypatch and in a fresh ``train.py`` process through a
sitecustomize shim.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from stess_torch import _extensions
from stess_torch._extensions import FAST_EXTENSIONS
from stess_torch.errors import InputError
from stess_torch.hierarchy.backends.daqp_backend import DaqpBackend
from stess_torch.hierarchy.backends.proxsuite_backend import ProxsuiteBackend
from stess_torch.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
RUN = ["exp=reach2d_plane", "sim=kinematic", "trials=1", "exp.rollouts=2", "exp.horizon_s=0.5", "workers=1",
       "progress=false", "checkpoint=false"]


@pytest.fixture
def no_extensions(monkeypatch):
    for module in FAST_EXTENSIONS:
        monkeypatch.setitem(sys.modules, module, None)
    monkeypatch.setattr(_extensions, "_warned", False)


def test_defaults_fall_back_with_one_warning(no_extensions, caplog):
    with caplog.at_level(logging.WARNING, logger="stess_torch"):
        robot = Robot.load("iiwa")
        backend = ProxsuiteBackend()
        again = Robot.load("panda").use_kinematics("fastest", compiled_rows="auto")
    assert robot._kinematics_args() == ("torch", None, False) and again._kinematics_args() == ("torch", None, False)
    assert not backend.compiled and backend._compiled is None
    lines = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(lines) == 1, lines
    assert all(m in lines[0] for m in FAST_EXTENSIONS) and "build_ext --inplace" in lines[0]
    kin = robot.kinematics(robot.q_home)   # the torch path works
    assert kin.ee_position().shape == (3,)


def test_explicit_requests_for_a_missing_extension_are_errors(no_extensions):
    with pytest.raises(InputError, match=r"compiled=True needs the C\+\+ extension .*_cascade.*build_ext"):
        ProxsuiteBackend(compiled=True)
    with pytest.raises(InputError, match=r"kinematics='compiled' needs the C\+\+ extension .*_chain"):
        Robot.load("iiwa").use_kinematics("compiled")


def test_daqp_takes_auto_and_false_and_refuses_true():
    assert "compiled" not in DaqpBackend(compiled="auto").settings
    assert "compiled" not in DaqpBackend(compiled=False).settings
    with pytest.raises(InputError, match="option of the proxsuite backend only"):
        DaqpBackend(compiled=True)


def test_bad_switch_values_are_errors():
    with pytest.raises(InputError, match=r"compiled must be true, false or 'auto'.*'fast'"):
        ProxsuiteBackend(compiled="fast")
    with pytest.raises(InputError, match=r"compiled_rows must be true, false or 'auto'"):
        Robot.load("iiwa").use_kinematics("fastest", compiled_rows="yes")


def train(tmp_path: Path, *overrides: str) -> subprocess.CompletedProcess:
    shim = tmp_path / "shim"
    shim.mkdir(exist_ok=True)
    (shim / "sitecustomize.py").write_text(
        "import sys\n" + "".join(f"sys.modules[{m!r}] = None\n" for m in FAST_EXTENSIONS))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(shim), str(ROOT)])}
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "train.py"), *RUN, *overrides,
                           f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, env=env, capture_output=True,
                          text=True)


def test_a_run_without_the_extensions_says_so_once_and_runs(tmp_path):
    p = train(tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    out = p.stdout + p.stderr
    lines = [line for line in out.splitlines() if "not built" in line]
    assert len(lines) == 1, lines
    assert all(m in lines[0] for m in FAST_EXTENSIONS)
    assert (tmp_path / "run" / "summary.json").exists()


def test_a_run_that_asks_for_a_missing_extension_fails_naming_it(tmp_path):
    p = train(tmp_path, "+solver.compiled=true")
    assert p.returncode != 0
    assert "compiled=True needs the C++ extension stess_torch.hierarchy.backends._cascade" in p.stdout + p.stderr
