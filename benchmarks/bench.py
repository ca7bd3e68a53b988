"""Benchmarks of a control step on the YuMi stack, as medians, with the machine noted.

    python benchmarks/bench.py [--json FILE] [--steps 300] [--quick] [--peers-only] [--env]

"ours" and the unsuffixed figures are the reference path (pytorch-kinematics, the torch rows, the
Python level loop: robot.kinematics=torch +solver.compiled=false); the suffixed ones the compiled
paths, which are the defaults (ours_chain_compiled_rows: the default step).

The stack (docs/scale.md, "Performance"): level 1 joint limits (+ velocity
limits), level 2 clearance of the arm's spheres from a plate, level 3 a 3-row
reach, recorded along a closed-loop reach past the plate so that the rows change
smoothly from step to step as they do in control (warm starts count).

Figures (µs per control step unless noted):
  fk_jac_us             FK of every link + all sphere and end-effector Jacobians (B=1)
  cascade_<backend>_us  the eq. 5 cascade on the recorded rows: proxsuite (reused,
                        warm-started QPs), daqp (level by level), naive (every QP
                        rebuilt from scratch through qpsolvers each step, as HiQP does)
  hierarchy_daqp_us     one raw call of DAQP's own hierarchical solve on the same rows (the floor)
  polish_us             the ProxSuite cascade on the recorded rows with and without the polish of
                        every answer at its active set (repeatability, proxsuite_backend.py _polish),
                        interleaved rounds: {"polished", "unpolished", "cost"} (medians, µs per step)
  step_us_b1            a whole control step at B=1: FK, tasks, cascade, integration
  fk_jac_us_auto, step_us_b1_auto   the same with robot.kinematics=auto (Pinocchio FK, when installed);
                        the peer rounds time it too ("ours_auto")
  cascade_proxsuite_compiled_us, step_us_b1_compiled, cascade_b16   the same with the cascade's level
                        loop in C++ (+solver.compiled=true, when built); the peer rounds time it as
                        "ours_compiled" and, with Pinocchio, "ours_auto_compiled" (both; with the C++
                        clearance and end-effector rows too, robot.compiled_rows=true: "ours_auto_compiled_rows"),
                        and at B=1024 (with the C++ rows on pytorch-kinematics' frames: "ours_compiled_rows_B1024");
                        with the C++ chain's FK too (robot.kinematics=compiled): "ours_chain_compiled_rows", at
                        B=1024 with robot.max_batch=1024 (pytorch-kinematics stays the default there);
                        those pieces as one C++ call a step (solver.one_call=true): "ours_one_call", at
                        B=1024 serial and on every core ("ours_one_call_<cores>threads")
  peers                 the same step by pink (+ DAQP) and mink on the same arm (benchmarks/bench_peers.py:
                        the task sets, what each lacks), in interleaved rounds with ours from the same
                        start: {"step_us": medians, "round_medians_us", "setup", "skipped": reasons};
                        ratios step_us_b1_ours_over_<peer> and arm_steps_per_s_B<max>_ours_over_<peer>_B1
                        (our batched arm-steps/s against the peer's single-arm loop, same rounds)
  steps_per_s           arm control steps per second, batched, {backend: {B: value}}; the
                        B=max / B=1 ratios come from interleaved rounds (batching_ratio_rounds)
  kin_policy_per_s      batched FK (+ sphere centres, end-effector Jacobian) and RBF policy
                        evaluations per second, {device: {B: value}}: CPU at B=4096, and with a
                        CUDA GPU, the GPU at B=4096 and 65,536 with the CPU figure of the same run
  table1_s              with --table1 SIMS: wall seconds of scripts/reproduce_reach.py sim=SIM
  workers_s             with --workers SIM: wall seconds of a short Exp 2 run (trials=4, 60 roll-outs)
  --env                 only the RL envs' env-steps/s: the vector env at B = 1 ... 4096 (default and fast=True)
                        beside the single env and Gymnasium's SyncVectorEnv (benchmarks/bench_env.py)
                        with workers=1 and with one worker per core, in interleaved rounds
  self_collision_us     with --self-collision: a whole control step of the Exp 2 stack on the Panda
                        (build_reach, geometry placed for it, the move slot driven straight at the target)
                        with and without the SelfClearance level (DAQP), at B=1 and B=64, in interleaved
                        rounds: {"step_us": {"B1": {"on", "off", "on_over_off"}, "B64": ...}, "round_medians_us"}
Ratios against the baselines measured in the same run are reported beside them
(``ratios``; ``targets`` says which of the control step's targets are met).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

# Before any OpenMP runtime starts (ProxSuite's solve_in_parallel): with the default policy its
# idle threads spin, and on a loaded machine a B=1 ProxSuite step measured after a B=1024 one
# takes several times longer (docs/scale.md, "Measuring"). Override from outside.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from bench_cascade import bench_cascade, compiled_available, time_solver

from stess_torch.errors import InputError
from stess_torch.geometry import Box, axis_rotation
from stess_torch.hierarchy import CascadeSolver, Level
from stess_torch.hierarchy.compiled_step import plan_step
from stess_torch.hierarchy.task_hierarchy import TaskHierarchy
from stess_torch.policies.kernels import grid_for_count
from stess_torch.policies.rbf import RBFPolicy
from stess_torch.robot import Robot
from stess_torch.tasks import FirstOrder, PointPosition, Task, safety_tasks

TARGET = [0.46, -0.20, 0.12]
DT = 0.01


def bench_plate() -> Box:
    # The demo's plate: tilted so that the reach slides along it (examples/01_safe_hierarchy.py).
    return Box([0.413, -0.256, 0.231], [0.07, 0.07, 0.004], axis_rotation("z", 50.0) @ axis_rotation("x", 23.0))


def yumi_stack(robot, solver: str | dict):
    if solver == "proxsuite":   # the reference: the Python level loop (the default is the C++ one)
        solver = {"backend": "proxsuite", "compiled": False}
    plate = bench_plate()
    return TaskHierarchy(robot, [
        *safety_tasks(robot, {"plate": plate}, clearance_rows=8, clearance_name="avoid_plate"),
        Task("reach", PointPosition(TARGET), FirstOrder(2.0)),
    ], solver=solver)


def median_us(fn, repeats: int, warmup: int = 5, cpu: bool = False) -> float:
    """Median µs of fn(); ``cpu``: this process's CPU time instead of wall time (what other
    users of a shared machine do not inflate)."""
    clock = time.process_time if cpu else time.perf_counter
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        ts.append(clock() - t0)
    return float(np.median(ts) * 1e6)


def record_levels(robot, steps: int, B: int = 1) -> list[list[Level]]:
    """The stack's rows along a closed-loop reach past the plate (B copies, slightly spread)."""
    h = yumi_stack(robot, "proxsuite")
    gen = torch.Generator().manual_seed(0)
    q = robot.q_home + 0.02 * torch.randn(B, robot.n_dof, generator=gen, dtype=torch.float64) * (B > 1)
    seq = []
    with torch.inference_mode():
        for _ in range(steps):
            kin = robot.kinematics(q)
            levels = []
            for lvl in h.levels:
                rows, lo, hi = lvl[0].compute(kin)
                levels.append(Level(rows.J, lo, hi))
            seq.append(levels)
            q = q + DT * h.solver.solve(levels).qdot
    return seq


