"""The compiled cascade (ProxsuiteBackend(compiled=True), backends/_cascade.cpp) against the Python
ProxSuite loop and against DAQP (an independent active-set solver), on the hierarchies the cascade
tests use; its warm starts, repeatability, input checks and the Python re-solve of what it flags."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from stess_torch.errors import InputError
from stess_torch.hierarchy import CascadeSolver, Level, solve_cascade
from stess_torch.hierarchy.backends.proxsuite_backend import ProxsuiteBackend

sys.path.insert(0, str(Path(__file__).parent))
from conftest import require_compiled_cascade  # noqa: E402

require_compiled_cascade()   # CI builds it (pip install -e .): there this module runs, or fails

from test_cascade import (  # noqa: E402
    N,
    _rank_deficient_stacks,
    _slow_sequence,
    random_hierarchy,
    random_rows,
    reference,
    to_levels,
)

TOL = 1e-9
ROOT = Path(__file__).resolve().parents[1]


def compiled(**kw) -> CascadeSolver:
    return CascadeSolver("proxsuite", compiled=True, **kw)


def assert_close(a, b, tol=TOL, what=""):
    np.testing.assert_allclose(a.qdot.numpy(), b.qdot.numpy(), atol=tol, rtol=0, err_msg=f"qdot {what}")
    for p, (x, y) in enumerate(zip(a.slacks, b.slacks, strict=True)):
        np.testing.assert_allclose(x.numpy(), y.numpy(), atol=tol, rtol=0, err_msg=f"slack level {p} {what}")


def max_diff(a, b) -> float:
    return max(float((x - y).abs().max()) for x, y in zip([a.qdot, *a.slacks], [b.qdot, *b.slacks], strict=True))


def check_against_peers(levels, cc=None, what=""):
    """The compiled answer against the Python ProxSuite loop (TOL) and DAQP (each one cold).

    DAQP's own answer is not always within TOL of eq. 5's: on one of the random infeasible
    stacks (seed 10, problem 23) it is 1.3e-8 from both ProxSuite loops, which agree to 3e-14
    and are 1.7e-9 from quadprog's reference (DAQP 1.4e-8). So against DAQP the compiled loop
    must be within TOL, or no farther than the Python loop is."""
    sol = (cc or compiled()).solve(levels)
    assert_close(sol, solve_cascade(levels, solver="proxsuite"), what=f"{what} vs proxsuite")
    daqp = solve_cascade(levels, solver="daqp")
    py = solve_cascade(levels, solver="proxsuite")
    assert max_diff(sol, daqp) <= max(TOL, max_diff(py, daqp) + 1e-12), what
    return sol


@pytest.mark.parametrize("feasible", [True, False])
def test_random_stacks_match_python_and_daqp(feasible):
    rng = np.random.default_rng(10 + feasible)
    reused = compiled()   # warm starts across unrelated problems agree too
    for t in range(40):
        levels = [Level(*lvl) for lvl in random_hierarchy(rng, feasible)]
        check_against_peers(levels, what=f"problem {t}")
        check_against_peers(levels, reused, what=f"problem {t}, reused")


def test_batched_stacks_with_different_patterns_per_element():
    rng = np.random.default_rng(3)
    B = 6
    for trial in range(10):
        P = int(rng.integers(1, 6))
        sizes = rng.integers(1, 6, size=P)
        problems = [[random_rows(rng, int(m), x=rng.standard_normal(N) if b % 2 else None) for m in sizes]
                    for b in range(B)]
        sol = check_against_peers(to_levels(problems), what=f"trial {trial}")
        assert sol.qdot.shape == (B, N)


@pytest.mark.parametrize("name", list(_rank_deficient_stacks()))
def test_pinned_rank_deficient_equality_rows(name):
    problem = _rank_deficient_stacks()[name]
    sol = check_against_peers([Level(*lvl) for lvl in problem], what=name)
    q_ref, _ = reference(problem)
    np.testing.assert_allclose(sol.qdot.numpy(), q_ref, atol=1e-6, rtol=0)


def test_pinned_rows_batched_with_mixed_patterns():
    base = _rank_deficient_stacks()["same_rows_twice"]
    other = [(A, np.where(lo == up, lo - 0.3, lo), np.where(lo == up, up + 0.3, up)) for A, lo, up in base]
    check_against_peers(to_levels([base, other, base, other]))


def test_infeasible_levels_need_slacks():
    """Five infeasible levels: degenerate frozen vertices, slacks on every level."""
    rng = np.random.default_rng(20)
    for t in range(60):
        problem = random_hierarchy(rng, feasible=False, n_levels=5)
        sol = check_against_peers([Level(*lvl) for lvl in problem], what=f"problem {t}")
        _, w_ref = reference(problem)
        for w, r in zip(sol.slacks, w_ref, strict=True):
            np.testing.assert_allclose(w.numpy(), r, atol=1e-6, rtol=0)


def test_closed_loop_sequence_warm_starts():
    """A slowly varying sequence (B=2): the compiled solver warm-starts across steps and agrees with
    the Python loop (warm too) and a cold DAQP at every step, with fewer iterations than cold solves."""
    cc, py = compiled(), CascadeSolver("proxsuite")
    iters_warm = iters_cold = 0
    for t, levels in enumerate(_slow_sequence()):
        sol = cc.solve(levels)
        assert_close(sol, py.solve(levels), what=f"step {t} vs proxsuite")
        assert_close(sol, solve_cascade(levels, solver="daqp"), what=f"step {t} vs daqp")
        iters_warm += sum(int(i.iterations.sum()) for i in sol.info)
        iters_cold += sum(int(i.iterations.sum()) for i in compiled().solve(levels).info)
    assert iters_warm < 0.7 * iters_cold, (iters_warm, iters_cold)
    assert cc.backend.fallbacks == 0


def test_closed_loop_batch_with_feedback():
    """B=8 elements integrating their own q̇ (rows depend on the state), two frozen inequality levels
    under an equality level: different active sets per element and step."""
    rng = np.random.default_rng(31)
    B, T = 8, 40
    A_ineq, A_eq = rng.standard_normal((B, 6, N)), rng.standard_normal((B, 3, N))
    x, target = np.zeros((B, N)), rng.standard_normal((B, 3))
    cc, py = compiled(), CascadeSolver("proxsuite")
    for t in range(T):
        bound = 0.2 - 0.05 * (A_ineq @ x[:, :, None])[:, :, 0]
        err = target - (A_eq @ x[:, :, None])[:, :, 0]
        levels = [Level(A_ineq, np.full((B, 6), -np.inf), bound), Level(A_eq, err, err)]
        sol = cc.solve(levels)
        assert_close(sol, py.solve(levels), what=f"step {t}")
        x = x + 0.1 * sol.qdot.numpy()


def _sequence_digest() -> str:
    """SHA-256 of every q̇, slack and iteration count of a fresh compiled solver on a warm sequence."""
    h = hashlib.sha256()
    cc = compiled()
    rng = np.random.default_rng(40)
    for levels in _slow_sequence(T=60):
        sol = cc.solve(levels)
        for a in [sol.qdot, *sol.slacks]:
            h.update(a.numpy().tobytes())
        for info in sol.info:
            h.update(info.iterations.tobytes())
    for _ in range(20):
        sol = cc.solve([Level(*lvl) for lvl in random_hierarchy(rng, feasible=False, n_levels=4)])
        for a in [sol.qdot, *sol.slacks]:
            h.update(a.numpy().tobytes())
    return h.hexdigest()


def test_bit_identical_between_solvers_and_processes():
    here = _sequence_digest()
    assert _sequence_digest() == here
    code = ("import sys; sys.path.insert(0, 'tests'); "
            "from test_cascade_compiled import _sequence_digest; print(_sequence_digest())")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == here


def test_bad_input_names_the_argument():
    be = ProxsuiteBackend(compiled=True)
    A, lo, up = np.ones((2, 3, N)), np.zeros((2, 3)), np.ones((2, 3))
    with pytest.raises(InputError, match=r"level 1: argument 'A'"):
        be.solve([A, np.ones((2, 3, N + 1))], [lo, lo], [up, up])
    with pytest.raises(InputError, match=r"level 0: argument 'lower'"):
        be.solve([A], [np.zeros((2, 4))], [up])
    with pytest.raises(InputError, match=r"level 0: argument 'upper'"):
        be.solve([A], [lo], [np.ones(3)])
    bad = A.copy()
    bad[1, 2, 3] = np.nan
    with pytest.raises(InputError, match=r"level 0: argument 'A' has a non-finite entry"):
        be.solve([bad], [lo], [up])
    lo_nan = lo.copy()
    lo_nan[0, 1] = np.nan
    with pytest.raises(InputError, match=r"level 0: argument 'lower' is NaN"):
        be.solve([A], [lo_nan], [up])
    with pytest.raises(InputError, match=r"argument 'As'"):
        be.solve([], [], [])
    # after all that, a good call answers (finite)
    q, _, _ = be.solve([A], [lo], [up])
    assert np.isfinite(q).all()
    # Through CascadeSolver the Level checks name it first, as for the Python loop.
    with pytest.raises(InputError, match=r"'A'.*non-finite"):
        compiled().solve([Level(bad, lo, up)])


def test_flagged_elements_are_answered_by_the_python_backend():
    """ProxQP held to one iteration fails every QP: the C++ loop answers none of them and flags every
    element; the Python re-solve (cold, then its DAQP fallback) answers, and matches the reference."""
    rng = np.random.default_rng(1)
    problem = [random_rows(rng, 6), (rng.standard_normal((5, N)), np.ones(5), np.full(5, np.inf)),
               (rng.standard_normal((4, N)), np.ones(4), np.ones(4))]
    cc = compiled(max_iter=1, guess_active_set=False, skip_satisfied=False)
    sol = cc.solve([Level(*lvl) for lvl in problem])
    be = cc.backend
    assert be.fallbacks == 1 and be.exact > 0
    q_ref, w_ref = reference(problem)
    np.testing.assert_allclose(sol.qdot.numpy(), q_ref, atol=1e-6, rtol=0)
    assert_close(sol, solve_cascade([Level(*lvl) for lvl in problem], solver="daqp"), tol=1e-8)
    # Batched, only the elements the C++ flags go to Python: a failing element beside easy ones
    # (an unconstrained least-squares level has no QP: the guess answers it, max_iter does not matter).
    easy = [(rng.standard_normal((3, N)), np.zeros(3), np.zeros(3))]
    hard = [(rng.standard_normal((3, N)), np.ones(3), np.full(3, np.inf))]
    cc = compiled(max_iter=1)
    sol = cc.solve(to_levels([easy, hard, easy]))
    assert cc.backend.fallbacks == 1
    assert_close(sol, solve_cascade(to_levels([easy, hard, easy]), solver="daqp"), tol=1e-8)


def test_a_failed_re_solve_names_the_element_of_the_whole_batch():
    """No DAQP fallback: the Python re-solve raises SolverError, naming the element of the caller's batch."""
    from stess_torch.hierarchy import SolverError

    rng = np.random.default_rng(2)
    easy = [(rng.standard_normal((3, N)), np.zeros(3), np.zeros(3))]
    hard = [(rng.standard_normal((3, N)), np.ones(3), np.full(3, np.inf))]
    with pytest.raises(SolverError) as err:
        compiled(max_iter=1, exact_fallback=False).solve(to_levels([easy, easy, hard]))
    assert err.value.batch_index == 2 and err.value.level == 0


