"""A Hydra multirun through the joblib (or submitit) launcher writes one run directory per job; gather.py tables
them."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import gather  # noqa: E402  (scripts/ is not a package: importable only after the sys.path line above)


def test_multirun_sweep_and_gather(tmp_path):
    sweep = tmp_path / "sweep"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    res = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "train.py"), "-m", "exp=reach3d,reach2d_plane", "seed=0,1",
         "sim=kinematic", "trials=1", "exp.rollouts=15", "exp.horizon_s=0.1", "progress=false",
         "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={sweep}"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Joblib.Parallel(n_jobs=2" in res.stdout + res.stderr
    # One directory per job, named by its overrides (hydra.job.override_dirname).
    runs = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    jobs = sorted((o["exp"], o["seed"]) for o in (dict(kv.split("=") for kv in r.split(",")) for r in runs))
    assert jobs == [("reach2d_plane", "0"), ("reach2d_plane", "1"), ("reach3d", "0"), ("reach3d", "1")]
    for r in runs:
        assert (sweep / r / "summary.json").exists() and (sweep / r / "trial_00" / "rollouts.npz").exists()

    out = tmp_path / "table.csv"
    assert gather.main([str(sweep), "--csv", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert sorted(r["run"] for r in rows) == runs
    assert {r["exp"] for r in rows} == {"reach3d", "reach2d_plane"}
    pooled = gather.pooled(gather.collect(sweep), ["seed"])
    assert sorted((p["runs"], p["trials"], "exp=reach3d " in p["group"] + " ") for p in pooled) == [
        (2, 2, False), (2, 2, True)]
    assert all("seed=" not in p["group"] for p in pooled)


def test_submitit_sweep_runs_every_job(tmp_path):
    # submitit_local drives the same submitit machinery (pickled job, its own process, results read back)
    # as submitit_slurm on a cluster; a key that only the joblib launcher knows would break it here.
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher",
                        reason="the cluster extra is not installed: pip install -e '.[cluster]'")
    sweep = tmp_path / "sweep"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    res = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "train.py"), "-m", "hydra/launcher=submitit_local",
         "exp=reach2d_plane", "sim=kinematic", "trials=1", "exp.rollouts=16", "seed=0,1", "progress=false",
         f"hydra.sweep.dir={sweep}"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Submitit 'local' sweep output dir" in res.stdout + res.stderr
    runs = sorted(p for p in sweep.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert [r.name.split("seed=")[1].split(",")[0] for r in runs] == ["0", "1"]
    for r in runs:
        summary = json.loads((r / "summary.json").read_text())
        assert summary["trials"][0]["rollouts"] == 16
