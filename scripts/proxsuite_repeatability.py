"""Where ProxSuite's run-to-run differences come from (issue 14, part 1).

    python scripts/proxsuite_repeatability.py [--repeats 30] [--json FILE]

The QPs are the ones the cascade hands ProxSuite on the YuMi stack of
scripts/bench.py (recorded through ProxsuiteBackend._pack along a closed-loop
reach), plus the lead's small problem (7 variables, 10 two-sided rows). Each
experiment solves the same arrays ``--repeats`` times and reports the largest
|x - x_first| over the repeats and problems (0.0: bit-for-bit repeatable) and
whether the iteration counts moved:

  fresh_qp            a new proxqp.dense.QP per solve, the very same numpy arrays (the previous
                      one freed: the new one often lands on the same memory)
  fresh_qp_kept       the same, the previous QPs kept alive: each one's workspace lies elsewhere
  reused_qp_cold      one QP, init(...) + solve() again and again, NO_INITIAL_GUESS
  reused_qp_resolve   one QP, solve() again without a new init
  copies              a fresh QP per solve, the inputs copied into new arrays each time
  aligned_<k>         fresh QPs, inputs placed at a 64-byte boundary + k bytes (C-contiguous);
                      compared across k as well (``aligned_across``)
  fortran             fresh QPs, inputs in Fortran order
  simd_<module>       fresh_qp_kept with each compiled variant (proxsuite_pywrap: SSE2, _avx2,
                      _avx512), each in its own process (two variants in one process abort)
  backend_<name>      fresh QPs with dense_backend PrimalDualLDLT / PrimalLDLT
  heap_noise          fresh QPs with numpy allocations of random sizes between solves
  threads_1           fresh_qp_kept in a subprocess with OMP_NUM_THREADS=1
  polished            fresh_qp_kept, then the exact KKT solve at the active set ProxSuite reports
                      (what the backend now does: active_set.polish, proxsuite_backend.py ``_polish``)

Result on this machine (AVX-512, ProxSuite 0.8.0, 402 QPs x 20, docs/results/proxsuite_repeatability.json):
with the previous QPs kept alive, the AVX2 and AVX-512 builds give answers up to ~1e-13 apart
(two distinct answers per affected problem, same iteration counts), also with
OMP_NUM_THREADS=1; the SSE2 build gives 0.0, and so does one QP re-initialised cold again and
again. The experiments that free each QP before the next (fresh_qp, aligned_<k>, fortran,
backend_*) give 0.0 or ~1e-13 from one invocation to the next, as the new QP does or does not
land on the old one's memory. So the answer depends on where the QP's workspace lies
(the vectorized loops' alignment), not on the inputs, threads or warm starts; the polished
answers are identical (0.0) with 0 failed KKT checks.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SETTINGS = {"eps_abs": 1e-11, "eps_rel": 0.0, "check_duality_gap": True, "eps_duality_gap_abs": 1e-11,
            "eps_duality_gap_rel": 0.0, "eps_primal_inf": 1e-15, "max_iter": 5000}


def small_qp(seed=0):
    """The lead's problem: 7 variables, 10 two-sided rows."""
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((7, 7))
    H = M @ M.T + 1e-4 * np.eye(7)
    g = rng.standard_normal(7)
    C = rng.standard_normal((10, 7))
    c = rng.standard_normal(10) * 0.3
    return H, g, C, c - 0.5, c + 0.5


class _Enough(Exception):
    pass