def polish_cost(levels, steps: int, rounds: int) -> dict:
    """Median µs per step of the ProxSuite cascade with and without the polish, interleaved rounds."""
    times = {"polished": [], "unpolished": []}
    for _ in range(rounds):
        for label in times:
            solver = CascadeSolver("proxsuite", polish=label == "polished", compiled=False)
            times[label].append(time_solver(solver, lambda t: levels[t], steps)[0])
    out = {k: float(np.median(np.concatenate(v))) for k, v in times.items()}
    out["cost"] = out["polished"] - out["unpolished"]
    return out


def peer_rounds(robot, steps: int, rounds: int, big: int | None) -> dict:
    """Medians (µs) of one control step, ours (ProxSuite, B=1) against pink and mink, interleaved.

    Every round starts each from q_home and times ``steps`` steps, so all see the same stretch
    of the reach and the same machine load; with ``big``, each round also times our batched
    step at B=big (arm-steps/s). A peer that cannot be set up is skipped with the reason."""
    import importlib.metadata as md

    import bench_peers

    fast = fast_robot(robot)

    def ours(rob=robot, solver="proxsuite"):
        h = yumi_stack(rob, solver)
        state = {"q": rob.q_home.unsqueeze(0).clone()}
        # solver.one_call=true: the whole step in one C++ call (hierarchy/compiled_step.py)
        at = plan_step(h).step if isinstance(solver, dict) and solver.get("one_call") is True else h.step

        def step():
            state["q"] = state["q"] + DT * at(state["q"]).qdot
        return step, {}

    makers = {"ours": ours,
              "pink": lambda: bench_peers.setup_pink(robot, TARGET, DT),
              "mink": lambda: bench_peers.setup_mink(robot, TARGET, bench_plate(), DT)}
    out: dict = {"skipped": {}, "setup": {}, "versions": {}}
    compiled = compiled_available()
    c_solver = {"backend": "proxsuite", "compiled": True}
    ours_variants = {"ours": ours}
    if compiled:   # the cascade's level loop in C++ (+solver.compiled=true)
        ours_variants["ours_compiled"] = lambda: ours(robot, c_solver)
    else:
        out["skipped"]["ours_compiled"] = "the C++ extension is not built (python setup.py build_ext --inplace)"
    if fast is not None:   # the same step with robot.kinematics=auto (Pinocchio FK at B=1)
        ours_variants["ours_auto"] = lambda: ours(fast)
        if compiled:   # both: compiled FK and the compiled level loop
            ours_variants["ours_auto_compiled"] = lambda: ours(fast, c_solver)
            if rows_compiled_available():   # and the clearance rows in C++ on Pinocchio's frames
                fastest = robot.to().use_kinematics("auto", compiled_rows=True)
                ours_variants["ours_auto_compiled_rows"] = lambda: ours(fastest, c_solver)
            else:
                out["skipped"]["ours_auto_compiled_rows"] = ("the C++ clearance rows are not built "
                                                             "(python setup.py build_ext --inplace)")
    else:
        out["skipped"]["ours_auto"] = "Pinocchio is not installed (pip install -e .[fast])"
    # the C++ chain in place of Pinocchio (robot.kinematics=compiled), with the C++ rows and level loop
    chain_robot = None
    if compiled and rows_compiled_available():
        try:
            chain_robot = robot.to().use_kinematics("compiled", compiled_rows=True)
        except InputError as e:   # _chain not built, or a checkout from before it
            out["skipped"]["ours_chain_compiled_rows"] = str(e)
    if chain_robot is not None:
        ours_variants["ours_chain_compiled_rows"] = lambda: ours(chain_robot, c_solver)
        # the same pieces in one C++ call a step (solver.one_call=true)
        ours_variants["ours_one_call"] = lambda: ours(chain_robot, {**c_solver, "one_call": True})
    makers = {**ours_variants, **{k: v for k, v in makers.items() if k != "ours"}}
    for name in ("pink", "mink"):
        try:
            _, info = makers[name]()
        except Exception as e:   # not installed, or the model does not load: say why, go on without it
            out["skipped"][name] = f"{type(e).__name__}: {e}"
            del makers[name]
            continue
        out["setup"][name] = {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                              for k, v in info.items() if k != "state"}
        dists = {"pink": ("pin-pink", "pin", "daqp"), "mink": ("mink", "mujoco", "daqp")}[name]
        out["versions"][name] = {d: md.version(d) for d in dists}
    times: dict[str, list] = {name: [] for name in makers}
    cpu: dict[str, list] = {name: [] for name in makers}
    # At B=big: one thread (the C++ loop serial), and every core of the machine (torch's threads and/or
    # the C++ loop's, which splits the batch in fixed chunks: the same answers, ProxsuiteBackend).
    cores = os.cpu_count() or 1
    # and with the C++ clearance/end-effector rows on pytorch-kinematics' frames (robot.compiled_rows=true)
    rows_robot = None
    if compiled and rows_compiled_available():
        try:
            rows_robot = robot.to().use_kinematics("torch", compiled_rows=True)
        except InputError as e:   # a checkout from before they acted on pytorch-kinematics' frames
            out["skipped"][f"ours_compiled_rows_B{big}"] = str(e)
    # (name, robot, solver, torch threads) of each B=big figure, timed in this order every round.
    # Serial ProxSuite in the Python loop: after a solve_in_parallel, B=1 steps in this process took 3x
    # the wall time (its OpenMP threads; 800 -> 260 steps/s, CPU time unchanged), which would spoil the
    # next round's B=1 figure. Serial and parallel are close at B=1024 here.
    big_variants = []
    if big:
        big_variants.append(("ours", robot, {"backend": "proxsuite", "num_threads": 1, "compiled": False}, 1))
        if compiled:
            serial, parallel = {**c_solver, "num_threads": 1}, {**c_solver, "num_threads": cores}
            big_variants.append(("ours_compiled", robot, serial, 1))
            if cores > 1:
                big_variants.append((f"ours_compiled_{cores}threads", robot, parallel, cores))
            if rows_robot is not None:
                big_variants.append(("ours_compiled_rows", rows_robot, serial, 1))
                if cores > 1:
                    big_variants.append((f"ours_compiled_rows_{cores}threads", rows_robot, parallel, cores))
                    # torch on one thread, the C++ loop on every core: torch's threads did not pay at B=1024 here
                    big_variants.append((f"ours_compiled_rows_loop{cores}threads", rows_robot, parallel, 1))
            else:
                out["skipped"].setdefault(f"ours_compiled_rows_B{big}", "the C++ clearance rows are not built "
                                          "(python setup.py build_ext --inplace)")
            if chain_robot is not None:   # the C++ chain's FK at B=big too (robot.max_batch=big); not the default
                big_variants.append(("ours_chain_compiled_rows",
                                     robot.to().use_kinematics("compiled", max_batch=big, compiled_rows=True),
                                     serial, 1))
                big_variants.append(("ours_one_call", chain_robot, {**serial, "one_call": True}, 1))
                if cores > 1:   # the one-call step splits the batch over the C++ loop's threads
                    big_variants.append((f"ours_one_call_{cores}threads", chain_robot,
                                         {**parallel, "one_call": True}, 1))
    for name, *_ in big_variants:
        times[f"{name}_B{big}_arm_steps_per_s"] = []
    with torch.inference_mode():
        for _ in range(rounds):
            for name, make in makers.items():
                step, _ = make()
                times[name].append(median_us(step, steps))
                step, _ = make()
                cpu[name].append(median_us(step, steps, cpu=True))
            for name, rob, solver, threads in big_variants:
                times[f"{name}_B{big}_arm_steps_per_s"].append(whole_step_rate(rob, solver, big, 10, threads=threads))
    out["round_medians_us"] = times
    out["step_us"] = {k: float(np.median(v)) for k, v in times.items()}
    out["round_medians_cpu_us"] = cpu
    out["step_cpu_us"] = {k: float(np.median(v)) for k, v in cpu.items()}
    return out