def test_differentiable_replay_gets_every_level():
    """record_levels: the compiled loop fills level_qdots, and the gradients equal the Python loop's."""
    g = torch.Generator().manual_seed(2)
    B = 3
    A0, A1, A2 = (torch.randn(B, m, N, dtype=torch.float64, generator=g) for m in (3, 2, 4))
    u0 = -0.2 - 0.5 * torch.rand(B, 3, dtype=torch.float64, generator=g)
    t1, l2 = torch.randn(B, 2, dtype=torch.float64, generator=g), torch.randn(B, 4, dtype=torch.float64, generator=g)
    grads = []
    for solver in (compiled(), CascadeSolver("proxsuite")):
        xs = [x.clone().requires_grad_(True) for x in (A0, u0, A1, t1, A2, l2)]
        levels = [Level(xs[0], torch.full_like(u0, -np.inf), xs[1]), Level(xs[2], xs[3], xs[3]),
                  Level(xs[4], xs[5], xs[5] + 0.3)]
        sol = solver.solve(levels)
        assert sol.replay_error < 1e-9
        assert len(solver.backend.level_qdots) == 3
        sol.qdot.square().sum().backward()
        grads.append([x.grad.clone() for x in xs])
    for a, b in zip(*grads, strict=True):
        torch.testing.assert_close(a, b, atol=1e-8, rtol=0)