def recorded_qps(count=400):
    """The (H, g, C, l, u) ProxsuiteBackend packs in the first roll-outs of Exp 2 (kinematic),
    where run-to-run differences were seen (the bench's single-arm stack shows none)."""
    import tempfile

    from stess_torch.runs.config import compose_config
    from stess_torch.runs.run import run_experiment
    from stess_torch.hierarchy.backends.proxsuite_backend import ProxsuiteBackend

    got = []
    orig = ProxsuiteBackend._pack

    def recording(self, prob, sel, eq, ineq):
        H, g, C, l, u = orig(self, prob, sel, eq, ineq)
        for j in range(g.shape[0]):
            Hj = self._full_H(None if H is None else H[j], prob.r, g.shape[1])
            got.append(tuple(np.array(a) for a in (Hj, g[j], C[j], l[j], u[j])))
        if len(got) >= count:
            raise _Enough
        return H, g, C, l, u

    cfg = compose_config(["exp=reach3d_avoid", "sim=kinematic", "solver=proxsuite", "trials=3",
                          "exp.rollouts=40", "workers=1", "progress=false", "checkpoint=false"])
    ProxsuiteBackend._pack = recording
    try:
        with tempfile.TemporaryDirectory() as d:
            run_experiment(cfg, Path(d))
    except _Enough:
        pass
    finally:
        ProxsuiteBackend._pack = orig
    return got[:count]


def problems(n_recorded):
    probs = [small_qp(0), small_qp(1)]
    if n_recorded:
        probs += recorded_qps(n_recorded)
    return probs


def save_problems(path, probs):
    np.savez(path, **{f"p{i}_{j}": a for i, P in enumerate(probs) for j, a in enumerate(P)})


def load_problems(path):
    d = np.load(path)
    n = len({k.split("_")[0] for k in d.files})
    return [tuple(d[f"p{i}_{j}"] for j in range(5)) for i in range(n)]


def load_variant(name):
    """One compiled variant of ProxSuite, loaded without the package's __init__ (which picks
    the best one; two variants cannot live in one process: nanobind aborts)."""
    import importlib.util
    loc = importlib.util.find_spec("proxsuite").submodule_search_locations[0]
    path = next(Path(loc).glob(name + ".cpython-*.so"))
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def in_subprocess(args, only, variant=None, env=None):
    cmd = [sys.executable, __file__, "--repeats", str(args.repeats), "--problems", str(args._file),
           "--only", only] + (["--variant", variant] if variant else [])
    r = subprocess.run(cmd, env={**os.environ, **(env or {})}, capture_output=True, text=True)
    if r.returncode:
        return f"failed: {r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.returncode}"
    return json.loads(r.stdout)


def solve(mod, H, g, C, l, u, qp=None, backend=None, init=True):
    dense = mod.proxqp.dense
    if qp is None:
        kw = {} if backend is None else {"dense_backend": getattr(dense.DenseBackend, backend)}
        qp = dense.QP(H.shape[0], 0, C.shape[0], **kw)
    if init:
        for k, v in SETTINGS.items():
            setattr(qp.settings, k, v)
        qp.settings.initial_guess = mod.proxqp.InitialGuess.NO_INITIAL_GUESS
        qp.init(H, g, None, None, C, l, u)
    qp.solve()
    return np.array(qp.results.x), np.array(qp.results.z), int(qp.results.info.iter), qp


def at_offset(a, k):
    """A C-contiguous copy of ``a`` whose data starts k bytes past a 64-byte boundary."""
    raw = np.empty(a.nbytes + 128, dtype=np.uint8)
    start = (-raw.ctypes.data) % 64 + k
    out = raw[start:start + a.nbytes].view(a.dtype).reshape(a.shape)
    out[...] = a
    return out


def spread(xs):
    return float(max(np.max(np.abs(x - xs[0])) for x in xs))