def peer_ratios(peers: dict, big: int | None) -> dict:
    """Ours over pink's and mink's B=1 step (µs, wall and CPU), and our arm-steps/s at B=big over their
    single-arm steps/s, each from the same interleaved rounds (peer_rounds)."""
    ratios = {}
    cores = os.cpu_count() or 1
    for name in ("pink", "mink"):
        if name not in peers["step_us"]:
            continue
        for ours_name in ("ours", "ours_auto", "ours_compiled", "ours_auto_compiled", "ours_auto_compiled_rows",
                          "ours_chain_compiled_rows", "ours_one_call"):
            if ours_name in peers["step_us"]:
                ratios[f"step_us_b1_{ours_name}_over_{name}"] = peers["step_us"][ours_name] / peers["step_us"][name]
                ratios[f"step_cpu_us_b1_{ours_name}_over_{name}"] = (peers["step_cpu_us"][ours_name]
                                                                    / peers["step_cpu_us"][name])
        if big:
            for ours_name in ("ours", "ours_compiled", f"ours_compiled_{cores}threads", "ours_compiled_rows",
                              f"ours_compiled_rows_{cores}threads", f"ours_compiled_rows_loop{cores}threads",
                              "ours_chain_compiled_rows", "ours_one_call", f"ours_one_call_{cores}threads"):
                key = f"{ours_name}_B{big}_arm_steps_per_s"
                if key in peers["step_us"]:
                    ratios[f"arm_steps_per_s_B{big}_{ours_name}_over_{name}_B1"] = \
                        peers["step_us"][key] / (1e6 / peers["step_us"][name])
    return ratios


