"""Why ProxSuite was slow on the Panda's self-clearance stacks: its primal factorization.

    python scripts/proxsuite_factorization.py [--max-iter 500] [--json FILE]

Solves the QPs recorded from a Panda Exp 3 run with the self-clearance level
(tests/data/proxsuite_primal_stall_qps.npz: movement and projection levels, 6-7
variables under 39-40 frozen rows; tests/data/proxsuite_stall_qp.npz) cold, with the
backend's settings (eps_abs 1e-11, ``--max-iter`` outer iterations), in each variant:

  primal            ProxSuite's automatic choice for these shapes (what BatchQP gives): PrimalLDLT
  primal_dual       DenseBackend.PrimalDualLDLT (what the backend now gives such shapes)
  primal_<setting>  PrimalLDLT with one setting changed, or the problem rescaled
                    (rows: each row divided by its norm; cost_x128: H and g times 128)

and reports, per variant, the inner iterations (sum and worst), the QPs not "solved", the
solve time, and the largest distance of the polished answer (active_set.polish_one, what
the backend returns) from DAQP's.

Result (ProxSuite 0.8.0, AVX-512, docs/results/proxsuite_factorization_2026-12-17.json; docs/scale.md,
"Why ProxQP was slow there"): primal 1,054,253 inner iterations (worst 725,852), 4 of the 7 QPs
at max_iter, 11 s; primal_dual 21 (worst 3), all solved, 1 ms. No setting of the primal
factorization removes the stall; scaling the cost by 128 comes closest (784, worst 533) but
makes other QPs of that stack slower (12 -> 1,518 inner iterations on one).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import daqp
import numpy as np
import proxsuite

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from stess_torch.hierarchy.backends.active_set import polish_one  # noqa: E402
from stess_torch.hierarchy.backends.proxsuite_backend import DEFAULT_SETTINGS  # noqa: E402

_dense = proxsuite.proxqp.dense
DATA = ROOT / "tests" / "data"

# name -> (dense backend, problem transform, settings)
VARIANTS = {
    "primal": ("PrimalLDLT", None, {}),
    "primal_dual": ("PrimalDualLDLT", None, {}),
    "primal_rho_1e-8": ("PrimalLDLT", None, {"default_rho": 1e-8}),
    "primal_mu_in_1e-3": ("PrimalLDLT", None, {"default_mu_in": 1e-3}),
    "primal_max_iter_in_50": ("PrimalLDLT", None, {"max_iter_in": 50}),
    "primal_refinement_50": ("PrimalLDLT", None, {"nb_iterative_refinement": 50}),
    "primal_ruiz_100": ("PrimalLDLT", None, {"preconditioner_max_iter": 100}),
    "primal_rows": ("PrimalLDLT", "rows", {}),
    "primal_cost_x128": ("PrimalLDLT", "cost", {}),
}


def recorded_qps() -> list[tuple]:
    """(H, g, C, l, u) of every recorded QP."""
    qps = []
    d = np.load(DATA / "proxsuite_primal_stall_qps.npz")
    for j in range(len(d.files) // 5):
        qps.append(tuple(d[f"{k}{j}"] for k in ("H", "g", "C", "l", "u")))
    d = np.load(DATA / "proxsuite_stall_qp.npz")
    qps.append(tuple(d[k] for k in ("H", "g", "C", "l", "u")))
    return qps


def transformed(H, g, C, l, u, how):
    """The problem ProxSuite gets and the factor that maps its multipliers back (per row)."""
    if how == "rows":   # the minimizer is unchanged, the multipliers scale with the row norms
        s = 1.0 / np.linalg.norm(C, axis=1)
        return H, g, C * s[:, None], l * s, u * s, s
    if how == "cost":   # the minimizer is unchanged, the multipliers scale with the cost
        return 128.0 * H, 128.0 * g, C, l, u, np.full(len(l), 1 / 128.0)
    return H, g, C, l, u, np.ones(len(l))


def solve(qp_data, backend: str, how, settings: dict, max_iter: int) -> dict:
    H, g, C, l, u = qp_data
    H2, g2, C2, l2, u2, back = transformed(H, g, C, l, u, how)
    qp = _dense.QP(len(g), 0, len(l), False, _dense.HessianType.Dense, getattr(_dense.DenseBackend, backend))
    for key, val in {**DEFAULT_SETTINGS, "max_iter": max_iter, **settings}.items():
        setattr(qp.settings, key, val)
    qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
    t0 = time.perf_counter()
    qp.init(H2, g2, None, None, C2, l2, u2)
    qp.solve()
    wall = time.perf_counter() - t0
    res = qp.results
    x, ok = polish_one(H, g, C, l, u, np.array(res.x), np.array(res.z) * back, 1e-11)
    ref = np.asarray(daqp.solve(H, g, C, u, l, np.zeros(len(l), dtype=np.int32))[0])
    return {"iterations": int(res.info.iter), "solved": res.info.status == proxsuite.proxqp.PROXQP_SOLVED,
            "ms": 1e3 * wall, "polished": bool(ok), "error": float(np.abs(x - ref).max())}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--max-iter", type=int, default=DEFAULT_SETTINGS["max_iter"], help="ProxQP's outer iterations")
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args(argv)
    qps = recorded_qps()
    out = {"proxsuite": proxsuite.__version__, "qps": len(qps), "max_iter": args.max_iter, "variants": {}}
    print(f"{len(qps)} recorded QPs, max_iter {args.max_iter}")
    for name, (backend, how, settings) in VARIANTS.items():
        runs = [solve(q, backend, how, settings, args.max_iter) for q in qps]
        v = out["variants"][name] = {
            "iterations": sum(r["iterations"] for r in runs), "worst": max(r["iterations"] for r in runs),
            "not_solved": sum(not r["solved"] for r in runs), "ms": round(sum(r["ms"] for r in runs), 1),
            "polish_failed": sum(not r["polished"] for r in runs), "max_error": max(r["error"] for r in runs),
            "per_qp": [r["iterations"] for r in runs]}
        print(f"{name:24s} inner iterations {v['iterations']:8d} (worst {v['worst']:7d}), not solved "
              f"{v['not_solved']}, {v['ms']:8.1f} ms, polished answer - DAQP's <= {v['max_error']:.0e}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
