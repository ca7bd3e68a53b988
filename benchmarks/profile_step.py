"""Where the microseconds of one control step go, at B=1 (docs/scale.md, "Performance").

    python benchmarks/profile_step.py [--steps 400] [--rounds 5] [--reference] [--one-call]

The step of separate pieces on the default (fastest available) paths, or with ``--reference`` the
reference path (pytorch-kinematics, the torch rows, the Python level loop); ``--kinematics``,
``--compiled-rows`` and ``--compiled`` pick each part.

The step of an Exp 2 roll-out (kinematic sim): FK and Jacobians, the task rows of each
level (joint limits, plate clearance, the RBF policy's reach), the cascade (ProxSuite),
the integration. Each part is timed with perf_counter in the step itself (medians over
``steps`` steps, pooled over ``rounds``), not under cProfile, whose per-call overhead would
inflate the Python-heavy parts; ``--cprofile`` prints cProfile's top functions as well.
``--one-call`` (with ``--compiled``) times the step as one C++ call (solver.one_call=true,
hierarchy/compiled_step.py): it has no parts to time apart, only "whole step" and "integrate".
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from stess_torch.experiments.reach import build_reach  # noqa: E402
from stess_torch.hierarchy.task_hierarchy import stack_level  # noqa: E402
from stess_torch.policies.rbf import RBFPolicy  # noqa: E402
from stess_torch.robot import Robot  # noqa: E402
from stess_torch.runs.config import compose_config  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--cprofile", action="store_true")
    ap.add_argument("--wall", action="store_true", help="wall time (default: this process's CPU time, "
                    "which other users of a shared machine do not inflate)")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--kinematics", default="fastest", choices=["fastest", "torch", "auto", "pinocchio", "compiled"],
                    help="Robot.use_kinematics: the fastest available (default), pytorch-kinematics (torch) or "
                         "a compiled FK (auto, pinocchio: Pinocchio's; compiled: the C++ chain, _chain.cpp)")
    switch = {"auto": "auto", "true": True, "false": False}
    ap.add_argument("--compiled-rows", default="auto", choices=switch,
                    help="the end-effector and clearance rows in C++ on the frames (robot.compiled_rows)")
    ap.add_argument("--compiled", default="auto", choices=switch,
                    help="the cascade's level loop in C++ (ProxsuiteBackend(compiled=...), solver.compiled)")
    ap.add_argument("--reference", action="store_true",
                    help="the reference path: --kinematics torch --compiled-rows false --compiled false")
    ap.add_argument("--one-call", action="store_true",
                    help="the whole step as one C++ call (solver.one_call=true; needs the compiled loop)")
    args = ap.parse_args(argv)
    if args.reference:
        args.kinematics, args.compiled_rows, args.compiled = "torch", "false", "false"
    args.compiled_rows, args.compiled = switch[args.compiled_rows], switch[args.compiled]
    torch.set_num_threads(1)
    cfg = compose_config(["exp=reach3d_avoid", "sim=kinematic"])
    robot = Robot.load("yumi_right").use_kinematics(args.kinematics, compiled_rows=args.compiled_rows)
    setup = build_reach(cfg.exp, robot, solver={"backend": "proxsuite", "compiled": args.compiled})
    h = setup.hierarchy
    policy = RBFPolicy(setup.kernel_centers.to(torch.float64), setup.out_dim)
    with torch.no_grad():   # a small non-zero policy, so the reach level moves the arm
        policy.set_flat(0.01 * torch.randn(policy.n_params, generator=torch.Generator().manual_seed(0),
                                            dtype=torch.float64))
    # Timed on its own as well; it runs inside the "move" task's compute.
    h.task("move").dynamics.set_policy(lambda x: timed("policy (inside task move)", policy, x))
    dt = float(cfg.sim.dt)
    parts: dict[str, list] = {}
    clock = time.perf_counter if args.wall else time.process_time

    def timed(name, fn, *a):
        t0 = clock()
        out = fn(*a)
        parts.setdefault(name, []).append(clock() - t0)
        return out

    # Inside the cascade: the backend's level loop, its ProxSuite calls and their checks
    # (with --compiled the C++ loop does all of it: backend.solve only).
    backend = h.solver.backend
    inner = [] if backend.compiled else [
        ("solve_reduced", "cascade: ProxSuite levels (pack, solve, checks, polish)"),
        ("_polish", "cascade: polish"), ("_complementary", "cascade: complementarity check")]
    for attr, label in [("solve", "cascade: level loop (backend.solve)"), *inner]:
        fn = getattr(backend, attr)
        setattr(backend, attr, (lambda f, lab: lambda *a: timed(lab, f, *a))(fn, label))

    one_call = None
    if args.one_call:
        from stess_torch.hierarchy.compiled_step import plan_step

        h.solver.one_call = True
        slot = h.task("move").dynamics
        slot.set_policy(policy)
        one_call = plan_step(h, slot, policy, policy.weights)

    def step(q):
        t_all = clock()
        if one_call is not None:
            sol = one_call.step(q)
            q = timed("integrate", lambda: q + dt * sol.qdot)
            parts.setdefault("whole step", []).append(clock() - t_all)
            return q
        kin = timed("fk", robot.kinematics, q)
        levels = []
        for lvl in h.levels:
            A, lo, hi = [], [], []
            for t in lvl:
                rows, lower, upper = timed(f"task {t.name}", t.compute, kin)
                A.append(rows.J), lo.append(lower), hi.append(upper)
            levels.append(timed("level build", stack_level, lvl, A, lo, hi))
        sol = timed("cascade", h.solver.solve, levels)
        q = timed("integrate", lambda: q + dt * sol.qdot)
        parts.setdefault("whole step", []).append(clock() - t_all)
        return q

    def run():
        q = setup.q0.unsqueeze(0).clone()
        with torch.inference_mode():
            for _ in range(args.steps):
                q = step(q)

    for _ in range(args.rounds):
        h.solver.reset()
        run()
    # Per step: mean over steps of the per-step sums would need step ids; medians of calls are
    # per call, so the parts that run at most once a step are given as medians over the steps
    # they ran in, with how often they ran.
    n_steps = args.steps * args.rounds
    med = {k: float(np.median(v) * 1e6) for k, v in parts.items()}
    calls_per_step = {k: len(v) / n_steps for k, v in parts.items()}
    task_names = [k for k in med if k.startswith("task ")]
    if "level build" in med:   # absent with --one-call
        med["level build"] *= len(h.levels)   # per step, not per level
    med["sum of top-level parts"] = sum(v for k, v in med.items() if k == "fk" or k.startswith("task ")
                                        or k in ("level build", "cascade", "integrate"))
    out = {"B": 1, "kinematics": robot.kinematics_mode, "compiled": backend.compiled,
           "compiled_rows": robot.compiled_rows, "one_call": args.one_call,
           "steps": args.steps, "rounds": args.rounds, "clock": "wall" if args.wall else "cpu",
           "median_us": med, "calls_per_step": calls_per_step,
           "tasks": task_names, "levels_rows": [sum(t.compute(robot.kinematics(setup.q0[None]))[0].m for t in lvl)
                                                for lvl in h.levels]}
    print(json.dumps(out, indent=1))
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    if args.cprofile:
        prof = cProfile.Profile()
        h.solver.reset()
        prof.runcall(run)
        pstats.Stats(prof).sort_stats("tottime").print_stats(25)


if __name__ == "__main__":
    main()
