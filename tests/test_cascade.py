"""Tests of the eq. 5 cascade (stess_torch.hierarchy) against real solvers.

The reference below solves eq. 5 level by level in the variables (q̇, w_p) with
quadprog (through qpsolvers), independently of the package's reformulations:
frozen rows are lower_i + w_i* <= A_i q̇ <= upper_i + w_i* with w_i* from the
reference's own earlier solves. They are relaxed by REF_RELAX = 1e-10 because
quadprog's exact active-set test rejects rank-deficient stacks whose right-hand
sides agree only to rounding (1e-16); that moves the reference by ~1e-8 at most
on these problems.

"proxsuite" here is the Python level loop, ProxsuiteBackend's reference path (its internals are tested
too); test_cascade_compiled.py tests the C++ loop, the default where it is built, against it.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch
from qpsolvers import solve_qp

from stess_torch import _extensions
from stess_torch.hierarchy import CascadeSolver, Level, SolverError, solve_cascade
from stess_torch.hierarchy.backends.compiled_cascade import CASCADE_EXTENSION

BACKENDS = ["proxsuite", "daqp", "naive"]


@pytest.fixture(autouse=True)
def python_level_loop(monkeypatch):
    """ProxsuiteBackend's default (compiled="auto") resolves to the Python loop, as where the C++ one is not
    built (its one warning already said)."""
    monkeypatch.setitem(sys.modules, CASCADE_EXTENSION, None)
    monkeypatch.setattr(_extensions, "_warned", True)
DAMPING = 1e-4
TOL = 1e-6
REF_RELAX = 1e-10
N = 7


# ---------------------------------------------------------------- reference
def reference(levels, damping=DAMPING):
    """Eq. 5 for one element: levels = [(A (m,n), lower (m,), upper (m,))]."""
    n = levels[0][0].shape[1]
    frozen, slacks, qdot = [], [], None
    for A, lo, up in levels:
        m = A.shape[0]
        P = np.diag(np.concatenate([np.full(n, damping), np.ones(m)]))
        G, h, Ae, be = [], [], [], []

        def add(row, lower, upper, G=G, h=h):   # binds this level's lists, not a later level's
            if np.isfinite(upper):
                G.append(row), h.append(upper)
            if np.isfinite(lower):
                G.append(-row), h.append(-lower)

        for Af, lf, uf in frozen:
            for j in range(Af.shape[0]):
                add(np.concatenate([Af[j], np.zeros(m)]), lf[j] - REF_RELAX, uf[j] + REF_RELAX)
        rows = np.hstack([A, -np.eye(m)])
        for j in range(m):
            if lo[j] == up[j]:
                Ae.append(rows[j]), be.append(lo[j])
            else:
                add(rows[j], lo[j], up[j])
        x = solve_qp(P, np.zeros(n + m), np.array(G) if G else None, np.array(h) if h else None,
                     np.array(Ae) if Ae else None, np.array(be) if be else None, solver="quadprog")
        assert x is not None, "reference solve failed"
        qdot, w = x[:n], x[n:]
        frozen.append((A, lo + w, up + w))
        slacks.append(w)
    return qdot, slacks


# ---------------------------------------------------------------- problems
def random_rows(rng, m, n=N, x=None):
    """m rows of random kinds: equality, upper, lower, double-bounded, inactive.
    With ``x`` the bounds hold at x (a feasible level), else they are random."""
    A = rng.standard_normal((m, n))
    kind = rng.integers(0, 5, size=m) if x is None else rng.integers(0, 4, size=m)
    c = A @ x if x is not None else rng.standard_normal(m)
    gap = np.abs(rng.standard_normal(m)) + 0.1
    lo = np.select([kind == 0, kind == 1, kind == 2, kind == 3], [c, np.full(m, -np.inf), c - gap, c - gap], -np.inf)
    up = np.select([kind == 0, kind == 1, kind == 2, kind == 3], [c, c + gap, np.full(m, np.inf), c + gap], np.inf)
    if x is None:   # random, not necessarily consistent bounds: shift them off
        lo, up = lo + rng.standard_normal(m), up
        up = np.where(kind == 0, lo, up)
        up = np.maximum(up, lo)
    return A, lo, up


def random_hierarchy(rng, feasible: bool, n_levels=None):
    P = int(n_levels or rng.integers(1, 6))
    x = rng.standard_normal(N) if feasible else None
    levels = []
    n_eq = 0
    for _ in range(P):
        m = int(rng.integers(1, 6))
        A, lo, up = random_rows(rng, m, x=x)
        if feasible:   # at most n equality rows in all: the stack stays feasible at x
            eq = lo == up
            for j in np.flatnonzero(eq):
                n_eq += 1
                if n_eq > N:
                    lo[j], up[j] = lo[j] - 0.5, up[j] + 0.5
        levels.append((A, lo, up))
    return levels


def to_levels(problems):
    """List over batch elements of [(A, lo, up)] -> batched Levels (same sizes)."""
    P = len(problems[0])
    return [Level(np.stack([pr[p][0] for pr in problems]), np.stack([pr[p][1] for pr in problems]),
                  np.stack([pr[p][2] for pr in problems])) for p in range(P)]


def assert_matches(sol, refs, batched: bool, tol=TOL):
    q = sol.qdot.numpy()
    slacks = [w.numpy() for w in sol.slacks]
    if not batched:
        q, slacks = q[None], [w[None] for w in slacks]
    for b, (q_ref, w_ref) in enumerate(refs):
        np.testing.assert_allclose(q[b], q_ref, atol=tol, rtol=0, err_msg=f"qdot, batch {b}")
        for p, w in enumerate(w_ref):
            np.testing.assert_allclose(slacks[p][b], w, atol=tol, rtol=0, err_msg=f"slack level {p}, batch {b}")


# ---------------------------------------------------------------- against the reference
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("feasible", [True, False])
def test_random_unbatched_matches_reference(backend, feasible):
    rng = np.random.default_rng(10 + feasible)
    solver = CascadeSolver(backend, damping=DAMPING)
    for _ in range(25):
        problem = random_hierarchy(rng, feasible)
        sol = solve_cascade([Level(*lvl) for lvl in problem], damping=DAMPING, solver=backend)
        assert sol.qdot.shape == (N,) and [w.shape for w in sol.slacks] == [(lvl[0].shape[0],) for lvl in problem]
        assert_matches(sol, [reference(problem)], batched=False)
        # the reused solver (warm starts across unrelated problems) agrees too
        assert_matches(solver.solve([Level(*lvl) for lvl in problem]), [reference(problem)], batched=False)


@pytest.mark.parametrize("backend", BACKENDS)
def test_random_batched_matches_reference(backend):
    rng = np.random.default_rng(3)
    B = 4
    for _ in range(8):
        P = int(rng.integers(1, 6))
        sizes = rng.integers(1, 6, size=P)
        problems = []
        for b in range(B):   # same sizes, different data and row kinds per element
            x = rng.standard_normal(N) if b % 2 else None
            problems.append([random_rows(rng, int(m), x=x) for m in sizes])
        sol = solve_cascade(to_levels(problems), damping=DAMPING, solver=backend)
        assert sol.qdot.shape == (B, N)
        assert_matches(sol, [reference(pr) for pr in problems], batched=True)


def test_proxsuite_parallel_batch_matches_reference():
    """solve_in_parallel over the BatchQP (forced for a small batch), warm-started."""
    rng = np.random.default_rng(13)
    solver = CascadeSolver("proxsuite", num_threads=2, parallel_min=2)
    for _ in range(3):
        problems = [[random_rows(rng, m) for m in (4, 3, 5)] for _ in range(6)]
        assert_matches(solver.solve(to_levels(problems)), [reference(pr) for pr in problems], batched=True)


def test_backends_agree_with_each_other():
    rng = np.random.default_rng(5)
    for _ in range(10):
        levels = [Level(*lvl) for lvl in random_hierarchy(rng, feasible=False, n_levels=4)]
        sols = [solve_cascade(levels, solver=b) for b in BACKENDS]
        for s in sols[1:]:
            torch.testing.assert_close(s.qdot, sols[0].qdot, atol=TOL, rtol=0)
            for w, w0 in zip(s.slacks, sols[0].slacks, strict=True):
                torch.testing.assert_close(w, w0, atol=TOL, rtol=0)


# ---------------------------------------------------------------- active-set guesses (active_set.py)
@pytest.mark.parametrize("backend", ["proxsuite", "daqp"])
def test_active_set_guesses_answer_only_where_they_hold(backend):
    """A reach-like stack: loose or tight two-sided rows (met at q̇ = 0, so that level
    is skipped), then three equality rows. Elements whose frozen rows do not bind get
    the closed form (solved, 0 iterations), the others a QP; at the next, slightly moved
    step the rows that bound then answer those too. All match the reference, and the
    same backend without guesses."""
    rng = np.random.default_rng(21)
    B = 8
    gaps = np.where(np.arange(B) % 2 == 0, 1e3, 1e-2)   # even elements: the rows never bind
    problems = []
    for b in range(B):
        A1, A2 = rng.standard_normal((6, N)), rng.standard_normal((3, N))
        t = rng.standard_normal(3)
        problems.append([(A1, np.full(6, -gaps[b]), np.full(6, gaps[b])), (A2, t, t)])
    levels = to_levels(problems)
    solver = CascadeSolver(backend, guess_active_set=True)
    sol = solver.solve(levels)
    assert_matches(sol, [reference(pr) for pr in problems], batched=True)
    off = solve_cascade(levels, solver=CascadeSolver(backend, guess_active_set=False))
    torch.testing.assert_close(sol.qdot, off.qdot, atol=TOL, rtol=0)
    info = sol.info[1]
    assert info.solved.all() and not sol.info[0].solved.any()
    closed = info.iterations == 0
    np.testing.assert_array_equal(closed, gaps > 1)   # taken exactly where nothing binds
    assert (off.info[1].iterations[closed] > 0).all()   # ... where the QP path does iterate
    # The closed form is the exact optimum: on the loose elements no frozen row matters,
    # so it equals the regularized least-squares answer to rounding.
    for b in np.flatnonzero(closed):
        A2, t = problems[b][1][0], problems[b][1][1]
        q_ls = np.linalg.solve(DAMPING * np.eye(N) + A2.T @ A2, A2.T @ t)
        np.testing.assert_allclose(sol.qdot[b].numpy(), q_ls, atol=1e-12, rtol=0)
    # Next step, every row moved by 1e-6: the same rows bind, and the guess from the last answer holds.
    moved = [[(A + 1e-6 * rng.standard_normal(A.shape), lo, up) if p == 0 else (A, lo + 1e-6, up + 1e-6)
              for p, (A, lo, up) in enumerate(pr)] for pr in problems]
    sol2 = solver.solve(to_levels(moved))
    assert_matches(sol2, [reference(pr) for pr in moved], batched=True)
    assert (sol2.info[1].iterations == 0).all()


# ---------------------------------------------------------------- rank deficiency (the ProxSuite trap)
def test_proxsuite_answers_with_a_wrong_signed_multiplier_are_rejected():
    """The check behind the cold retries: a real ProxQP answer passes, the same answer with
    a multiplier moved to the other bound of its row (what a bad warm start once returned,
    flagged "solved") fails."""
    from types import SimpleNamespace

    import proxsuite

    from stess_torch.hierarchy.backends.proxsuite_backend import ProxsuiteBackend

    H, g = np.eye(2), np.array([-3.0, 0.5])
    C = np.eye(2)
    lo, up = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    qp = proxsuite.proxqp.dense.QP(2, 0, 2)
    qp.settings.eps_abs = 1e-11
    qp.init(H, g, None, None, C, lo, up)
    qp.solve()
    res = qp.results
    np.testing.assert_allclose(res.x, [1.0, -0.5], atol=1e-9)   # row 0 at its upper bound
    backend = ProxsuiteBackend()
    assert backend._complementary(res, C, lo, up)
    flipped = SimpleNamespace(x=np.array(res.x), z=np.array(res.z) * np.array([-1.0, 1.0]))
    assert not backend._complementary(flipped, C, lo, up)
    tiny = SimpleNamespace(x=np.array(res.x), z=np.array([2.0, 1e-90]))   # row 1 inside: 1e-90 is no violation
    assert backend._complementary(tiny, C, lo, np.array([1.0, np.inf]))


def test_proxsuite_stalled_answer_is_certified_at_its_active_set():
    """A QP recorded from a Panda Exp 3 run with the self-clearance level (tests/data): ProxQP's
    answer at the fallback tolerance carries a tolerance-sized multiplier on a row with no upper
    bound, so it fails the complementarity check; the exact KKT point at the set its other
    multipliers hold passes the checks and is the optimum DAQP (an active-set solver) finds."""
    from pathlib import Path
    from types import SimpleNamespace

    import proxsuite

    from stess_torch.hierarchy.backends.proxsuite_backend import ProxsuiteBackend

    d = np.load(Path(__file__).parent / "data" / "proxsuite_stall_qp.npz")
    H, g, C, lo, up = (d[k] for k in ("H", "g", "C", "l", "u"))
    backend = ProxsuiteBackend()
    qp = proxsuite.proxqp.dense.QP(H.shape[0], 0, C.shape[0])
    backend._init(qp, H, g, C, lo, up, False, 1e-9)   # the stall at 1e-11 takes seconds
    qp.solve()
    res = SimpleNamespace(x=np.array(qp.results.x), z=np.array(qp.results.z))
    ref = solve_qp(H, g, np.vstack([C, -C]), np.concatenate([up, -lo]), solver="daqp")
    # the certificate must not depend on ProxQP's last bits: also from an answer whose only
    # flaw is a 2e-9 multiplier on the unbounded side of a free row
    bad = SimpleNamespace(x=ref + 1e-10, z=np.where(np.arange(len(lo)) == 35, 2e-9, 0.0) + np.minimum(res.z, 0))
    for answer in (res, bad):
        x = backend._certify(H, g, C, lo, up, answer)
        assert x is not None
        np.testing.assert_allclose(x, ref, rtol=0, atol=1e-14)
    assert not backend._complementary(bad, C, lo, up)
    # an answer that names the wrong active set (here: none binds) is no certificate
    wrong = SimpleNamespace(x=ref, z=np.where(np.arange(len(lo)) == 0, -1e-3, 0.0))
    assert backend._certify(H, g, C, lo, up, wrong) is None


def _as_equality_level(H, g, F, lo, up):
    """A recorded QP (min ½xᵀHx + gᵀx s.t. lo <= F x <= up, H = damping·I + MᵀM) as the reduced
    equality level that packs to it (rows M, targets 0), and DAQP's optimum of what it packs to."""
    from stess_torch.hierarchy.backends import ReducedLevel

    lam, V = np.linalg.eigh(H - DAMPING * np.eye(len(g)))
    M = np.sqrt(lam[lam > 1e-10])[:, None] * V[:, lam > 1e-10].T
    m, f = len(M), len(lo)
    C = np.vstack([F, M])
    lo_, up_ = np.concatenate([lo, np.zeros(m)]), np.concatenate([up, np.zeros(m)])
    prob = ReducedLevel(3, np.array([0]), DAMPING, g[None], C[None], lo_[None], up_[None], f,
                        np.ones((1, m), bool), np.ones((1, m), bool))
    Hp = DAMPING * np.eye(len(g)) + M.T @ M   # what the backend packs
    return prob, solve_qp(Hp, g, np.vstack([F, -F]), np.concatenate([up, -lo]), solver="daqp")


