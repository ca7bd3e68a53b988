"""scripts/audit_reach.py: the mesh audit of a reach run counts what PyBullet's meshes touch."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("audit") / "run"
    subprocess.run([sys.executable, str(ROOT / "scripts" / "train.py"), "exp=reach3d_avoid", "sim=kinematic",
                    "trials=1", "exp.rollouts=2", "workers=1", "progress=false", "checkpoint=false",
                    f"hydra.run.dir={out}"], cwd=ROOT, check=True, capture_output=True, timeout=600)
    return out


def audit(run: Path) -> dict:
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "audit_reach.py"), str(run)], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads((run / "audit.json").read_text())


def test_a_safe_run_touches_nothing_and_every_stored_configuration_is_audited(run_dir):
    with np.load(run_dir / "trial_00" / "rollouts.npz") as z:
        stored = sum(int(np.isfinite(z[k]).all(axis=-1).sum()) for k in ("q", "eval_q"))
    got = audit(run_dir)
    assert got["configurations"] == stored > 0
    assert got["obstacle_contacts"] == 0 and got["self_contacts"] == 0
    assert got["min_obstacle_clearance_m"] > 0


def test_a_plate_moved_onto_the_hand_is_found(run_dir, tmp_path):
    moved = tmp_path / "moved"
    subprocess.run(["cp", "-r", str(run_dir), str(moved)], check=True)
    scene = json.loads((moved / "scene.json").read_text())
    with np.load(moved / "trial_00" / "rollouts.npz") as z:
        hand = z["ee"][0, 0].tolist()          # the end effector where the first roll-out starts
    plate = next(o for o in scene["obstacles"] if o["name"] == "plate")
    plate["position"] = hand
    (moved / "scene.json").write_text(json.dumps(scene))
    got = audit(moved)
    assert got["obstacle_contacts"] > 0 and got["min_obstacle_clearance_m"] <= 0


def test_a_folder_that_is_not_a_run_is_one_line_and_exit_2(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "audit_reach.py"), str(tmp_path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "no scene.json" in p.stderr and "Traceback" not in p.stderr
