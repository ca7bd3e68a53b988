"""The chain's frames: PinocchioChain vs the C++ chain (CompiledChain), and robot.kinematics(q) in modes
auto vs compiled (docs/scale.md, "Performance").

    python benchmarks/bench_chain.py [--robot yumi_right] [--rounds 31] [--json out.json]

Each variant is timed ``rounds`` times, the variants interleaved within a round (their order
rotating) so that a load spike on a shared machine falls on all of them; each time is the
mean of a block of calls sized to ~2 ms, and the table gives the median over rounds (µs per
call, wall clock). "kinematics + jacobians" adds what a control step asks of the kinematics:
ee_position, ee_jacobian, sphere_centers, sphere_jacobians.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from stess_torch.robot import Robot  # noqa: E402
from stess_torch.robot.kinematics.compiled_chain import CompiledChain  # noqa: E402
from stess_torch.robot.kinematics.pinocchio_chain import PinocchioChain  # noqa: E402


def block_time(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def bench(variants: dict, rounds: int) -> dict[str, float]:
    sizes = {}
    for name, fn in variants.items():   # warm up and size a block to ~2 ms
        fn()
        sizes[name] = max(1, int(2e-3 / max(block_time(fn, 3), 1e-7)))
    times: dict[str, list] = {k: [] for k in variants}
    names = list(variants)
    for r in range(rounds):
        for name in names[r % len(names):] + names[:r % len(names)]:
            times[name].append(block_time(variants[name], sizes[name]))
    return {k: float(np.median(v) * 1e6) for k, v in times.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default="yumi_right")
    ap.add_argument("--rounds", type=int, default=31)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    robot = Robot.load(args.robot)
    pin, cpp = PinocchioChain(robot.tables), CompiledChain(robot.tables)
    gen = torch.Generator().manual_seed(0)
    out = {"robot": args.robot, "frames": len(robot.link_names), "load_before": os.getloadavg(), "us": {}}

    qs = {B: (robot.q_lower + (robot.q_upper - robot.q_lower) * torch.rand(B, robot.n_dof, generator=gen,
                                                                          dtype=torch.float64)) for B in (1, 10, 1024)}
    for B, q in qs.items():
        qn = q.numpy()
        assert np.abs(pin.frames(qn) - cpp.frames(qn)).max() < 1e-12
        rounds = args.rounds if B < 1024 else max(5, args.rounds // 3)
        out["us"][f"frames B={B}"] = bench({"PinocchioChain.frames": lambda qn=qn: pin.frames(qn),
                                            "CompiledChain.frames": lambda qn=qn: cpp.frames(qn)}, rounds)

    robots = {m: Robot.load(args.robot).use_kinematics(m, max_batch=16) for m in ("auto", "compiled")}

    def step_kin(r, q):
        kin = r.kinematics(q)
        kin.ee_position(), kin.ee_jacobian(), kin.sphere_centers(), kin.sphere_jacobians()

    with torch.inference_mode():
        for B in (1, 10):
            q = qs[10][:B].clone()
            out["us"][f"robot.kinematics B={B}"] = bench(
                {f"mode {m}": (lambda r=r, q=q: r.kinematics(q)) for m, r in robots.items()}, args.rounds)
            out["us"][f"kinematics + jacobians B={B}"] = bench(
                {f"mode {m}": (lambda r=r, q=q: step_kin(r, q)) for m, r in robots.items()}, args.rounds)
    out["load_after"] = os.getloadavg()
    print(json.dumps(out, indent=1))
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