def test_missing_extension_is_an_input_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "stess_torch.hierarchy.backends._cascade", None)
    with pytest.raises(InputError, match=r"compiled=True needs the C\+\+ extension.*build_ext --inplace"):
        ProxsuiteBackend(compiled=True)


def test_unsupported_setting_is_an_input_error():
    with pytest.raises(InputError, match=r"compiled=True.*'verbose' is not supported"):
        ProxsuiteBackend(compiled=True, verbose=False)


def test_solver_config_reaches_the_backend(tmp_path):
    """solver.compiled reaches ProxsuiteBackend through the runner's solver spec: the C++ loop by default
    (it is built here), the Python loop with +solver.compiled=false."""
    from hydra import compose, initialize_config_module

    from stess_torch.hierarchy.task_hierarchy import make_solver

    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        cfgs = {want: compose("config", overrides=["exp=reach3d_avoid", *extra])
                for want, extra in ((True, []), (False, ["+solver.compiled=false"]), (None, ["+solver.compiled=true"]))}
    for want, cfg in cfgs.items():
        spec = {str(k): v for k, v in cfg.solver.items() if k != "damping"}
        assert make_solver(spec, float(cfg.solver.damping)).backend.compiled is (want is not False)


# ------------------------------------------------------------------ threads
# From parallel_min elements on the C++ loop splits the batch over min(num_threads, B) threads in
# fixed contiguous chunks. Each element's answer must not depend on that: compared bit for bit.
THREADS = (2, 3, 7)


