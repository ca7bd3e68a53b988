"""Every script in examples/ runs as a newcomer would run it, on a small budget, and prints sane figures."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# The clearance levels ask 10 mm, but their first-order dynamics (ė* = −λe) let a fast arm dip a little
# under it (Exp 2's smallest clearance over 10 trials was 7.2 mm, docs/reproduction.md); contact is 0.
# 5 mm says "kept the margin, up to that dip" and fails on any collision or a level that stopped acting.
CLEAR = 0.005
EXAMPLES = ROOT / "examples"


def run_example(name: str, *args: str) -> dict[str, str]:
    """Runs examples/<name> in a subprocess (cwd: a fresh place, not the repo); returns 'label: value' lines."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True, check=False,
                          env=env, cwd=ROOT / "tests", timeout=600)
    assert proc.returncode == 0, f"{name} failed:\n{proc.stdout}\n{proc.stderr}"
    lines = dict(line.split(": ", 1) for line in proc.stdout.splitlines() if ": " in line)
    assert lines, f"{name} printed nothing to check:\n{proc.stdout}"
    return lines


def number(text: str) -> float:
    return float(re.match(r"\s*(-?[\d.]+(?:e[-+]?\d+)?)", text).group(1))


def test_every_example_is_tested_and_documented() -> None:
    scripts = sorted(p.name for p in EXAMPLES.glob("[0-9]*.py"))
    assert len(scripts) >= 5
    for name in scripts:
        src = (EXAMPLES / name).read_text()
        assert src.startswith('"""') and "python examples/" in src.split('"""')[1], f"{name}: docstring with how to run"
        assert "hydra" not in src.lower(), f"{name} must stay Hydra-free"
        assert len(src.splitlines()) <= 110, f"{name} is longer than ~100 lines"
    tested = set(re.findall(r'"(\d\d_\w+\.py)"', Path(__file__).read_text()))
    # The sixth example (a custom learner) belongs to another change and brings its own test.
    assert {s for s in scripts if not s.startswith("06_")} <= tested, "an example without a test"


def test_01_safe_hierarchy() -> None:
    out = run_example("01_safe_hierarchy.py", "--steps", "150")
    assert number(out["smallest clearance arm-plate"]) > CLEAR
    assert number(out["largest slack of level joint_limits"]) < 1e-3
    assert number(out["largest slack of level clearance"]) < 1e-3
    assert number(out["largest slack of level reach"]) > 0.0   # the plate blocks the straight reach


@pytest.mark.skipif(importlib.util.find_spec("viser") is None,
                    reason='needs the viewer extra: pip install -e ".[viewer]"')
def test_01_safe_hierarchy_view_serves_the_demo_and_stays_clear() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = run_example("01_safe_hierarchy.py", "--view", "--seconds", "3", "--port", str(port))
    assert out["viewer"].startswith(f"http://localhost:{port}")
    assert number(out["smallest clearance arm-plate"]) > CLEAR
    assert int(re.search(r"over (\d+) steps", out["smallest clearance arm-plate"]).group(1)) > 0


@pytest.mark.parametrize("name", ["02_power_rbf_custom_task.py", "03_mlp_policy.py"])
def test_power_examples_learn_without_collision(name: str) -> None:
    out = run_example(name, "--rollouts", "20")
    # Deterministic (DAQP, seeded PoWER); 20 roll-outs raised the return 5-12x when written (0.039 -> 0.195 / 0.48).
    assert number(out["noise-free return after"]) > 1.5 * number(out["noise-free return before"])
    assert number(out["smallest clearance over all roll-outs"]) > CLEAR
    assert out["collided"].strip() == "False"


def test_04_gradient_matches_finite_difference() -> None:
    out = run_example("04_gradient_through_cascade.py")
    # The arm must be on the clearance margin, or the check would not cross an active inequality row.
    assert number(out["smallest sphere-plate clearance at q"]) < 0.012
    assert number(out["active clearance rows"]) >= 1
    analytic, finite = number(out["autograd dL/dq.v"]), number(out["central difference"])
    assert abs(finite) > 1e-3   # a real slope, not 0 against 0
    # DAQP solves to rounding (~1e-15), so the central difference's error is its truncation O(h²) plus
    # rounding ~1e-16/h = 1e-10 at h = 1e-6: 1e-5 relative leaves room and still catches a wrong active set
    # (a missed row changes the slope at order one). Measured: 2e-8.
    assert abs(analytic - finite) <= 1e-5 * abs(finite)


def test_05_gym_env_random_actions_stay_safe() -> None:
    out = run_example("05_gym_env.py", "--episodes", "2", "--steps", "60")
    assert number(out["smallest clearance over all episodes"]) > CLEAR
    assert number(out["largest safety slack"]) < 1e-3
    assert "collided True" not in " ".join(out.values())


def test_07_custom_policy_runs_resumes_and_replays_and_a_fresh_process_says_it_is_not_registered(tmp_path) -> None:
    run = tmp_path / "run"
    out = run_example("07_custom_policy.py", "--trials", "2", "--rollouts", "20", "--out", str(run))
    assert out["interrupted"].strip() == "checkpoint written True"
    assert out["policy in summary.json"].strip() == "tiny_net"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["policy"] == "tiny_net" and [t["rollouts"] for t in summary["trials"]] == [20, 20]
    assert all(not t["collided"] and t["min_clearance"] > 0 for t in summary["trials"])
    # replay (PyBullet) ends where training's noise-free roll-outs went (KinematicSim): within a few cm
    assert abs(number(out["replayed final distance"]) - number(out["trial 0"].split("final distance ")[1])) < 0.05
    for name in ("config.yaml", "returns.png", "tb", "trial_00/replay.png"):
        assert (run / name).exists(), name
    # stess-replay in a process that never registered the policy: one line naming it and how to register
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "replay.py"), str(run / "trial_00")],
                          capture_output=True, text=True, env=env, timeout=600, check=False)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "policy.name='tiny_net' is not registered in this process" in proc.stderr
    assert "stess_torch.register_policy('tiny_net', builder)" in proc.stderr