def peer_targets(peers: dict, ratios: dict) -> dict:
    """The control step's targets (B = 1 step, parity with pink and mink) for the variants that were measured."""
    targets = {}
    for name, us in peers["step_us"].items():
        if name.startswith("ours") and "arm_steps" not in name:
            targets[f"peers.step_us.{name} <= 250"] = us <= 250
    for key, ratio in ratios.items():
        if key.startswith("arm_steps_per_s_B1024_") and key.endswith("_over_pink_B1"):
            targets[f"{key} >= 10"] = ratio >= 10
    return targets


def rows_compiled_available() -> bool:
    """Whether the C++ clearance rows (stess_torch.robot.kinematics._clearance) are built."""
    try:
        from stess_torch.robot.kinematics import _clearance  # noqa: F401
    except ImportError:
        return False
    return True


def fast_robot(robot):
    """A copy of ``robot`` with the compiled kinematics for small batches ("auto"), or None without Pinocchio."""
    from stess_torch.robot.kinematics.pinocchio_chain import pinocchio_available

    return robot.to().use_kinematics("auto") if pinocchio_available() else None


def whole_step_rate(robot, solver: str | dict, B: int, steps: int, threads: int = 1) -> float:
    """Arm control steps per second: B arms through FK, tasks, cascade and integration.

    ``threads``: torch's intra-op threads for this measurement (the rest of the bench uses one).
    """
    h = yumi_stack(robot, solver)
    gen = torch.Generator().manual_seed(1)
    q0 = robot.q_home + 0.02 * torch.randn(B, robot.n_dof, generator=gen, dtype=torch.float64)
    state = {"q": q0.clone()}
    at = plan_step(h).step if isinstance(solver, dict) and solver.get("one_call") is True else h.step

    def step():
        state["q"] = state["q"] + DT * at(state["q"]).qdot

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        us = median_us(step, steps)
    finally:
        torch.set_num_threads(before)
    return B / us * 1e6