def assert_identical(a, b, what=""):
    """q̇, slacks, solved flags and iteration counts equal bit for bit (np.array_equal, no tolerance)."""
    assert np.array_equal(a.qdot.numpy(), b.qdot.numpy()), f"qdot {what}"
    for p, (x, y) in enumerate(zip(a.slacks, b.slacks, strict=True)):
        assert np.array_equal(x.numpy(), y.numpy()), f"slack level {p} {what}"
    for p, (x, y) in enumerate(zip(a.info, b.info, strict=True)):
        assert np.array_equal(x.solved, y.solved), f"solved level {p} {what}"
        assert np.array_equal(x.iterations, y.iterations), f"iterations level {p} {what}"


def counters(solver) -> dict:
    """The backend's counters and the C++ loop's own (retries, polish misses, flagged, QP solves, guesses)."""
    be = solver.backend
    cc = be._compiled._cc
    return {**{k: getattr(be, k) for k in ("retries", "polish_misses", "fallbacks", "certified", "exact")},
            **{f"cc.{k}": getattr(cc, k) for k in ("retries", "polish_misses", "flagged", "qp_solves", "guessed")}}


def _mixed_batch(rng, B=64):
    """B elements with the same level sizes, random row kinds per element (feasible and not)."""
    sizes = rng.integers(1, 6, size=int(rng.integers(2, 6)))
    return to_levels([[random_rows(rng, int(m), x=rng.standard_normal(N) if b % 2 else None) for m in sizes]
                      for b in range(B)])


