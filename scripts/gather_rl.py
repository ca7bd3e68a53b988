"""Table of stess-train-rl runs: python scripts/gather_rl.py [ROOT=outputs/rl]

One row per (env, algo) over the seeds found under ROOT/<env>/<run>/summary.json
(and the PyBullet audit.json of scripts/audit_rl.py where present), in Markdown.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path


def rows(root: Path) -> list[str]:
    cells: dict[tuple, list[tuple[dict, dict | None]]] = defaultdict(list)
    for f in sorted(root.glob("*/*/summary.json")):
        s = json.loads(f.read_text())
        a = f.with_name("audit.json")
        cells[(s["env"], s["algo"], s["timesteps"])].append((s, json.loads(a.read_text()) if a.is_file() else None))
    out = ["| env | algo | steps/run | seeds | success at the end | final distance, mm (median per seed) | steps to first success (per seed) | "
           "training collisions (per seed) | PyBullet audit: contact steps | smallest clearance | wall s / 10k steps |",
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
        out.append(f"| {env} | {algo.upper()} | {steps} | {seeds} | {rate} | {dist} | {first} | {coll} | {aud} | "
                   f"{clear * 1000:.1f} mm | {wall:.0f} |")
    return out


if __name__ == "__main__":
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "outputs/rl")
    print("\n".join(rows(root)))
