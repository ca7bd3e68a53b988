"""Env-steps per second of the reach envs: the vector env against the single env and Gymnasium's SyncVectorEnv.

    python benchmarks/bench.py --env [--json FILE] [--quick]     (or python benchmarks/bench_env.py)

``stess_torch/ReachAvoid-v0`` (Exp 2: joint limits ▷ arm–plate clearance ▷ the action), kinematic
simulator, ProxSuite cascade, uniform random actions, autoresets included. Variants:

  single           ``gymnasium.make`` of the single env, one arm per step (the default path)
  single_fast      the same with ``fast=True`` (C++ level loop, chain, rows and self-contact check)
  sync             Gymnasium's own ``SyncVectorEnv`` of B single envs (B = 1, 64 only: it loops over them)
  vector           ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``: one batched cascade
  vector_fast      the same with ``fast=True`` (the C++ chain takes all B arms)

Each figure is the median over interleaved rounds (every variant once per round, so all see the same
load) of B·steps / wall time, a round's steps lasting at least ``--min-time`` s. ``ratio_over_single``:
each variant's median over the single env's. ``memory_per_arm_kb``: for the vector envs, the resident
memory (VmRSS) of a fresh process that built, reset and stepped the env 3 times at B = 4096, minus that
of one at B = 1, over 4095 (torch and NumPy allocate outside tracemalloc's view); ``rss_mb``: those
processes' RSS. ``load``: the 1/5/15-minute load averages before and after (a shared machine).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import stess_torch.envs  # noqa: F401  (registers the environments)

ENV_ID = "stess_torch/ReachAvoid-v0"
BATCHES = (1, 64, 256, 1024, 4096)
SYNC_BATCHES = (1, 64)


_RSS_CHILD = """
import sys, gymnasium as gym, numpy as np, torch
import stess_torch.envs
torch.set_num_threads(1)
B, fast = int(sys.argv[1]), sys.argv[2] == "1"
env = gym.make_vec("{env}", num_envs=B, vectorization_mode="vector_entry_point", fast=fast)
env.reset(seed=0)
for _ in range(3):
    env.step(np.zeros((B, 3)))
print([line.split()[1] for line in open("/proc/self/status") if line.startswith("VmRSS:")][0])
"""


def rss_mb(B: int, fast: bool) -> float:
    """VmRSS (MB) of a fresh process after building the vector env with B arms, a reset and 3 steps."""
    out = subprocess.run([sys.executable, "-c", _RSS_CHILD.format(env=ENV_ID), str(B), "1" if fast else "0"],
                         capture_output=True, text=True, check=True, timeout=600)
    return int(out.stdout.split()[-1]) / 1024.0


class _Runner:
    """One variant: its env, B, pre-drawn actions, and the steps/s of each round."""

    def __init__(self, variant: str, B: int, seed: int = 0) -> None:
        self.variant, self.B = variant, B
        fast = variant.endswith("_fast")
        if variant.startswith("single"):
            self.env: Any = gym.make(ENV_ID, fast=fast)
        elif variant == "sync":
            self.env = gym.make_vec(ENV_ID, num_envs=B, vectorization_mode="sync")
        else:
            self.env = gym.make_vec(ENV_ID, num_envs=B, vectorization_mode="vector_entry_point", fast=fast)
        self.env.reset(seed=seed)
        space = self.env.action_space
        rng = np.random.default_rng(seed)
        self.actions = [rng.uniform(space.low, space.high).astype(np.float32) for _ in range(64)]
        self._k = 0
        self._batched = not variant.startswith("single")
        self.step(3)   # warm-up: QP objects, caches, the first autoresets' code paths
        self.rates: list[float] = []

    def step(self, n: int) -> None:
        for _ in range(n):
            a = self.actions[self._k % len(self.actions)]
            self._k += 1
            if self._batched:
                self.env.step(a)
            else:
                _, _, term, trunc, _ = self.env.step(a)
                if term or trunc:
                    self.env.reset()

    def round(self, min_time: float) -> None:
        n, t0 = 0, time.perf_counter()
        while True:
            self.step(1)
            n += 1
            dt = time.perf_counter() - t0
            if dt >= min_time and n >= 3:
                break
        self.rates.append(n * self.B / dt)


def bench_env(rounds: int = 3, min_time: float = 0.5, batches: tuple[int, ...] = BATCHES,
              sync_batches: tuple[int, ...] = SYNC_BATCHES) -> dict[str, Any]:
    """The figures of the module doc, as a dict (``env_steps_per_s[variant][B]`` and the rest)."""
    torch.set_num_threads(1)
    load_before = os.getloadavg()
    runners = [_Runner("single", 1), _Runner("single_fast", 1)]
    runners += [_Runner("sync", B) for B in sync_batches]
    runners += [_Runner(v, B) for B in batches for v in ("vector", "vector_fast")]
    for _ in range(rounds):
        for r in runners:
            r.round(min_time)
    out: dict[str, Any] = {"env": ENV_ID, "rounds": rounds, "min_time_s": min_time,
                           "env_steps_per_s": {}, "round_values": {}, "ratio_over_single": {}}
    single = statistics.median(runners[0].rates)
    for r in runners:
        med = statistics.median(r.rates)
        key = str(r.B)
        out["env_steps_per_s"].setdefault(r.variant, {})[key] = med
        out["round_values"].setdefault(r.variant, {})[key] = r.rates
        out["ratio_over_single"].setdefault(r.variant, {})[key] = med / single
        r.env.close()
    big = max(batches)
    out["rss_mb"] = {v: {str(B): rss_mb(B, v == "vector_fast") for B in (1, big)} for v in ("vector", "vector_fast")}
    out["memory_per_arm_kb"] = {v: 1024 * (m[str(big)] - m["1"]) / (big - 1) for v, m in out["rss_mb"].items()}
    out["load"] = {"before": list(load_before), "after": list(os.getloadavg())}
    if 1024 in batches:
        rate = out["env_steps_per_s"]["vector_fast"]["1024"]
        out["targets"] = {"vector_fast B=1024 >= 100000 env-steps/s": rate >= 1e5,
                          "vector_fast B=1024 >= 50x single": rate / single >= 50}
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (medians over them)")
    ap.add_argument("--min-time", type=float, default=0.5, help="seconds each variant steps per round")
    ap.add_argument("--quick", action="store_true", help="B up to 64, one round (a smoke run)")
    args = ap.parse_args(argv)
    out = {"machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                       "python": platform.python_version(), "torch": torch.__version__}}
    if args.quick:
        out.update(bench_env(1, 0.05, (1, 64), (1,)))
    else:
        out.update(bench_env(args.rounds, args.min_time))
    text = json.dumps(out, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text)
    return out


if __name__ == "__main__":
    main()