def run_experiment(name, probs, repeats, mod, polish_fn=None):
    """(largest spread over the problems, iteration counts moved?) for one experiment."""
    worst, iters_moved, xs_all = 0.0, False, []
    rng = np.random.default_rng(0)
    for P in probs:
        xs, its = [], []
        qp = None
        kept = []
        for r in range(repeats):
            args = P
            if name == "copies":
                args = tuple(np.array(a, copy=True) for a in P)
            elif name.startswith("aligned_"):
                args = tuple(at_offset(a, int(name.split("_")[1])) for a in P)
            elif name == "fortran":
                args = tuple(np.asfortranarray(a) for a in P)
            elif name == "heap_noise":
                _junk = [np.empty(int(rng.integers(1, 5000))) for _ in range(10)]
            backend = name.split("_", 1)[1] if name.startswith("backend_") else None
            if name == "reused_qp_cold":
                x, z, it, qp = solve(mod, *args, qp=qp)
            elif name == "reused_qp_resolve":
                x, z, it, qp = solve(mod, *args, qp=qp, init=qp is None)
            else:
                x, z, it, q = solve(mod, *args, backend=backend)
                if name == "fresh_qp_kept":
                    kept.append(q)
            if polish_fn is not None:
                x = polish_fn(P, x, z)
            xs.append(x)
            its.append(it)
        worst = max(worst, spread(xs))
        iters_moved |= len(set(its)) > 1
        xs_all.append(xs[0])
    return {"max_abs_diff": worst, "iterations_moved": iters_moved}, xs_all


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--recorded", type=int, default=400, help="how many recorded Exp 2 QPs (0: none)")
    ap.add_argument("--only", default="", help="run only this experiment (subprocesses)")
    ap.add_argument("--problems", type=Path, help="problems saved by the parent (subprocesses)")
    ap.add_argument("--variant", help="load this compiled variant directly (subprocesses)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    if args.variant:
        main_mod = load_variant(args.variant)
    else:
        import proxsuite
        main_mod = proxsuite._submodule
    if args.problems:
        probs = load_problems(args.problems)
        if not args.only:
            args._file = args.problems
    else:
        import tempfile
        probs = problems(args.recorded)
        args._file = Path(tempfile.mkdtemp()) / "problems.npz"
        save_problems(args._file, probs)
    out = {"module": main_mod.__name__, "problems": len(probs),
           "repeats": args.repeats, "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}
    names = ["fresh_qp", "fresh_qp_kept", "reused_qp_cold", "reused_qp_resolve", "copies", "fortran", "heap_noise",
             "backend_PrimalDualLDLT", "backend_PrimalLDLT"] + [f"aligned_{k}" for k in (0, 8, 16, 32)]
    if args.only:
        names = [args.only]
    firsts = {}
    for name in names:
        out[name], firsts[name] = run_experiment(name, probs, args.repeats, main_mod)
    if args.only:
        out["first_x"] = [x.tolist() for x in firsts[args.only]]
        print(json.dumps(out))
        return
    if not args.only:
        al = [firsts[f"aligned_{k}"] for k in (0, 8, 16, 32)]
        out["aligned_across"] = float(max(np.max(np.abs(a[i] - al[0][i])) for a in al for i in range(len(probs))))
        xs_variant = {}
        for variant in ("proxsuite_pywrap", "proxsuite_pywrap_avx2", "proxsuite_pywrap_avx512"):
            res = in_subprocess(args, "fresh_qp_kept", variant)
            out[f"simd_{variant}"] = res if isinstance(res, str) else res["fresh_qp_kept"]
            if not isinstance(res, str):
                xs_variant[variant] = np.array(res["first_x"], dtype=object)
        vs = list(xs_variant)
        out["simd_across"] = float(max(np.max(np.abs(np.asarray(xs_variant[v][i]) - np.asarray(xs_variant[vs[0]][i])))
                                       for v in vs for i in range(len(probs)))) if vs else None
        res = in_subprocess(args, "fresh_qp_kept", env={"OMP_NUM_THREADS": "1"})
        out["threads_1"] = res if isinstance(res, str) else res["fresh_qp_kept"]
        from stess_torch.hierarchy.backends.active_set import polish

        def pol(P, x, z):
            xp, ok = polish(*(a[None] for a in P), x[None], z[None], 1e-11)
            pol.misses += int(not ok[0])
            return xp[0] if ok[0] else x

        pol.misses = 0
        out["polished"], _ = run_experiment("fresh_qp_kept", probs, args.repeats, main_mod, pol)
        out["polished"]["kkt_check_failed"] = pol.misses
    text = json.dumps(out, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text)


if __name__ == "__main__":
    main()