def raw_solve(solver, levels):
    """The C++ loop's own outputs before the Python re-solve: flagged (B,), then q̇, slacks, solved and
    iterations of the elements it answered (a flagged element's are left unwritten)."""
    A, lo, up = ([getattr(lvl, k).numpy() for lvl in levels] for k in ("A", "lower", "upper"))
    q, slacks, solved, iters, flagged, _ = solver.backend._compiled._cc.solve(A, lo, up, False)
    ok = ~flagged
    return [flagged, q[ok], *(w[ok] for w in slacks), solved[:, ok], iters[:, ok]]


@pytest.mark.parametrize("parallel_min", [1, 8])
def test_threads_give_bit_identical_answers_on_a_random_batch(parallel_min):
    """B=64 random stacks, row kinds per element, some infeasible. The C++ loop's outputs are the same bit
    for bit at every thread count, over two calls (the second warm-started), and so are the answers of the
    elements it answered. The ones it flags (polish misses here) are re-solved by the Python loop, which
    keeps ProxQP's own x where its polish misses too: last bits that vary with where ProxQP's workspace
    lies, one thread or several (proxsuite_backend._polish); those are compared to TOL."""
    rng = np.random.default_rng(50 + parallel_min)
    flagged_any = False
    for trial in range(3):
        levels = _mixed_batch(rng)
        solvers = {t: compiled(num_threads=t, parallel_min=parallel_min) for t in (1, *THREADS)}
        for call in range(2):
            out = {t: raw_solve(s, levels) for t, s in solvers.items()}
            for t in THREADS:
                for k, (x, y) in enumerate(zip(out[1], out[t], strict=True)):
                    assert np.array_equal(x, y), f"trial {trial}, call {call}, output {k}, {t} threads vs 1"
        flagged = out[1][0]
        flagged_any |= bool(flagged.any())
        sols = {t: s.solve(levels) for t, s in solvers.items()}
        python = solve_cascade(levels, solver="proxsuite")
        for t in THREADS:
            assert np.array_equal(sols[1].qdot.numpy()[~flagged], sols[t].qdot.numpy()[~flagged]), (trial, t)
            for x, y in zip(sols[1].slacks, sols[t].slacks, strict=True):
                assert np.array_equal(x.numpy()[~flagged], y.numpy()[~flagged]), (trial, t)
            assert_close(sols[t], python, what=f"trial {trial}, {t} threads vs python")
            cc = {k: v for k, v in counters(solvers[t]).items() if k.startswith("cc.") or k == "fallbacks"}
            assert cc == {k: counters(solvers[1])[k] for k in cc}, (trial, t)
    assert flagged_any   # the batches do include elements handed to Python


def test_threads_keep_warm_starts_per_element_in_a_closed_loop():
    """B=40 elements integrating their own q̇ for 20 steps (as test_closed_loop_batch_with_feedback, and
    some elements with a row left unbounded: mixed patterns), one solver per thread count: every step's
    answer and iteration count is the same bit for bit, so every element warm-starts from its own answer."""
    rng = np.random.default_rng(32)
    B, T = 40, 20
    A_ineq, A_eq = rng.standard_normal((B, 6, N)), rng.standard_normal((B, 3, N))
    target = rng.standard_normal((B, 3))
    inactive = np.arange(B) % 3 == 0
    solvers = {t: compiled(num_threads=t, parallel_min=8) for t in (1, *THREADS)}
    python = CascadeSolver("proxsuite")
    x = {t: np.zeros((B, N)) for t in solvers}
    iters_warm = iters_cold = 0
    for step in range(T):
        sols = {}
        for t, solver in solvers.items():
            bound = 0.2 - 0.05 * (A_ineq @ x[t][:, :, None])[:, :, 0]
            bound[inactive, 5] = np.inf
            err = target - (A_eq @ x[t][:, :, None])[:, :, 0]
            levels = [Level(A_ineq, np.full((B, 6), -np.inf), bound), Level(A_eq, err, err)]
            sols[t] = solver.solve(levels)
            x[t] = x[t] + 0.1 * sols[t].qdot.numpy()
            if t == 2:
                assert_close(sols[t], python.solve(levels), what=f"step {step}, 2 threads vs python")
                if step:
                    iters_warm += sum(int(i.iterations.sum()) for i in sols[t].info)
                    iters_cold += sum(int(i.iterations.sum()) for i in compiled().solve(levels).info)
        for t in THREADS:
            assert_identical(sols[1], sols[t], what=f"step {step}, {t} threads vs 1")
    assert iters_warm < 0.8 * iters_cold, (iters_warm, iters_cold)   # the steps did warm-start
    for t in THREADS:
        assert counters(solvers[t]) == counters(solvers[1]), t
    assert solvers[1].backend.fallbacks == 0


