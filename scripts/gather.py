"""Gather the summary.json files of a sweep into one table.

    python scripts/gather.py multirun/<date>_<time> [--csv table.csv] [--md table.md] [--ignore seed]

One row per run directory (its Hydra overrides, from .hydra/overrides.yaml),
then the runs pooled over the ``--ignore`` keys (default: seed): trials,
collision trials, converged trials, mean roll-outs to converge (over all
converged trials of the group) and wall time.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import yaml

COLUMNS = ["run", "exp", "sim", "policy", "trials", "collision_trials", "converged_trials",
           "mean_rollouts_to_converge", "nan_trials", "wall_time_s"]


def overrides_of(run_dir: Path) -> list[str]:
    f = run_dir / ".hydra" / "overrides.yaml"
    if f.exists():
        return [str(o) for o in (yaml.safe_load(f.read_text()) or [])]
    return []


def collect(sweep: Path) -> list[dict]:
    rows = []
    for f in sorted(sweep.rglob("summary.json")):
        try:
            s = json.loads(f.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            print(f"warning: skipped {f}: not readable as JSON ({e})", file=sys.stderr)
            continue
        if not isinstance(s, dict) or not isinstance(s.get("trials", []), list):
            print(f"warning: skipped {f}: not a run's summary (an object with a 'trials' list)", file=sys.stderr)
            continue
        run = f.parent
        trials = s.get("trials", [])
        conv = [t["rollouts_to_converge"] for t in trials if t.get("converged")]
        rows.append({
            "run": str(run.relative_to(sweep)) if run != sweep else ".",
            "overrides": overrides_of(run),
            "exp": s.get("exp"), "sim": s.get("sim"), "policy": s.get("policy"),
            "trials": len(trials),
            "collision_trials": s.get("collision_trials"),
            "converged_trials": s.get("converged_trials"),
            "mean_rollouts_to_converge": s.get("mean_rollouts_to_converge"),
            "nan_trials": s.get("nan_trials", 0),
            "wall_time_s": s.get("wall_time_s"),
            "_converge": conv,
        })
    return rows


def pooled(rows: list[dict], ignore: list[str]) -> list[dict]:
    """Runs grouped by their overrides without the ``ignore`` keys."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        key = tuple(o for o in r["overrides"] if o.split("=", 1)[0].lstrip("+~") not in ignore) or (r["exp"],)
        groups.setdefault(key, []).append(r)
    out = []
    for key, rs in groups.items():
        conv = [c for r in rs for c in r["_converge"]]
        out.append({"group": " ".join(key), "runs": len(rs), "trials": sum(r["trials"] for r in rs),
                    "collision_trials": sum(r["collision_trials"] or 0 for r in rs),
                    "converged_trials": sum(r["converged_trials"] or 0 for r in rs),
                    "mean_rollouts_to_converge": sum(conv) / len(conv) if conv else None,
                    "wall_time_s": sum(r["wall_time_s"] or 0 for r in rs)})
    return out


def fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.1f}"
    return str(v)


def markdown(rows: list[dict], columns: list[str]) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r[c]) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sweep", type=Path, help="a sweep directory (hydra.sweep.dir) or any folder of runs")
    ap.add_argument("--csv", type=Path, help="also write the per-run table as CSV")
    ap.add_argument("--md", type=Path, help="also write both tables as markdown")
    ap.add_argument("--ignore", nargs="*", default=["seed"], help="override keys pooled over (default: seed)")
    args = ap.parse_args(argv)
    if not args.sweep.is_dir():
        print(f"error: {args.sweep} is not a directory", file=sys.stderr)
        return 2
    rows = collect(args.sweep)
    if not rows:
        print(f"error: no summary.json under {args.sweep}", file=sys.stderr)
        return 2
    text = (markdown(rows, COLUMNS) + "\n\npooled over " + (", ".join(args.ignore) or "nothing") + ":\n\n"
            + markdown(pooled(rows, args.ignore), ["group", "runs", "trials", "collision_trials", "converged_trials",
                                                   "mean_rollouts_to_converge", "wall_time_s"]))
    print(text)
    if args.md:
        args.md.write_text(text + "\n")
    if args.csv:
        with args.csv.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=["overrides", *COLUMNS])
            w.writeheader()
            for r in rows:
                w.writerow({"overrides": " ".join(r["overrides"]), **{c: r[c] for c in COLUMNS}})
    return 0


if __name__ == "__main__":
    sys.exit(main())