def _recorded(name, tag=""):
    from pathlib import Path

    d = np.load(Path(__file__).parent / "data" / name)
    return [_as_equality_level(*(d[f"{k}{j}{tag}"] for k in ("H", "g", "C", "l", "u")))
            for j in range(len(d.files) // (5 if not tag else 10))]


def _primal_stall_levels():
    """The QPs of tests/data/proxsuite_primal_stall_qps.npz (Panda Exp 3 with the self-clearance
    level: movement and projection levels, 6-7 variables under 39-40 frozen rows)."""
    return _recorded("proxsuite_primal_stall_qps.npz")


def _stack(probs):
    """One ReducedLevel of several elements with the same shape."""
    from stess_torch.hierarchy.backends import ReducedLevel

    c, C, lo, hi, eq, active = (np.concatenate([getattr(p, name) for p in probs])
                                for name in ("c", "C", "lo", "hi", "eq", "active"))
    return ReducedLevel(probs[0].level, np.arange(len(probs)), DAMPING, c, C, lo, hi, probs[0].f, eq, active)


def test_proxsuite_many_row_levels_do_not_stall():
    """Recorded QPs on which ProxSuite's primal factorization (its automatic choice from ~3 rows per
    variable on) stalled: 1,593 to 725,852 inner iterations, three at max_iter. The backend gives
    such shapes a primal-dual QP: solved in a few iterations, and the polished answer is DAQP's."""
    import proxsuite

    from stess_torch.hierarchy.backends.proxsuite_backend import ProxsuiteBackend

    levels = _primal_stall_levels()
    assert len(levels) == 6
    for prob, ref in levels:
        backend = ProxsuiteBackend(damping=DAMPING)
        z, iters = backend.solve_reduced(prob, 1)
        assert iters[0] <= 30, iters
        np.testing.assert_allclose(z[0], ref, rtol=0, atol=1e-12)
        qp = backend._levels[prob.level].slot[0]
        assert qp.which_dense_backend() == proxsuite.proxqp.dense.DenseBackend.PrimalDualLDLT
        assert backend.retries == backend.exact == backend.polish_misses == 0
    # A batch that goes to solve_in_parallel: the QPs outside the BatchQP are solved too.
    same = [(p, r) for p, r in levels if p.r == levels[1][0].r]
    backend = ProxsuiteBackend(damping=DAMPING, parallel_min=2, num_threads=2)
    for _ in range(2):   # cold, then warm-started
        z, iters = backend.solve_reduced(_stack([p for p, _ in same]), len(same))
        assert (iters <= 30).all(), iters
        np.testing.assert_allclose(z, np.stack([r for _, r in same]), rtol=0, atol=1e-12)
        backend.solves += 1


def test_proxsuite_warm_start_from_a_small_mu_in_starts_from_the_default_penalties():
    """Pairs of consecutive movement-level QPs of that Panda run (tests/data): a warm start that
    inherits mu_in = 1e-8 (where ProxQP leaves it after a long run of warm starts) failed on each
    second QP and went to the cold retry (alone: 9,000 to 47,000 inner iterations). The backend
    restarts such a QP's penalties (mu_in <= 1e-5) from the defaults, keeping x, y, z: a few
    iterations, no retry, and the optimum."""
    from stess_torch.hierarchy.backends.proxsuite_backend import ProxsuiteBackend

    pairs = list(zip(_recorded("proxsuite_warm_mu_qps.npz", "a"), _recorded("proxsuite_warm_mu_qps.npz", "b"),
                     strict=True))
    assert len(pairs) == 3
    for (first, _), (second, ref) in pairs:
        backend = ProxsuiteBackend(damping=DAMPING)
        backend.solves = 1
        backend.solve_reduced(first, 1)
        qp = backend._levels[first.level].slot[0]
        qp.update(mu_in=1e-8)   # as a long run of warm starts leaves it
        backend.solves = 2      # the next control step: a warm start
        z, iters = backend.solve_reduced(second, 1)
        assert backend.retries == 0 and iters[0] <= 30, iters
        np.testing.assert_allclose(z[0], ref, rtol=0, atol=1e-12)


def _rank_deficient_stacks():
    rng = np.random.default_rng(7)
    J = rng.standard_normal((3, N))
    t1, t2 = rng.standard_normal(3), rng.standard_normal(3)
    big = rng.standard_normal((9, N))
    b9 = rng.standard_normal(9)
    stacks = {
        # the same 3 rows twice, different targets, then a lower level
        "same_rows_twice": [(J, t1, t1), (J, t2, t2), (rng.standard_normal((2, N)), np.zeros(2), np.zeros(2))],
        # more equality rows than joints, then more rows
        "overdetermined": [(big, b9, b9), (rng.standard_normal((3, N)), -np.ones(3), np.ones(3)),
                           (J, t1, t1)],
        # exact duplicates with conflicting targets inside one level
        "duplicate_rows": [(np.vstack([J, J]), np.r_[t1, t2], np.r_[t1, t2]), (J[:2] + 0.1, t2[:2], t2[:2])],
        # 5 + 4 equality rows exhaust the 7 joints: the last level has no freedom left
        "fully_pinned": [(rng.standard_normal((5, N)), t1[[0, 1, 2, 0, 1]], t1[[0, 1, 2, 0, 1]]),
                         (rng.standard_normal((4, N)), np.r_[t2, 1.0], np.r_[t2, 1.0]),
                         (J, -np.ones(3), np.ones(3))],
        # one-sided rows violated at level 1 frozen into a near-degenerate vertex
        "violated_inequalities": [(np.vstack([J, -J]), np.ones(6), np.full(6, np.inf)),
                                  (J + 0.01, t1, t1), (np.eye(N), -np.ones(N), np.ones(N))],
    }
    return stacks


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", list(_rank_deficient_stacks()))
def test_rank_deficient_stacks_match_reference(backend, name):
    problem = _rank_deficient_stacks()[name]
    sol = solve_cascade([Level(*lvl) for lvl in problem], solver=backend)
    q_ref, w_ref = reference(problem)
    assert_matches(sol, [(q_ref, w_ref)], batched=False)
    if name == "fully_pinned":   # nothing left to move: the last level keeps level 2's answer
        assert not sol.info[2].solved[0] or sol.info[2].iterations[0] == 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_rank_deficient_batched_mixed_patterns(backend):
    """Batch elements whose equality rows (hence null spaces and QP shapes) differ."""
    stacks = _rank_deficient_stacks()
    base = stacks["same_rows_twice"]
    other = [(A, np.where(lo == up, lo - 0.3, lo), np.where(lo == up, up + 0.3, up)) for A, lo, up in base]
    problems = [base, other, base]
    sol = solve_cascade(to_levels(problems), solver=backend)
    assert_matches(sol, [reference(pr) for pr in problems], batched=True)


@pytest.mark.parametrize("backend", BACKENDS)
def test_degenerate_infeasible_stacks_match_reference(backend):
    """Five infeasible levels: violated one-sided rows freeze into degenerate vertices
    (more active frozen rows than free directions). This is where default ProxQP
    settings report false "primal infeasible" verdicts (seed 20: 1 of these 200
    with eps_primal_inf = 1e-4, 17 through qpsolvers) and eps_abs = 1e-9 drifts
    by up to 4e-6."""
    rng = np.random.default_rng(20)
    for _ in range(200):
        problem = random_hierarchy(rng, feasible=False, n_levels=5)
        assert_matches(solve_cascade([Level(*lvl) for lvl in problem], solver=backend),
                       [reference(problem)], batched=False)


@pytest.mark.parametrize("backend", BACKENDS)
def test_reduced_levels_keep_the_previous_answer_feasible(backend):
    """Design invariant: every QP handed to a solver has z = 0 (q̇ = q̇_prev) inside
    its frozen intervals exactly, so no level can be infeasible."""
    solver = CascadeSolver(backend)
    inner = solver.backend.solve_reduced
    seen = []

    def spy(prob, batch_size):
        seen.append(prob.level)
        assert np.all(prob.F_lo <= 0.0) and np.all(prob.F_hi >= 0.0)
        return inner(prob, batch_size)

    solver.backend.solve_reduced = spy
    rng = np.random.default_rng(12)
    for _ in range(20):
        solver.solve([Level(*lvl) for lvl in random_hierarchy(rng, feasible=False, n_levels=4)])
    assert max(seen) == 3


# ---------------------------------------------------------------- strict priority
@pytest.mark.parametrize("backend", BACKENDS)
def test_lower_levels_never_change_higher_slacks(backend):
    rng = np.random.default_rng(11)
    tol = 1e-7
    for _ in range(15):
        problem = random_hierarchy(rng, feasible=False, n_levels=4)
        full = solve_cascade([Level(*lvl) for lvl in problem], solver=backend)
        q = full.qdot.numpy()
        for p in range(1, 4):
            part = solve_cascade([Level(*lvl) for lvl in problem[:p]], solver=backend)
            for i in range(p):
                np.testing.assert_allclose(full.slacks[i].numpy(), part.slacks[i].numpy(), atol=TOL, rtol=0)
        # the final q̇ keeps every higher level inside its frozen interval, so no
        # higher row is violated by more than its slack
        for i, (A, lo, up) in enumerate(problem[:-1]):
            w = full.slacks[i].numpy()
            v = A @ q
            assert np.all(v >= lo + w - tol) and np.all(v <= up + w + tol), f"level {i} frozen rows violated"
            viol = np.abs(v - np.clip(v, lo, up))
            assert np.all(viol <= np.abs(w) + tol)


# ---------------------------------------------------------------- infeasible top level
@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_top_level_gives_least_squares_slack(backend):
    rng = np.random.default_rng(2)
    A = rng.standard_normal((10, N))     # 10 equality rows, 7 joints: no exact solution
    b = rng.standard_normal(10)
    sol = solve_cascade([Level(A, b, b)], damping=DAMPING, solver=backend)
    # analytic answer of ½‖Aq - b‖² + ½·damping·‖q‖²
    q = np.linalg.solve(A.T @ A + DAMPING * np.eye(N), A.T @ b)
    np.testing.assert_allclose(sol.qdot.numpy(), q, atol=TOL, rtol=0)
    np.testing.assert_allclose(sol.slacks[0].numpy(), A @ q - b, atol=TOL, rtol=0)
    # and, the damping being small, the least-squares residual
    q_ls = np.linalg.lstsq(A, b, rcond=None)[0]
    np.testing.assert_allclose(sol.slacks[0].numpy(), A @ q_ls - b, atol=1e-3, rtol=0)
    assert np.linalg.norm(sol.slacks[0].numpy()) > 0.1


@pytest.mark.parametrize("backend", BACKENDS)
def test_contradicting_inequalities_split_the_violation(backend):
    a = np.array([[1.0, 2, 0, 0, 0, 0, 1]])
    # a q >= 1 and -a q >= 1 cannot both hold: by symmetry q = 0, w = (-1, -1)
    lvl = Level(np.vstack([a, -a]), np.ones(2), np.full(2, np.inf))
    rng = np.random.default_rng(0)
    below = Level(rng.standard_normal((2, N)), np.ones(2), np.ones(2))
    sol = solve_cascade([lvl, below], solver=backend)
    np.testing.assert_allclose(sol.slacks[0].numpy(), [-1.0, -1.0], atol=TOL)
    np.testing.assert_allclose(a @ sol.qdot.numpy(), [0.0], atol=TOL)


# ---------------------------------------------------------------- warm starts
def _slow_sequence(T=100, B=2, seed=4):
    rng = np.random.default_rng(seed)
    A0 = [rng.standard_normal((B, m, N)) for m in (7, 6, 3)]
    A1 = [rng.standard_normal((B, m, N)) * 0.3 for m in (7, 6, 3)]
    seq = []
    for t in range(T):
        s = np.sin(0.05 * t)
        A = [a0 + s * a1 for a0, a1 in zip(A0, A1, strict=True)]
        lim = 0.5 + 0.3 * np.cos(0.04 * t)
        # rows 0, 1 are sometimes > 0 (level 2 violated at q̇ = 0, it needs a QP)
        clear = np.where(np.arange(6) < 2, -0.25 + 0.3 * np.sin(0.07 * t + np.arange(6)), -0.2)
        target = np.stack([np.sin(0.03 * t + np.arange(3))] * B)
        seq.append([Level(A[0], np.full((B, 7), -lim), np.full((B, 7), lim)),
                    Level(A[1], np.broadcast_to(clear, (B, 6)), np.full((B, 6), np.inf)),
                    Level(A[2], target, target)])
    return seq


@pytest.mark.parametrize("backend", ["proxsuite", "daqp"])
def test_warm_started_sequence_matches_cold_solves(backend):
    seq = _slow_sequence()
    solver = CascadeSolver(backend)
    solved_levels = np.zeros(3)
    iters_warm = iters_cold = 0
    for levels in seq:
        warm = solver.solve(levels)
        cold = solve_cascade(levels, solver=backend)
        iters_warm += sum(int(info.iterations.sum()) for info in warm.info)
        iters_cold += sum(int(info.iterations.sum()) for info in cold.info)
        torch.testing.assert_close(warm.qdot, cold.qdot, atol=TOL, rtol=0)
        for w, c in zip(warm.slacks, cold.slacks, strict=True):
            torch.testing.assert_close(w, c, atol=TOL, rtol=0)
        solved_levels += [info.solved.any() for info in warm.info]
    # the sequence exercises both skipped and solved levels
    assert solved_levels[0] == 0 and 0 < solved_levels[1] < len(seq) and solved_levels[2] == len(seq)
    # the QP objects were kept and warm-started: far fewer iterations than cold
    assert iters_warm < 0.7 * iters_cold, (iters_warm, iters_cold)


@pytest.mark.parametrize("backend", BACKENDS)
def test_solver_rebuilds_when_sizes_change(backend):
    rng = np.random.default_rng(8)
    solver = CascadeSolver(backend)
    for P, m in [(3, 4), (3, 4), (2, 5), (3, 4)]:
        problem = [random_rows(rng, m) for _ in range(P)]
        assert_matches(solver.solve([Level(*lvl) for lvl in problem]), [reference(problem)], batched=False)


# ---------------------------------------------------------------- API, validation, failures
def test_level_validation_names_the_culprit():
    A = np.zeros((2, 3, N))
    with pytest.raises(ValueError, match=r"Level 'reach'.*'lower'.*\(2, 4\).*expected"):
        Level(A, np.zeros((2, 4)), np.zeros((2, 3)), name="reach")
    with pytest.raises(ValueError, match=r"'upper'.*shape \(5,\)"):
        Level(A, np.zeros(3), np.zeros(5))
    with pytest.raises(ValueError, match=r"'A' must be"):
        Level(np.zeros(N), np.zeros(1), np.zeros(1))
    bad = A.copy()
    bad[1, 2, 4] = np.nan
    with pytest.raises(ValueError, match=r"'A'.*non-finite.*batch 1, row 2, column 4"):
        Level(bad, np.zeros(3), np.zeros(3))
    bad[1, 2, 4] = np.inf
    with pytest.raises(ValueError, match=r"'A'.*non-finite"):
        Level(bad, np.zeros(3), np.zeros(3))
    lo = np.zeros((2, 3))
    lo[0, 1] = np.nan
    with pytest.raises(ValueError, match=r"'lower' is NaN at batch 0, row 1"):
        Level(A, lo, np.ones((2, 3)))
    lo = np.zeros((2, 3))
    lo[1, 2] = 2.0
    with pytest.raises(ValueError, match=r"lower > upper at row 2, batch 1: lower=2\.0, upper=1\.0"):
        Level(A, lo, np.ones((2, 3)))
    with pytest.raises(ValueError, match=r"unsatisfiable"):
        Level(A[0], np.full(3, np.inf), np.full(3, np.inf))
    # inactive rows are fine
    Level(A[0], np.full(3, -np.inf), np.full(3, np.inf))


def test_cascade_validation_names_the_level():
    ok = Level(np.ones((2, 1, N)), np.zeros((2, 1)), np.ones((2, 1)))
    with pytest.raises(ValueError, match=r"level 1: argument 'A' has n=6 columns, expected n=7"):
        solve_cascade([ok, Level(np.ones((2, 1, 6)), np.zeros((2, 1)), np.ones((2, 1)))])
    with pytest.raises(ValueError, match=r"level 1: batch size 3, expected B=2"):
        solve_cascade([ok, Level(np.ones((3, 1, N)), np.zeros((3, 1)), np.ones((3, 1)))])
    with pytest.raises(ValueError, match=r"unknown cascade backend 'osqp'"):
        CascadeSolver("osqp")
    with pytest.raises(ValueError, match=r"damping must be"):
        CascadeSolver("daqp", damping=0.0)
    with pytest.raises(ValueError, match=r"unknown settings"):
        CascadeSolver("proxsuite", not_a_setting=1)
    with pytest.raises(ValueError, match=r"damping=0.1 differs"):
        solve_cascade([ok], damping=0.1, solver=CascadeSolver("daqp"))


@pytest.mark.parametrize("backend, option", [("proxsuite", {"max_iter": 1, "exact_fallback": False}),
                                             ("daqp", {"iter_limit": 1}), ("naive", {"max_iter": 1})])
def test_forced_non_convergence_raises(backend, option):
    rng = np.random.default_rng(1)
    problem = [random_rows(rng, 6), (rng.standard_normal((5, N)), np.ones(5), np.full(5, np.inf)),
               (rng.standard_normal((4, N)), np.ones(4), np.ones(4))]
    with pytest.raises(SolverError) as err:
        solve_cascade([Level(*lvl) for lvl in problem], solver=backend, **option)
    e = err.value
    assert e.batch_index == 0 and 0 <= e.level < 3 and str(e.level) in str(e) and str(e.status) in str(e)


def test_proxsuite_failures_fall_back_to_daqp_and_match_the_reference():
    """ProxQP held to one iteration fails every QP; each then gets DAQP's exact answer, and the
    cascade still equals the independent reference (qpsolvers, level by level)."""
    rng = np.random.default_rng(1)
    problem = [random_rows(rng, 6), (rng.standard_normal((5, N)), np.ones(5), np.full(5, np.inf)),
               (rng.standard_normal((4, N)), np.ones(4), np.ones(4))]
    solver = CascadeSolver("proxsuite", damping=DAMPING, max_iter=1, guess_active_set=False, skip_satisfied=False)
    sol = solver.solve([Level(*lvl) for lvl in problem])
    assert solver.backend.exact > 0
    assert_matches(sol, [reference(problem)], batched=False)


def test_torch_in_torch_out_and_unbatched_levels_broadcast():
    rng = np.random.default_rng(6)
    A = torch.tensor(rng.standard_normal((3, 2, N)), dtype=torch.float32)
    lo = torch.zeros(3, 2, dtype=torch.float32)
    shared = Level(torch.eye(N, dtype=torch.float32), -torch.ones(N), torch.ones(N))   # unbatched, shared
    sol = solve_cascade([shared, Level(A, lo, lo + 1.0)], solver="daqp")
    assert sol.qdot.dtype == torch.float32 and sol.qdot.shape == (3, N)
    assert sol.slacks[0].shape == (3, N) and sol.slacks[1].shape == (3, 2)
    ref = reference([(np.eye(N), -np.ones(N), np.ones(N)),
                     (A[1].double().numpy(), np.zeros(2), np.ones(2))])
    np.testing.assert_allclose(sol.qdot[1].double().numpy(), ref[0], atol=1e-5)
    # requires_grad inputs are accepted, and the answer carries their gradients (issue 5;
    # checked against finite differences in test_differentiable.py)
    Ag = torch.tensor(rng.standard_normal((2, N)), requires_grad=True)
    out = solve_cascade([Level(Ag, torch.zeros(2), torch.zeros(2))], solver="proxsuite")
    assert out.qdot.shape == (N,) and out.qdot.dtype == torch.float64 and out.qdot.requires_grad


def test_inactive_rows_and_empty_levels_are_skipped():
    rng = np.random.default_rng(9)
    A = rng.standard_normal((4, N))
    inactive = Level(A, np.full(4, -np.inf), np.full(4, np.inf))
    reach = Level(A[:2], np.ones(2), np.ones(2))
    for backend in BACKENDS:
        sol = solve_cascade([inactive, reach, inactive], solver=backend)
        assert not sol.info[0].solved.any() and not sol.info[2].solved.any()
        np.testing.assert_array_equal(sol.slacks[0].numpy(), 0.0)
        q_ref, _ = reference([(A[:2], np.ones(2), np.ones(2))])
        np.testing.assert_allclose(sol.qdot.numpy(), q_ref, atol=TOL)


def _forget_problem(shift: float) -> list:
    """Two elements: a box level, then an equality level it conflicts with (a QP for each)."""
    rng = np.random.default_rng(0)
    A0 = rng.normal(size=(2, 6, 7))
    A1, b1 = rng.normal(size=(2, 3, 7)), rng.normal(size=(2, 3)) * 3 + shift
    return [(A0, np.full((2, 6), -0.3), np.full((2, 6), 0.3)), (A1, b1, b1)]


@pytest.mark.parametrize("backend", ["proxsuite", "daqp"])
def test_forget_cold_starts_only_the_named_elements(backend):
    """forget([1]): element 1 solves as a fresh solver would, element 0 keeps its warm start."""
    def iterations(sol) -> list[int]:
        return [int(sum(info.iterations[b] for info in sol.info)) for b in range(2)]

    warm = CascadeSolver(backend)
    warm.solve(_forget_problem(0.0))
    w = warm.solve(_forget_problem(0.05))
    c = CascadeSolver(backend).solve(_forget_problem(0.05))
    part = CascadeSolver(backend)
    part.solve(_forget_problem(0.0))
    part.forget([1])
    p = part.solve(_forget_problem(0.05))
    torch.testing.assert_close(p.qdot, c.qdot, atol=1e-8, rtol=0)
    if backend == "proxsuite":   # ProxQP's iterations tell a warm start from a cold one
        assert iterations(w)[1] != iterations(c)[1]
        assert iterations(p) == [iterations(w)[0], iterations(c)[1]]
