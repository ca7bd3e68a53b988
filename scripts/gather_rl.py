"""Table of stess-train-rl runs: python scripts/gather_rl.py [ROOT=outputs/rl] [--per-run]

One row per (env, algo, safety layer) over the seeds found under ROOT/<env>/<run>/summary.json
(and the PyBullet audit.json of scripts/audit_rl.py where present), in Markdown;
``--per-run``: one row per run, with its episodes and its wall time split. A run trained with a
``safety=`` other than its env's own shows it beside the algorithm (``PPO, qp_filter``).
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path


def load_runs(root: Path) -> list[tuple[dict, dict | None]]:
    """(summary, audit or None) of every run under ROOT/<env>/<run>/."""
    out = []
    for f in sorted(root.glob("*/*/summary.json")):
        a = f.with_name("audit.json")
        out.append((json.loads(f.read_text()), json.loads(a.read_text()) if a.is_file() else None))
    if not out:
        raise SystemExit(f"error: no */*/summary.json under {root}")
    return out


def algo_cell(s: dict) -> str:
    """The algorithm, with the run's safety layer where it is not the env's own (older runs: none given)."""
    layer = s.get("safety")
    own = "stess" if s["safe"] else "none"
    return s["algo"].upper() if layer in (None, own) else f"{s['algo'].upper()}, {layer}"


def rows(root: Path) -> list[str]:
    cells: dict[tuple, list[tuple[dict, dict | None]]] = defaultdict(list)
    for s, a in load_runs(root):
        cells[(s["env"], algo_cell(s), s["timesteps"])].append((s, a))
    out = ["| env | algo | steps/run | seeds | success at the end | final distance, mm (median per seed) "
           "| steps to first success (per seed) | training collisions (per seed) | PyBullet audit: contact steps "
           "| smallest clearance | wall s / 10k steps |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for (env, algo, steps), runs in sorted(cells.items()):
        runs.sort(key=lambda r: r[0]["seed"])
        ss = [r[0] for r in runs]
        audits = [r[1] for r in runs]
        succ = sum(s["success_rate"] for s in ss)
        first = ", ".join("–" if s["first_success_step"] is None else str(s["first_success_step"]) for s in ss)
        coll = ", ".join(str(s["training_collisions"]) for s in ss)
        aud = ", ".join("not run" if a is None else str(a["bullet_contact_steps"]) for a in audits)
        clear = min(s["min_clearance"] for s in ss)
        wall = sum(s["per_10k_steps_s"]["train"] for s in ss) / len(ss)
        seeds = ",".join(str(s["seed"]) for s in ss)
        rate = (f"{succ:.2f}/{len(ss)}" if any(s["random_target"] for s in ss)
                else f"{round(succ)}/{len(ss)}")
        dist = ", ".join(f"{s['eval']['median_final_distance'] * 1000:.0f}" for s in ss)
        out.append(f"| {env} | {algo} | {steps} | {seeds} | {rate} | {dist} | {first} | {coll} | {aud} | "
                   f"{clear * 1000:.1f} mm | {wall:.0f} |")
    return out


def per_run_rows(root: Path) -> list[str]:
    out = ["| env | algo | steps/run | seed | success at the end | final distance | first successful training episode "
           "(step; episode) | successful training episodes | training collisions (episodes) | PyBullet audit: contact "
           "steps | smallest clearance | wall s / 10k steps (env step / update / other) |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s, a in sorted(load_runs(root), key=lambda r: (r[0]["env"], algo_cell(r[0]), r[0]["timesteps"], r[0]["seed"])):
        rate = f"{s['success_rate']:.2f}" if s["random_target"] else f"{round(s['success_rate'])}/1"
        first = ("–" if s["first_success_step"] is None
                 else f"{s['first_success_step']}; {s['first_success_episode']}")
        t = s["per_10k_steps_s"]
        out.append(f"| {s['env']} | {algo_cell(s)} | {s['timesteps']} | {s['seed']} | {rate} | "
                   f"{s['eval']['median_final_distance'] * 1000:.0f} mm | {first} | "
                   f"{s['successful_episodes']} of {s['episodes']} | {s['training_collisions']} | "
                   f"{'not run' if a is None else a['bullet_contact_steps']} | {s['min_clearance'] * 1000:.1f} mm | "
                   f"{t['train']:.0f} ({t['env_step']:.0f} / {t['agent_update']:.0f} / {t['agent_other']:.0f}) |")
    return out


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--per-run"]
    root = Path(args[0] if args else "outputs/rl")
    print("\n".join(per_run_rows(root) if "--per-run" in sys.argv[1:] else rows(root)))
