"""Bit-identity check of closed-loop runs between two checkouts (a hot-path rewrite must not change a bit).

    python scripts/check_bitwise.py --base /path/to/baseline/checkout [--new .] [--out /tmp/bitwise]
                                    [--only NAME ...] [--rerun-base]

Runs each case below with scripts/train.py of both checkouts (each in its own process, its own
package first on sys.path), on the reference path (``REFERENCE``: the fast paths are the defaults
now, and equal the reference to ~1e-12, not bit for bit; a checkout from before they were has
these switches as its defaults) and compares summary.json (less its timing fields) with ==, and every
array of every trial's rollouts.npz and every tensor of its policy.pt with np.array_equal
(NaNs equal where both are NaN). The baseline's runs are kept under OUT/base and reused unless
--rerun-base. Exit status 1 if any case differs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

CASES = {
    "avoid_daqp": ["exp=reach3d_avoid", "sim=kinematic", "trials=2", "exp.rollouts=30", "solver=daqp"],
    "avoid_proxsuite": ["exp=reach3d_avoid", "sim=kinematic", "trials=2", "exp.rollouts=30"],
    "avoid_auto": ["exp=reach3d_avoid", "sim=kinematic", "trials=2", "exp.rollouts=30", "robot.kinematics=auto"],
    "avoid_auto_daqp": ["exp=reach3d_avoid", "sim=kinematic", "trials=2", "exp.rollouts=30",
                        "robot.kinematics=auto", "solver=daqp"],
    "plane": ["exp=reach2d_plane", "sim=kinematic", "trials=2", "exp.rollouts=30"],
    "plane_auto": ["exp=reach2d_plane", "sim=kinematic", "trials=2", "exp.rollouts=30", "robot.kinematics=auto"],
    "grasp_box": ["exp=grasp_box", "sim=bullet", "trials=1", "exp.rollouts=10"],   # grasps need PyBullet
    "gradient": ["exp=reach3d_avoid", "sim=kinematic", "trials=1", "exp.rollouts=6", "learner=gradient"],
    "panda": ["exp=reach3d_avoid", "sim=kinematic", "trials=1", "exp.rollouts=20", "robot=panda"],
}
# The reference path: pytorch-kinematics' FK (or Pinocchio's, "auto") with the torch rows; ProxSuite's level
# loop in Python (DAQP, solver=daqp or a grasp experiment's, has no other and takes no such key).
REFERENCE = ["robot.kinematics=torch", "robot.compiled_rows=false"]
PYTHON_LOOP = "+solver.compiled=false"


def reference_args(args: list[str]) -> list[str]:
    """A case's overrides on the reference path: its own robot.kinematics (auto) wins over torch."""
    ref = [a for a in REFERENCE if not any(c.split("=")[0] == a.split("=")[0] for c in args)]
    daqp = "solver=daqp" in args or any(a.startswith("exp=grasp") for a in args)
    return [*ref, *args] + ([] if daqp else [PYTHON_LOOP])
TIMING_KEYS = {"wall_time_s"}


def run_case(root: Path, args: list[str], out: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(root), OMP_NUM_THREADS="1")
    cmd = [sys.executable, str(root / "scripts" / "train.py"), *reference_args(args), "workers=1", "progress=false",
           "checkpoint=false", f"hydra.run.dir={out}"]
    t0 = time.time()
    p = subprocess.run(cmd, env=env, cwd=root, capture_output=True, text=True)
    if p.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}")
    print(f"  ran {root.name}: {time.time() - t0:.1f} s", flush=True)


def strip(obj):
    if isinstance(obj, dict):
        return {k: strip(v) for k, v in obj.items() if k not in TIMING_KEYS}
    if isinstance(obj, list):
        return [strip(v) for v in obj]
    return obj


def same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    return bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))


def compare(base: Path, new: Path) -> list[str]:
    import torch
    bad = []
    if strip(json.loads((base / "summary.json").read_text())) != strip(json.loads((new / "summary.json").read_text())):
        bad.append("summary.json")
    trials = sorted(p.name for p in base.glob("trial_*"))
    if trials != sorted(p.name for p in new.glob("trial_*")):
        bad.append(f"trial dirs {trials}")
    n_arrays = 0
    for t in trials:
        a, b = np.load(base / t / "rollouts.npz"), np.load(new / t / "rollouts.npz")
        if sorted(a.files) != sorted(b.files):
            bad.append(f"{t}/rollouts.npz keys")
        for k in a.files:
            n_arrays += 1
            if k not in b.files or not same(a[k], b[k]):
                bad.append(f"{t}/rollouts.npz:{k}")
        pa, pb = base / t / "policy.pt", new / t / "policy.pt"
        if pa.exists():
            sa, sb = torch.load(pa, weights_only=False), torch.load(pb, weights_only=False)
            flat_a, flat_b = _tensors(sa), _tensors(sb)
            if flat_a.keys() != flat_b.keys():
                bad.append(f"{t}/policy.pt keys")
            for k in flat_a:
                n_arrays += 1
                if k in flat_b and not same(flat_a[k], flat_b[k]):
                    bad.append(f"{t}/policy.pt:{k}")
    print(f"  compared summary.json and {n_arrays} arrays over {len(trials)} trials", flush=True)
    return bad


def _tensors(obj, prefix=""):
    import torch
    out = {}
    if isinstance(obj, torch.Tensor):
        out[prefix] = obj.detach().cpu().numpy()
    elif isinstance(obj, dict):
        for k, v in obj.items():
            out.update(_tensors(v, f"{prefix}/{k}"))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            out.update(_tensors(v, f"{prefix}/{i}"))
    elif isinstance(obj, (int, float, bool, str)) or obj is None:
        out[prefix] = np.asarray(obj if obj is not None else "None")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", type=Path, required=True)
    ap.add_argument("--new", type=Path, default=Path(__file__).resolve().parents[1])
    ap.add_argument("--out", type=Path, default=Path("/tmp/bitwise"))
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--rerun-base", action="store_true")
    a = ap.parse_args(argv)
    failed = []
    for name, args in CASES.items():
        if a.only and name not in a.only:
            continue
        print(f"{name}: {' '.join(args)}", flush=True)
        b, n = a.out / "base" / name, a.out / "new" / name
        if a.rerun_base or not (b / "summary.json").exists():
            run_case(a.base.resolve(), args, b)
        run_case(a.new.resolve(), args, n)
        bad = compare(b, n)
        print(f"  {'IDENTICAL' if not bad else 'DIFFERS: ' + ', '.join(bad[:10])}", flush=True)
        if bad:
            failed.append(name)
    print("all identical" if not failed else f"differ: {failed}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