def test_threads_flag_the_same_elements():
    """Failing elements (ProxQP held to one iteration) among easy ones: threaded and sequential flag the
    same elements, hand them to the same Python re-solve, and give the same answers and counters."""
    rng = np.random.default_rng(3)
    B = 48
    hard = np.arange(B) % 5 == 2
    problems = [[(rng.standard_normal((3, N)), np.ones(3), np.full(3, np.inf)) if h else
                 (rng.standard_normal((3, N)), np.zeros(3), np.zeros(3))] for h in hard]
    levels = to_levels(problems)
    solvers = {t: compiled(max_iter=1, num_threads=t, parallel_min=1) for t in (1, *THREADS)}
    sols = {t: s.solve(levels) for t, s in solvers.items()}
    assert solvers[1].backend.fallbacks == hard.sum() and solvers[1].backend.retries >= hard.sum()
    for t in THREADS:
        assert_identical(sols[1], sols[t], what=f"{t} threads vs 1")
        assert counters(solvers[t]) == counters(solvers[1]), t
    assert_close(sols[3], solve_cascade(levels, solver="daqp"), tol=1e-8)


@pytest.mark.parametrize("compiled_loop", [True, False])
@pytest.mark.parametrize("name, value", [("num_threads", 0), ("num_threads", -2), ("num_threads", 1.5),
                                         ("num_threads", True), ("parallel_min", 0), ("parallel_min", "8")])
def test_bad_thread_options_are_input_errors(name, value, compiled_loop):
    with pytest.raises(InputError, match=rf"proxsuite backend: {name} must be an integer >= 1, got {value!r}"):
        ProxsuiteBackend(compiled=compiled_loop, **{name: value})


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts threads in /proc/self/task (Linux)")
def test_threads_start_only_from_parallel_min():
    """Threads listed while the C++ loop runs (a Python thread polls; the loop releases the GIL): none
    besides the caller and the poller below parallel_min, num_threads - 1 more from it on. Also guards the
    bit-identity tests above against passing because no thread ever ran."""
    import os
    import threading

    rng = np.random.default_rng(60)
    levels = _mixed_batch(rng, B=32)

    def most_threads(solver, calls=300, enough=None):
        seen, stop = [], threading.Event()

        def poll():
            while not stop.is_set():
                seen.append(len(os.listdir("/proc/self/task")))

        poller = threading.Thread(target=poll)
        poller.start()
        try:
            for _ in range(calls):
                raw_solve(solver, levels)
                if enough is not None and seen and max(seen) >= enough:
                    break
        finally:
            stop.set()
            poller.join()
        return max(seen)

    base = len(os.listdir("/proc/self/task")) + 1   # this thread's others, and the poller
    assert most_threads(compiled(num_threads=3, parallel_min=33), calls=50) == base   # B=32 < parallel_min
    assert most_threads(compiled(num_threads=3, parallel_min=32), enough=base + 2) == base + 2