def kin_policy_rate(robot, B: int, device: str, repeats: int) -> float:
    """Arm states per second through FK, sphere centres, the end-effector Jacobian and the Exp 1 RBF policy.

    Each arm has its own parameters θ_b (B,P), as in the batched roll-outs.
    """
    dev = torch.device(device)
    rob = robot.to(device=dev)
    centers, _ = grid_for_count(torch.tensor([0.26, -0.42, 0.02], dtype=torch.float64),
                                torch.tensor([0.56, -0.10, 0.44], dtype=torch.float64), 249)
    policy = RBFPolicy(centers.to(torch.float64), 3).to(dev)
    gen = torch.Generator().manual_seed(2)
    q = (robot.q_home + 0.05 * torch.randn(B, robot.n_dof, generator=gen, dtype=torch.float64)).to(dev)
    theta = (0.01 * torch.randn(B, policy.n_params, generator=gen, dtype=torch.float64)).to(dev)

    def step():
        kin = rob.kinematics(q)
        kin.sphere_centers(), kin.ee_jacobian()
        policy.forward_flat(kin.ee_position(), theta)
        if dev.type == "cuda":
            torch.cuda.synchronize()

    with torch.inference_mode():
        us = median_us(step, repeats, warmup=2)
    return B / us * 1e6


