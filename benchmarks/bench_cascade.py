"""Benchmark of the eq. 5 cascade (stess_torch.hierarchy) per control step.

Functions for benchmarks/bench.py:

    levels_seq = yumi_levels(T, B)                      # synthetic YuMi-sized stack
    res = bench_cascade(lambda t: levels_seq[t], T)     # -> dict of medians (µs) etc.

``python benchmarks/bench_cascade.py [--steps 300] [--batch 1 64 1024]`` runs it
on the synthetic problem and prints JSON. Times are per control step (all
levels), medians over a slowly varying sequence so warm starts count;
QP objects are built in an untimed warm-up pass over the first steps.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from stess_torch.hierarchy import CascadeSolver, Level  # noqa: E402

N_DOF = 7
N_SPHERES = 12


def yumi_levels(T: int, B: int = 1, seed: int = 0, d_safe: float = 0.05, dt: float = 0.01,
                dip: bool = False):
    """T steps of a synthetic YuMi-sized stack (a list of [Level x 3] per step).

    Level 0: joint limits, 7 double-bounded rows, A = I, bounds k(q_min - q), k(q_max - q).
    Level 1: 12 sphere-plate clearance rows nᵀJ_s q̇ >= -k(d_s - d_safe) (one-sided);
             sphere s sits on link L_s, so its row only has the first L_s joints.
             The 4 distal spheres come close to the plate: with ``dip=False`` they
             stay just outside d_safe, as the velocity damper keeps them in closed
             loop (the rows then bind only inside the reach level's QP); with
             ``dip=True`` they go below d_safe now and then, the rows push away
             and the clearance level needs its own QP (a stress case).
    Level 2: 3-row reach, equality J_ee q̇ = k(x* - x).
    Everything varies smoothly with t (warm starts matter), per batch element.
    """
    rng = np.random.default_rng(seed)
    n = N_DOF
    q_lo, q_hi = np.full(n, -2.5), np.full(n, 2.5)
    link = np.sort(rng.integers(2, n + 1, size=N_SPHERES))
    mask = (np.arange(n)[None, :] < link[:, None]).astype(float)
    J0 = rng.standard_normal((B, N_SPHERES, n)) * 0.3 * mask
    J1 = rng.standard_normal((B, N_SPHERES, n)) * 0.3 * mask
    R0 = rng.standard_normal((B, 3, n)) * 0.4
    R1 = rng.standard_normal((B, 3, n)) * 0.4
    ph = rng.uniform(0, 2 * np.pi, (B, n))
    phs = rng.uniform(0, 2 * np.pi, (B, N_SPHERES))
    distal = np.arange(N_SPHERES) >= N_SPHERES - 4
    d_min = d_safe - 0.02 if dip else d_safe + 0.002
    d_mid = np.where(distal, d_min + 0.06, 0.35)
    d_amp = np.where(distal, 0.06, 0.1)
    eye = np.broadcast_to(np.eye(n), (B, n, n)).copy()
    upper2 = np.full((B, N_SPHERES), np.inf)
    seq = []
    for t in range(T):
        s = t * dt
        q = 2.0 * np.sin(0.4 * s + ph)
        c1, s1 = np.cos(0.5 * s), np.sin(0.5 * s)
        A2 = J0 * c1 + J1 * s1
        d = d_mid + d_amp * np.sin(0.8 * s + phs)
        A3 = R0 * np.cos(0.3 * s) + R1 * np.sin(0.3 * s)
        b3 = 0.3 * np.stack([np.sin(0.5 * s + ph[:, 0]), np.cos(0.4 * s + ph[:, 1]), np.sin(0.3 * s + ph[:, 2])], -1)
        seq.append([
            Level(eye, 1.0 * (q_lo - q), 1.0 * (q_hi - q), name="joint_limits"),
            Level(A2, -1.0 * (d - d_safe), upper2, name="clearance"),
            Level(A3, b3, b3, name="reach"),
        ])
    if B == 1:   # unbatched, as a single arm would call it
        seq = [[Level(lvl.A_np[0], lvl.lower_np[0], lvl.upper_np[0], name=lvl.name) for lvl in step]
               for step in seq]
    return seq


def time_solver(solver: CascadeSolver, levels_fn, steps: int, warmup: int = 5, cpu: bool = False):
    """Per-step times (µs) of ``solver.solve(levels_fn(t))``, plus the solutions.

    Wall-clock by default; ``cpu=True`` uses this process's CPU time (all threads),
    which time taken by other users of a shared machine does not inflate.
    The first ``warmup`` steps run untimed (they build the QP objects)."""
    clock = time.process_time if cpu else time.perf_counter
    for t in range(min(warmup, steps)):
        solver.solve(levels_fn(t))
    solver.reset()
    for t in range(min(warmup, steps)):
        solver.solve(levels_fn(t))
    times, sols = [], []
    for t in range(steps):
        levels = levels_fn(t)
        t0 = clock()
        sol = solver.solve(levels)
        times.append(clock() - t0)
        sols.append(sol)
    return np.asarray(times) * 1e6, sols


def _stacked(levels):
    A = np.ascontiguousarray(np.concatenate([lvl.A_np[0] for lvl in levels]))
    lo = np.concatenate([lvl.lower_np[0] for lvl in levels])
    hi = np.concatenate([lvl.upper_np[0] for lvl in levels])
    bp = np.cumsum([lvl.m for lvl in levels]).astype(np.int32)
    return A, lo, hi, bp


def hierarchy_daqp_floor(levels_seq, repeats: int = 20) -> tuple[float, list]:
    """Median µs of ONE raw ``daqp.solve`` in DAQP's hierarchical mode on the stacked
    rows of each step (unbatched, or batch element 0): no Python around it, no slacks.
    Also returns its q̇ per step. DAQP's hierarchy is the damping -> 0 limit of
    eq. 5, not eq. 5 (see daqp_backend), so it is a speed floor only."""
    import daqp
    ts, qs = [], []
    for levels in levels_seq:
        A, lo, hi, bp = _stacked(levels)
        H, f = np.eye(A.shape[1]), np.zeros(A.shape[1])
        for _ in range(repeats):
            sense = np.zeros(len(lo), dtype=np.int32)
            t0 = time.perf_counter()
            x, _, _, _ = daqp.solve(H, f, A, hi, lo, sense, break_points=bp)
            ts.append(time.perf_counter() - t0)
        qs.append(x)
    return float(np.median(ts) * 1e6), qs


def _max_diff(sols_a, sols_b) -> float:
    d = 0.0
    for a, b in zip(sols_a, sols_b, strict=True):
        d = max(d, float((a.qdot - b.qdot).abs().max()))
        for wa, wb in zip(a.slacks, b.slacks, strict=True):
            d = max(d, float((wa - wb).abs().max()))
    return d


# Labels that name a backend with options: timed like a backend of their own.
VARIANTS = {"proxsuite_compiled": ("proxsuite", {"compiled": True}),   # the C++ level loop (_cascade.cpp)
            "proxsuite": ("proxsuite", {"compiled": False})}          # the Python loop (the default is the C++)


def compiled_available() -> bool:
    """Whether the C++ cascade (stess_torch.hierarchy.backends._cascade) is built."""
    try:
        from stess_torch.hierarchy.backends import _cascade  # noqa: F401
    except ImportError:
        return False
    return True


def bench_cascade(levels_fn, steps: int, backends=("proxsuite", "daqp", "naive"), damping: float = 1e-4,
                  naive_steps: int | None = None, solver_options: dict | None = None, rounds: int = 3) -> dict:
    """Time each backend on ``levels_fn(t)``, t < steps (one batch size).

    Returns medians in µs per step over ``rounds`` interleaved runs
    (``cascade_<backend>_us``; ``_round_medians_us`` and ``_p90_us`` show the spread,
    ``_cpu_us`` is the median CPU time, immune to other users of the machine),
    ``steps_per_s_<backend>`` (arm-steps/s: B / median), the fraction of steps in which each
    level ran a QP (``qp_fraction_<backend>``), the largest q̇/slack difference to the first
    backend (``agree_<backend>``), and
    ``hierarchy_daqp_us`` (the raw floor). ``naive_steps`` caps the naive run;
    ``solver_options`` maps a backend name to extra CascadeSolver keywords.
    """
    first = levels_fn(0)
    B = first[0].batch_size
    out: dict = {"B": B, "steps": steps, "rows_per_level": [lvl.m for lvl in first], "rounds": rounds}
    times = {name: [] for name in backends}
    sols, cpu = {}, {}
    # Rounds interleave the backends so that load from other users of the machine
    # lands on all of them alike; the medians pool every round's steps.
    for r in range(rounds):
        for name in backends:
            n_steps = min(steps, naive_steps) if (name == "naive" and naive_steps) else steps
            backend, variant = VARIANTS.get(name, (name, {}))
            solver = CascadeSolver(backend, damping=damping, **variant, **(solver_options or {}).get(name, {}))
            t, s = time_solver(solver, levels_fn, n_steps)
            times[name].append(t)
            sols.setdefault(name, s)
            if r == 0:
                cpu[name] = float(np.median(time_solver(solver, levels_fn, n_steps, cpu=True)[0]))
    ref_sols = sols[backends[0]]
    for name in backends:
        t = np.concatenate(times[name])
        med = float(np.median(t))
        out[f"cascade_{name}_us"] = med
        out[f"cascade_{name}_round_medians_us"] = [float(np.median(x)) for x in times[name]]
        out[f"cascade_{name}_cpu_us"] = cpu[name]   # median CPU time per step (all threads)
        out[f"cascade_{name}_p90_us"] = float(np.percentile(t, 90))
        out[f"steps_per_s_{name}"] = B / med * 1e6
        out[f"qp_fraction_{name}"] = [float(np.mean([x.info[p].solved.mean() for x in sols[name]]))
                                      for p in range(len(first))]
        if name != backends[0]:   # over the steps both ran (a capped naive run has fewer)
            n = min(len(ref_sols), len(sols[name]))
            out[f"agree_{name}"] = _max_diff(ref_sols[:n], sols[name][:n])
    n_floor = min(steps, 50)
    out["hierarchy_daqp_us"], q_h = hierarchy_daqp_floor([levels_fn(t) for t in range(n_floor)])
    # how far DAQP's own hierarchy lands from eq. 5 (it drops the per-level damping)
    n = min(len(q_h), len(ref_sols))
    out["hierarchy_daqp_vs_cascade_max_dq"] = float(max(
        np.abs(q - (s.qdot if s.qdot.ndim == 1 else s.qdot[0]).numpy()).max()
        for q, s in zip(q_h[:n], ref_sols[:n], strict=True)))
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 64, 1024])
    ap.add_argument("--naive-steps", type=int, default=None, help="cap the naive run (slow for big B)")
    ap.add_argument("--dip", action="store_true", help="stress case: clearance rows violated at q̇=0 at times")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved repetitions per backend")
    args = ap.parse_args(argv)
    results = {}
    for B in args.batch:
        steps = args.steps if B <= 64 else max(20, args.steps // 10)
        seq = yumi_levels(steps, B, dip=args.dip)
        naive_cap = args.naive_steps or (steps if B == 1 else max(5, steps // 10))
        res = bench_cascade(lambda t, seq=seq: seq[t], steps, naive_steps=naive_cap, rounds=args.rounds)
        res["level_build_us"] = level_build_us(seq[0])
        if B == 1:   # what the design choices buy, on the same sequence
            res["variants_us"] = variants(seq)
        results[f"B={B}"] = res
        print(json.dumps({f"B={B}": res}, indent=1), flush=True)
    return results


def variants(seq, rounds: int = 3) -> dict:
    """Median µs per step of the proxsuite/daqp cascade with one design choice undone
    (rounds interleaved as in bench_cascade)."""
    cases = [("proxsuite", "proxsuite", {}),
             ("proxsuite_no_skip", "proxsuite", {"skip_satisfied": False}),
             ("proxsuite_no_guess", "proxsuite", {"guess_active_set": False}),
             ("proxsuite_no_warm_start", "proxsuite", {"warm_start": False}),
             ("proxsuite_1_thread", "proxsuite", {"num_threads": 1}),
             ("daqp", "daqp", {}),
             ("daqp_no_skip", "daqp", {"skip_satisfied": False}),
             ("daqp_no_guess", "daqp", {"guess_active_set": False}),
             ("daqp_no_warm_start", "daqp", {"warm_start": False}),
             ("daqp_slack_form", "daqp", {"formulation": "slack"})]
    times = {label: [] for label, _, _ in cases}
    for _ in range(rounds):
        for label, backend, opts in cases:
            opts = {"compiled": False, **opts} if backend == "proxsuite" else opts   # the Python loop's choices
            times[label].append(time_solver(CascadeSolver(backend, **opts), lambda t: seq[t], len(seq))[0])
    return {label: float(np.median(np.concatenate(t))) for label, t in times.items()}


def level_build_us(levels, repeats: int = 200) -> float:
    """Median µs to build (validate, convert) the Levels of one step from torch tensors."""
    import torch
    args = [(torch.from_numpy(lvl.A_np if lvl.batched else lvl.A_np[0]),
             torch.from_numpy(lvl.lower_np if lvl.batched else lvl.lower_np[0]),
             torch.from_numpy(lvl.upper_np if lvl.batched else lvl.upper_np[0])) for lvl in levels]
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        [Level(*a) for a in args]
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1e6)


if __name__ == "__main__":
    main()