def table1_wall(sim: str) -> float:
    """Wall seconds of the whole Table I (3 experiments x 10 trials x up to 300 roll-outs)."""
    root = Path(__file__).resolve().parents[1]
    t0 = time.perf_counter()
    subprocess.run([sys.executable, str(root / "scripts" / "reproduce_reach.py"), f"sim={sim}"], cwd=root,
                   check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def workers_walls(sim: str, rounds: int) -> dict:
    """Wall seconds of one short Exp 2 run per round with workers=1 and workers=cores, interleaved."""
    import tempfile

    from hydra import compose, initialize_config_module

    from stess_torch.runs.parallel import usable_cores
    from stess_torch.runs.run import run_experiment

    cores = usable_cores()
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        cfg = compose("config", overrides=["exp=reach3d_avoid", f"sim={sim}", "trials=4", "exp.rollouts=60",
                                           "progress=false", "checkpoint=false"])
    walls: dict[str, list[float]] = {"1": [], str(cores): []}
    for _ in range(rounds):
        for w in walls:
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                run_experiment(cfg, Path(d), workers=int(w))
                walls[w].append(time.perf_counter() - t0)
    return walls


def self_collision_rounds(steps: int, rounds: int, batches: tuple[int, ...] = (1, 64), solver: str = "daqp") -> dict:
    """Median µs of one Exp 2 control step on the Panda with the self-clearance level on and off.

    ``solver``: DAQP by default (the any-arm runs' backend); ProxSuite's many-row levels get
    primal-dual QPs (docs/scale.md, "Why ProxQP was slow there").

    Rounds interleave on/off at every B, so both sides of a ratio see the same load; each figure
    is the median over rounds of the per-round median. The move slot heads for the target at
    at most 0.2 m/s (2/s of the distance), so the rows change from step to step as in a roll-out.
    """
    from hydra import compose, initialize_config_module

    from stess_torch.experiments.reach import build_reach

    robot = Robot.load("panda").use_kinematics("torch")
    stacks = {}
    for label, flag in (("on", "true"), ("off", "false")):
        with initialize_config_module("stess_torch.conf", version_base="1.3"):
            exp = compose("config", overrides=["exp=reach3d_avoid", "robot=panda", f"exp.self_collision={flag}"]).exp
        setup = build_reach(exp, robot, solver={"backend": "proxsuite", "compiled": False} if solver == "proxsuite"
                            else solver)   # the reference loop, as yumi_stack's
        target = setup.target

        def head_for_target(x, target=target):   # 2/s towards the target, at most 0.2 m/s
            d = 2.0 * (target - x)
            return d * (0.2 / d.norm(dim=1, keepdim=True).clamp_min(0.2))

        setup.policy_slot.set_policy(head_for_target)
        stacks[label] = setup
    times: dict = {f"B{B}": {"on": [], "off": []} for B in batches}
    gen = torch.Generator().manual_seed(1)
    for _ in range(rounds):
        for B in batches:
            q0 = robot.q_home + 0.02 * torch.randn(B, robot.n_dof, generator=gen, dtype=torch.float64)
            for label, setup in stacks.items():
                state = {"q": q0.clone()}

                def step(h=setup.hierarchy, state=state):
                    state["q"] = state["q"] + DT * h(state["q"])

                # at most 1 s of motion from the start per median: a roll-out's first second
                times[f"B{B}"][label].append(median_us(step, min(100, max(10, steps // (1 + B // 64)))))
    med = {k: {label: float(np.median(v)) for label, v in per.items()} for k, per in times.items()}
    for per in med.values():
        per["on_over_off"] = per["on"] / per["off"]
    rows = {label: [[t.name for t in lvl] for lvl in st.hierarchy.levels] for label, st in stacks.items()}
    return {"robot": "panda", "solver": solver, "step_us": med, "round_medians_us": times, "rounds": rounds,
            "levels": rows}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--steps", type=int, default=300, help="timed control steps per figure")
    ap.add_argument("--quick", action="store_true", help="fewer steps and B up to 64 (a smoke run)")
    ap.add_argument("--peers-only", action="store_true",
                    help="only the interleaved rounds of our B=1 variants against pink and mink, and (unless "
                         "--quick) our B=1024 variants' arm-steps/s in the same rounds, with their ratios")
    ap.add_argument("--table1", default="", help="also time reproduce_reach.py for these sims, e.g. kinematic,bullet")
    ap.add_argument("--workers", default="", help="also time a short run with workers=1 and one per core (a sim)")
    ap.add_argument("--env", action="store_true",
                    help="only the reach envs' env-steps/s (benchmarks/bench_env.py: vector, single, SyncVectorEnv)")
    ap.add_argument("--self-collision", action="store_true",
                    help="also time the Panda's Exp 2 step with the self-clearance level on and off (B=1, 64)")
    args = ap.parse_args(argv)
    steps = 40 if args.quick else args.steps
    batches = [1, 64] if args.quick else [1, 64, 1024]
    # Small tensors: one intra-op thread is fastest, and idle spinning threads
    # make a shared machine 20x slower (see conf/config.yaml torch_threads).
    torch.set_num_threads(1)
    robot = Robot.load("yumi_right").use_kinematics("torch")   # the reference; variants make their own

    out: dict = {"machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                             "python": platform.python_version(), "torch": torch.__version__,
                             "torch_threads": torch.get_num_threads(),
                             "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY")}}
    if args.env:
        from bench_env import bench_env
        out.update(bench_env(1, 0.05, (1, 64), (1,)) if args.quick else bench_env())
        return _report(out, args.json)
    if args.peers_only:
        big = None if args.quick else 1024
        peers = out["peers"] = peer_rounds(robot, steps, 1 if args.quick else 5, big)
        out["ratios"] = peer_ratios(peers, big)
        out["targets"] = peer_targets(peers, out["ratios"])
        return _report(out, args.json)
    q = robot.q_home.unsqueeze(0)

    def fk_jac():
        kin = robot.kinematics(q)
        kin.sphere_jacobians(), kin.ee_jacobian()

    with torch.inference_mode():
        out["fk_jac_us"] = median_us(fk_jac, steps)
    fast = fast_robot(robot)
    if fast is not None:
        def fk_jac_auto():
            kin = fast.kinematics(q)
            kin.sphere_jacobians(), kin.ee_jacobian()

        with torch.inference_mode():
            out["fk_jac_us_auto"] = median_us(fk_jac_auto, steps)

    levels = record_levels(robot, steps)
    # The compiled level loop (ProxsuiteBackend(compiled=True)) beside the Python one, same sequence and rounds.
    compiled = compiled_available()
    names = ("proxsuite", "proxsuite_compiled", "daqp", "naive") if compiled else ("proxsuite", "daqp", "naive")
    cas = bench_cascade(lambda t: levels[t], steps, backends=names, naive_steps=min(steps, 100),
                        rounds=1 if args.quick else 3)
    for key in ("cascade_proxsuite_us", "cascade_daqp_us", "cascade_naive_us", "hierarchy_daqp_us",
                "agree_daqp", "agree_naive", "rows_per_level"):
        out[key] = cas[key]
    if compiled:
        out["cascade_proxsuite_compiled_us"] = cas["cascade_proxsuite_compiled_us"]
        out["agree_proxsuite_compiled"] = cas["agree_proxsuite_compiled"]
        # B = 16 (slightly spread copies of the same reach): Python loop against the compiled one.
        levels16 = record_levels(robot, steps, B=16)
        cas16 = bench_cascade(lambda t: levels16[t], steps, backends=("proxsuite", "proxsuite_compiled"),
                              rounds=1 if args.quick else 3)
        out["cascade_b16"] = {k: cas16[k] for k in ("cascade_proxsuite_us", "cascade_proxsuite_compiled_us",
                                                     "agree_proxsuite_compiled", "qp_fraction_proxsuite",
                                                     "qp_fraction_proxsuite_compiled")}
    else:
        out["cascade_proxsuite_compiled_us"] = ("skipped: the C++ extension is not built "
                                                "(python setup.py build_ext --inplace)")
    out["cascade_detail"] = {k: v for k, v in cas.items() if k not in out}
    out["polish_us"] = polish_cost(levels, steps, 1 if args.quick else 5)

    h = yumi_stack(robot, "proxsuite")
    state = {"q": robot.q_home.unsqueeze(0).clone()}

    def control_step():
        state["q"] = state["q"] + DT * h(state["q"])

    out["step_us_b1"] = median_us(control_step, steps)
    if compiled:   # the whole control step (kinematics, tasks, cascade) with the C++ level loop
        h_c = yumi_stack(robot, {"backend": "proxsuite", "compiled": True})
        state_c = {"q": robot.q_home.unsqueeze(0).clone()}

        def control_step_compiled():
            state_c["q"] = state_c["q"] + DT * h_c(state_c["q"])

        out["step_us_b1_compiled"] = median_us(control_step_compiled, steps)
    if fast is not None:
        h_fast = yumi_stack(fast, "proxsuite")
        state_fast = {"q": fast.q_home.unsqueeze(0).clone()}

        def control_step_auto():
            state_fast["q"] = state_fast["q"] + DT * h_fast(state_fast["q"])

        out["step_us_b1_auto"] = median_us(control_step_auto, steps)
    big = None if args.quick else 1024
    peers = out["peers"] = peer_rounds(robot, steps, 1 if args.quick else 5, big)
    out["steps_per_s"] = {name: {str(B): whole_step_rate(robot, name, B, max(10, steps // (1 + B // 64)))
                                 for B in batches} for name in ("proxsuite", "daqp")}
    best = max(out["steps_per_s"], key=lambda k: out["steps_per_s"][k][str(batches[-1])])
    out["ratios"] = {
        "naive_over_proxsuite": out["cascade_naive_us"] / out["cascade_proxsuite_us"],
        **({"proxsuite_over_proxsuite_compiled": out["cascade_proxsuite_us"] / out["cascade_proxsuite_compiled_us"]}
           if compiled else {}),
        "daqp_over_hierarchy_floor": out["cascade_daqp_us"] / out["hierarchy_daqp_us"],
        f"steps_per_s_B{batches[-1]}_over_B1_{best}": out["steps_per_s"][best][str(batches[-1])]
        / out["steps_per_s"][best]["1"],
    }
    out["ratios"].update(peer_ratios(peers, big))
    # The batching ratio from interleaved rounds (B=1, then B=max, repeated), so that both sides
    # of each ratio see the same load on a shared machine; the median over rounds.
    big = batches[-1]
    out["batching_ratio_rounds"] = {}
    for name in ("proxsuite", "daqp"):
        per_round = [whole_step_rate(robot, name, big, max(10, steps // (1 + big // 64)))
                     / whole_step_rate(robot, name, 1, max(10, steps // 3)) for _ in range(3 if args.quick else 5)]
        out["batching_ratio_rounds"][name] = per_round
        out["ratios"][f"steps_per_s_B{big}_over_B1_{name}"] = float(np.median(per_round))

    # Batched kinematics + policy, CPU beside the GPU when there is one.
    cuda = torch.cuda.is_available()
    kp_batches = [] if args.quick else ([4096, 65536] if cuda else [4096])
    out["kin_policy_per_s"] = {"cpu": {str(B): kin_policy_rate(robot, B, "cpu", 3 if B > 4096 else 10)
                                       for B in kp_batches}}
    if cuda:
        out["kin_policy_per_s"]["cuda"] = {str(B): kin_policy_rate(robot, B, "cuda", 20) for B in kp_batches}
        out["kin_policy_per_s"]["cuda_device"] = torch.cuda.get_device_name()
        for B in kp_batches:
            out["ratios"][f"kin_policy_B{B}_cuda_over_cpu"] = (out["kin_policy_per_s"]["cuda"][str(B)]
                                                               / out["kin_policy_per_s"]["cpu"][str(B)])
    else:
        out["kin_policy_per_s"]["cuda"] = "skipped: no CUDA device (torch.cuda.is_available() is False)"

    out["table1_s"] = {sim: table1_wall(sim) for sim in args.table1.split(",") if sim}
    if args.workers:
        walls = out["workers_s"] = {"sim": args.workers, **workers_walls(args.workers, 1 if args.quick else 3)}
        many = max((k for k in walls if k != "sim"), key=int)
        out["ratios"][f"workers_1_over_{many}"] = float(np.median(walls["1"]) / np.median(walls[many]))
    if args.self_collision:
        out["self_collision_us"] = self_collision_rounds(steps, 1 if args.quick else 5)
    targets = {}
    if "1024" in out["steps_per_s"]["proxsuite"]:
        targets["steps_per_s_B1024_over_B1_proxsuite >= 10"] = \
            out["ratios"]["steps_per_s_B1024_over_B1_proxsuite"] >= 10
    limits = {"kinematic": 180, "bullet": 600}
    for sim, wall in out["table1_s"].items():
        if sim in limits:
            targets[f"table1_{sim}_s <= {limits[sim]}"] = wall <= limits[sim]
    # The control step's targets, each for the variants that were measured.
    for key in ("cascade_proxsuite_us", "cascade_proxsuite_compiled_us"):
        if isinstance(out.get(key), float):
            targets[f"{key} <= 60"] = out[key] <= 60
    targets["daqp_over_hierarchy_floor <= 3"] = out["ratios"]["daqp_over_hierarchy_floor"] <= 3
    targets.update(peer_targets(peers, out["ratios"]))
    out["targets"] = targets
    return _report(out, args.json)


def _report(out: dict, path: Path | None) -> dict:
    text = json.dumps(out, indent=2)
    print(text)
    if path:
        path.write_text(text)
    return out


if __name__ == "__main__":
    main()
