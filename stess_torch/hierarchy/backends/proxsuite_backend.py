"""ProxSuite backend (default): dense ProxQP objects kept per level and batch element.

A reduced level (see base.py) becomes, in x = (z, w_I):

    min ½ xᵀ diag(damping·I + M_EᵀM_E, I) x + (c - M_Eᵀ b_E, 0)ᵀ x
    s.t. [F_lo; M_lo_I] <= [[F, 0], [M_I, -I]] x <= [F_hi; M_hi_I]

Equality rows of the level are folded into the cost (w_E = M_E z - b_E exactly),
so only inequality rows carry a slack variable; all constraints are box rows
l <= Cx <= u (no equality block: the frozen equalities were eliminated).
The packing is ``proxsuite_pack.py``; the checks and rescues of the answers
(complementarity, certified active set, DAQP, polish) ``proxsuite_answers.py``; what
is used of ProxSuite's QP objects (Protocols: proxsuite is untyped) ``proxsuite_qp.py``.

Accuracy: the q̇ directions no row acts on have curvature ``damping`` only, so
a dual residual ε moves q̇ by ε/damping. eps_abs = 1e-11 keeps that below
1e-7 for damping 1e-4 (at 1e-9, answers drifted by up to 1e-5 on the test
hierarchies). The duality-gap check rejects warm starts that stop at a
stationary but non-complementary point (without it: errors of 3e-6 at 1e-11,
and of 2e-2 at 1e-9, on slowly varying sequences).
An answer that is not "solved", or not complementary, is retried cold and then rescued as
``proxsuite_answers.py`` describes (certified active set, DAQP, else ``SolverError``). A new QP,
and one whose last answer is older than the previous control step, starts cold.

Repeatability: every answer is then polished, i.e. replaced by the exact KKT point
at the active set it identifies (``_polish``), because ProxSuite's own last bits
depend on where its workspace lies in memory (docs/scale.md, "Bit for bit").
``polish=False`` turns that off (answers eps_abs-accurate, not repeatable).

Batches: one ``BatchQP`` per level, one slot per element, solved with
``solve_in_parallel``; a slot is only ever appended (never past the reserved
capacity, so the QP references stay valid) and the level's batch is rebuilt
when an element's problem changes shape.

Factorization: ProxSuite factorizes a QP either the primal way (PrimalLDLT:
H + rho·I + C_AᵀC_A/mu_in over the active rows) or the primal-dual way
(PrimalDualLDLT: the whole KKT matrix). ``BatchQP.init_qp_in_place`` always takes
ProxSuite's automatic choice, the primal one from about 3 rows per variable on. On
the Panda's stacks with the self-clearance level (7 variables, 39-41 rows) its
semi-smooth Newton stalled there: the linear solves' residual stayed at ~1e-8,
above the inner loop's target (eps_abs) but below the 1e-6 at which ProxSuite
refactorizes, and the inner residual stalled with it, so every outer iteration ran
to max_iter_in (1,500): one QP took 725,852 inner iterations (7 s), DAQP solves it
in a few. Such shapes get a primal-dual QP of their own instead (``_new_qp``; not in
the batch, so solved one by one also where the batch goes to ``solve_in_parallel``):
the 86 recorded QPs of that stack then take at most 8 iterations each
(docs/scale.md, "Why ProxQP was slow there"). Shapes that ProxSuite factorizes
primal-dual anyway (fewer rows: the YuMi's levels) stay in the batch, as before.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from functools import cache

import numpy as np
import proxsuite

from ..._extensions import resolve_switch
from ...errors import InputError
from .active_set import multiplier_gaps
from .base import CascadeBackend, ReducedLevel
from .compiled_cascade import CASCADE_EXTENSION, build_hint
from .proxsuite_answers import Answer, Gaps, certify, complementary, exact, polish_answers
from .proxsuite_pack import LevelPacking, Packed
from .proxsuite_qp import DenseQP, QPInfo, QPResults

__all__ = ["ProxsuiteBackend"]

_dense = proxsuite.proxqp.dense
_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
_WARM = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
_COLD = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
_PRIMAL_DUAL = _dense.DenseBackend.PrimalDualLDLT
# A warm start keeps the last solve's penalties. One whose mu_in was driven down to this
# (ProxQP's own "small mu_in" in its cold-restart rule; its floor mu_min_in is 1e-8) starts
# from the defaults instead: inherited by the next control step's changed QP, mu_in = 1e-8 made
# warm starts of the movement level take 469 inner iterations on average on the Panda stack
# with self-clearance (up to 8,855) and 82 on YuMi Exp 2 (up to 2,583), against 4-5 for the
# others (docs/scale.md).
_MU_IN_SMALL = 1e-5

# The ProxQP settings the compiled loop (_cascade.cpp) knows; passed with ProxQP's own defaults.
_COMPILED_SETTINGS = ("eps_abs", "eps_rel", "check_duality_gap", "eps_duality_gap_abs", "eps_duality_gap_rel",
                      "eps_primal_inf", "eps_dual_inf", "default_rho", "default_mu_eq", "default_mu_in",
                      "max_iter", "max_iter_in")

DEFAULT_SETTINGS = {
    "eps_abs": 1e-11,
    "eps_rel": 0.0,
    "check_duality_gap": True,
    "eps_duality_gap_abs": 1e-11,
    "eps_duality_gap_rel": 0.0,
    # z = 0 is feasible by construction: an infeasibility verdict is never right.
    "eps_primal_inf": 1e-15,
    "max_iter": 500,     # a stall (stale warm start, degenerate vertex) goes to the cold retry / DAQP sooner
}


@cache
def batch_factorizes_primal_dual(n: int, n_in: int) -> bool:
    """Whether ProxSuite's automatic choice, which ``BatchQP.init_qp_in_place`` takes, factorizes
    a QP of n variables and n_in rows the primal-dual way (asked of a QP of that shape, once)."""
    return _dense.QP(n, 0, n_in).which_dense_backend() == _PRIMAL_DUAL


def _count_option(name: str, value: object) -> int:
    """``num_threads``/``parallel_min``: an integer >= 1, else an ``InputError`` naming the option
    (both loops; int() used to take 0, negative counts and floats silently)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise InputError(f"proxsuite backend: {name} must be an integer >= 1, got {value!r}")
    return int(value)


# A QP's problem signature: (r, f, equality flags, inequality flags), or ("failed",): rebuild it
_Signature = tuple[int, int, bytes, bytes] | tuple[str]


class _LevelBatch:
    """The QP objects of one level: a BatchQP with a slot per batch element."""

    def __init__(self, batch_size: int) -> None:
        self.batch = _dense.BatchQP(batch_size)   # reserves capacity for batch_size QPs
        self.slot: list[DenseQP | None] = [None] * batch_size      # element -> QP reference
        self.sig: list[_Signature | None] = [None] * batch_size    # element -> problem signature
        self.solved_at = [-1] * batch_size        # element -> backend.solves when its QP last ran
        self.alone = [False] * batch_size         # element -> its QP is its own, outside the batch


class ProxsuiteBackend(CascadeBackend):
    """Eq. 5 level by level with ProxQP (dense). ``settings`` override
    ``DEFAULT_SETTINGS`` (any ``qp.settings`` attribute, e.g. ``max_iter``);
    ``num_threads`` is used by ``solve_in_parallel`` for levels with at least
    ``parallel_min`` QPs to solve (smaller ones are solved one by one).
    ``compiled`` ("auto", the default: wherever the extension is built, else the Python loop with one
    warning, ``_extensions.available``; True: an ``InputError`` when it is not built; False: the Python
    loop, the reference) runs the level loop in C++ (compiled_cascade.py, _cascade.cpp); there a batch
    of at least ``parallel_min`` elements is split over ``min(num_threads, B)`` threads in fixed
    contiguous chunks, and its answers are the same bit for bit whatever ``num_threads`` is (each element's QPs and warm
    starts are its own; compiled_cascade.py). Both must be integers >= 1 (``InputError`` otherwise)."""

    name = "proxsuite"

    def __init__(self, damping: float = 1e-4, skip_satisfied: bool = True, rank_tol: float = 1e-10,
                 guess_active_set: bool = True,
                 warm_start: bool = True, num_threads: int = 2, parallel_min: int = 256,
                 polish: bool = True, exact_fallback: bool = True, compiled: bool | str = "auto", **settings):
        super().__init__(damping, skip_satisfied, rank_tol, guess_active_set)
        num_threads = _count_option("num_threads", num_threads)
        parallel_min = _count_option("parallel_min", parallel_min)
        # The same options with the Python loop: the re-solve of what the C++ loop flags.
        self._twin_options = dict(damping=damping, skip_satisfied=skip_satisfied, rank_tol=rank_tol,
                                  guess_active_set=guess_active_set, warm_start=warm_start, num_threads=num_threads,
                                  parallel_min=parallel_min, polish=polish, exact_fallback=exact_fallback,
                                  compiled=False, **settings)
        self.warm_start = bool(warm_start)
        # Exact KKT solve at the active set of every answer: repeatable bit for bit (proxsuite_answers.py).
        self.polish = bool(polish)
        self.polish_misses = 0   # answers whose active set failed the KKT checks (ProxSuite's x kept)
        self.complementarity_tol = 1e-9   # |z|·distance to its bound, checked on every answer
        self.retries = 0                  # answers that needed a cold retry or more (failed or not complementary)
        self.certified = 0                # of those, kept because their active set passed the KKT checks
        self.exact = 0                    # of those, solved by DAQP instead
        self.exact_fallback = bool(exact_fallback)   # False: no DAQP, a ProxQP failure raises SolverError
        self.num_threads = num_threads
        self.parallel_min = max(2, parallel_min)   # solve_in_parallel for one QP: never worth it
        defaults = _dense.QP(1, 0, 0).settings
        bad = [k for k in settings if not hasattr(defaults, k)]
        if bad:
            raise InputError(f"proxsuite backend: unknown settings {bad}")
        self.settings = {**DEFAULT_SETTINGS, **settings}
        # the penalties a warm start from a small mu_in begins with (ProxQP's defaults unless overridden)
        self._mu_defaults = tuple(float(self.settings.get(k, getattr(defaults, k)))
                                  for k in ("default_mu_eq", "default_mu_in"))
        self._levels: dict[int, _LevelBatch] = {}
        self._packing = LevelPacking(self.damping)
        # compiled: the level loop in C++ (compiled_cascade.py); ``fallbacks`` counts the
        # elements it handed back to a Python re-solve.
        self.compiled = resolve_switch(compiled, CASCADE_EXTENSION, "proxsuite backend: compiled", build_hint)
        self.fallbacks = 0
        self._compiled = None
        if self.compiled:
            from .compiled_cascade import CompiledCascade
            full = {k: getattr(defaults, k) for k in _COMPILED_SETTINGS}
            self._compiled = CompiledCascade(self, {**full, **self.settings})

    def reset(self) -> None:
        super().reset()
        self._levels.clear()
        self._packing.clear()
        if self._compiled is not None:
            self._compiled.reset()

    def forget(self, elems: Sequence[int]) -> None:
        if self._compiled is not None:   # the C++ loop keeps its state whole: every element starts cold
            self.reset()
            return
        super().forget(elems)
        for lb in self._levels.values():
            for b in elems:   # not solved in the last call: the next one re-initialises it cold
                lb.solved_at[int(b)] = -1

    def solve(self, As, los, ups):
        if self._compiled is None:
            return super().solve(As, los, ups)
        self.solves += 1
        return self._compiled.solve(self, As, los, ups)

    def python_twin(self) -> ProxsuiteBackend:
        """A fresh (cold) Python backend with this one's options: what re-solves the elements
        the compiled loop flags."""
        return ProxsuiteBackend(**self._twin_options)

    # -- packing (proxsuite_pack.py) ---------------------------------------------
    def _pack(self, prob: ReducedLevel, sel: np.ndarray | None, eq: np.ndarray, ineq: np.ndarray) -> Packed:
        """Stacked (H, g, C, l, u) for the elements ``sel`` (None: all) sharing one row pattern."""
        return self._packing.pack(prob, sel, eq, ineq)

    def _full_H(self, H: np.ndarray | None, r: int, nv: int) -> np.ndarray:
        return self._packing.full_H(H, r, nv)

    @staticmethod
    def _new_qp(lb: _LevelBatch, b: int, n: int, n_in: int) -> DenseQP:
        """Element b's QP: a slot of the level's batch where ProxSuite factorizes its shape the
        primal-dual way, else a primal-dual QP of its own (the primal factorization stalls on
        the many-row levels: module doc, "Factorization")."""
        lb.alone[b] = not batch_factorizes_primal_dual(n, n_in)
        if lb.alone[b]:
            return _dense.QP(n, 0, n_in, False, _dense.HessianType.Dense, _PRIMAL_DUAL)
        return lb.batch.init_qp_in_place(n, 0, n_in)

    def _init(self, qp: DenseQP, H: np.ndarray, g: np.ndarray, C: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              warm: bool, eps: float | None = None) -> None:
        s = qp.settings
        for key, val in self.settings.items():
            setattr(s, key, val)
        if eps is not None:
            s.eps_abs = s.eps_duality_gap_abs = eps
        s.initial_guess = _WARM if warm else _COLD
        qp.init(H, g, None, None, C, lo, hi)

    def _retry(self, qp: DenseQP) -> QPResults:
        """A cold re-solve after a warm-started one failed: a stale warm start can stall ProxQP
        (YuMi Exp 2: 7 in 300 roll-outs hit max_iter warm, and were solved cold in 3–7 iterations)."""
        mdl = qp.model   # the QP's own (unscaled) copy of its data
        H, g, C, lo, hi = (np.array(a) for a in (mdl.H, mdl.g, mdl.C, mdl.l, mdl.u))
        self._init(qp, H, g, C, lo, hi, False)
        qp.solve()
        res = qp.results
        # Later warm starts use the normal settings again.
        self._init_settings_only(qp)
        return res

    def _init_settings_only(self, qp: DenseQP) -> None:
        s = qp.settings
        for key, val in self.settings.items():
            setattr(s, key, val)
        s.initial_guess = _WARM if self.warm_start else _COLD

    # -- solve -----------------------------------------------------------------
    def solve_reduced(self, prob: ReducedLevel, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        elems = prob.elems.tolist()
        k, r = len(elems), prob.r
        eq_all, act_all = prob.eq, prob.active
        # Elements with the same equality/inequality pattern are packed together.
        if k == 1 or ((eq_all == eq_all[0]).all() and (act_all == act_all[0]).all()):
            groups: list[np.ndarray | None] = [None]
        else:
            _, inv = np.unique(np.concatenate([eq_all, act_all], axis=1), axis=0, return_inverse=True)
            groups = [np.flatnonzero(inv.ravel() == i) for i in range(inv.max() + 1)]

        lb = self._levels.get(prob.level)
        if lb is None or len(lb.slot) != batch_size:
            lb = self._levels[prob.level] = _LevelBatch(batch_size)
        plan = []
        for sel in groups:
            i0 = 0 if sel is None else int(sel[0])
            eq = eq_all[i0]
            ineq = act_all[i0] & ~eq
            sig = (r, prob.f, eq.tobytes(), ineq.tobytes())
            idx = range(k) if sel is None else sel.tolist()
            for i in idx:
                if lb.sig[elems[i]] not in (None, sig):
                    # A changed shape: start this level's batch over (slots are append-only).
                    lb = self._levels[prob.level] = _LevelBatch(batch_size)
                    break
            plan.append((sel, eq, ineq, sig, idx))
        mu_eq, mu_in = self._mu_defaults
        work = []   # (index in prob, element, QP, its C, l, u) of the elements to solve
        cold = []   # QPs re-initialised without a warm start this call
        # One group (always at B=1): its packing buffers stay as they are until this call returns.
        keep = (lambda a: a) if len(plan) == 1 else np.copy
        for sel, eq, ineq, sig, idx in plan:
            # Packed into shared buffers: hand each group to its QPs before the next is packed.
            H, g, C, lo, hi = self._pack(prob, sel, eq, ineq)
            for j, i in enumerate(idx):
                b = elems[i]
                Hj = None if H is None else H[j]
                qp = lb.slot[b]
                if qp is None:
                    qp = self._new_qp(lb, b, g.shape[1], C.shape[1])
                    # A new QP has no previous result to start from: cold (warm from the next call).
                    self._init(qp, self._full_H(Hj, r, g.shape[1]), g[j], C[j], lo[j], hi[j], False)
                    cold.append(qp)
                    lb.slot[b], lb.sig[b] = qp, sig
                elif self.warm_start and lb.solved_at[b] == self.solves - 1:
                    if qp.results.info.mu_in <= _MU_IN_SMALL:
                        # x, y, z start warm, the penalties from their defaults (see _MU_IN_SMALL)
                        qp.update(H=Hj, g=g[j], C=C[j], l=lo[j], u=hi[j], mu_eq=mu_eq, mu_in=mu_in)
                    else:
                        qp.update(H=Hj, g=g[j], C=C[j], l=lo[j], u=hi[j])
                else:
                    # Warm starts only from the previous control step's answer: an older one (the
                    # level was skipped or guessed since) is a poor guess. On a recorded Exp 2 sequence
                    # cold starts were faster (0.58 against 0.63 ms a step) and needed fewer retries.
                    self._init(qp, self._full_H(Hj, r, g.shape[1]), g[j], C[j], lo[j], hi[j], False)
                    cold.append(qp)
                lb.solved_at[b] = self.solves
                # Copies when there are more groups: the packing buffers are shared with the next one.
                work.append((i, b, qp, keep(C[j]), keep(lo[j]), keep(hi[j]), None if Hj is None else keep(Hj),
                             keep(g[j])))
        # solve_in_parallel solves every QP of the batch, also those of elements that
        # skip this level (stale, cheap to re-solve): only worth it for most of them,
        # and only for big batches: a call can stall for a scheduler slice (~5 ms)
        # when another core is busy (B=64 with the other core loaded: 8.0 ms
        # with 2 threads, 3.0 ms serial).
        if (self.num_threads > 1 and len(work) >= self.parallel_min
                and 2 * len(work) >= lb.batch.size()):
            _dense.solve_in_parallel(lb.batch, self.num_threads)
            for _, b, qp, *_ in work:   # the QPs outside the batch
                if lb.alone[b]:
                    qp.solve()
        else:
            for _, _, qp, *_ in work:
                qp.solve()
        for qp in cold:   # warm starts again from the next call on
            self._init_settings_only(qp)

        z = np.empty((k, r))
        iters = np.empty(k, dtype=np.int64)
        answers: list[Answer] = []
        cold_ids = {id(qp) for qp in cold}
        for i, b, qp, Cj, lj, uj, Hj, gj in work:
            res = qp.results
            info = res.info
            rescued = None
            # The check's row values and gaps are the polish's too: computed once per answer.
            gaps = multiplier_gaps(Cj, lj, uj, res.x, res.z) if info.status == _SOLVED else None
            if gaps is None or not self._complementary(res, Cj, lj, uj, gaps):
                self.retries += 1
                if id(qp) not in cold_ids:   # a warm start failed: once more from cold
                    res = self._retry(qp)
                    info = res.info
                    gaps = multiplier_gaps(Cj, lj, uj, res.x, res.z) if info.status == _SOLVED else None
                if gaps is None or not self._complementary(res, Cj, lj, uj, gaps):
                    lb.sig[b] = ("failed",)   # the next call rebuilds this QP
                    Hf = self._full_H(Hj, r, len(gj))
                    if gaps is not None:
                        rescued = self._certify(Hf, gj, Cj, lj, uj, res)
                    if rescued is None:
                        rescued = self._exact(Hf, gj, Cj, lj, uj, prob.level, b, info)
            if rescued is not None:   # already the exact KKT point: nothing to polish
                z[i] = rescued[:r]
                iters[i] = info.iter
                continue
            z[i] = res.x[:r]
            iters[i] = info.iter
            if self.polish:
                answers.append((i, Hj, gj, Cj, lj, uj, res.x, res.z, gaps))
        if answers:
            self._polish(answers, r, z)
        return z, iters

    # -- answers checked, rescued, polished (proxsuite_answers.py) ---------------
    def _polish(self, answers: list[Answer], r: int, z: np.ndarray) -> None:
        self.polish_misses += polish_answers(answers, r, z, self.kkt_tol, self._full_H)

    def _certify(self, H: np.ndarray, g: np.ndarray, C: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 res: QPResults) -> np.ndarray | None:
        x = certify(H, g, C, lo, hi, res, self.kkt_tol)
        self.certified += x is not None
        return x

    def _exact(self, H: np.ndarray, g: np.ndarray, C: np.ndarray, lo: np.ndarray, hi: np.ndarray, level: int, b: int,
               info: QPInfo) -> np.ndarray:
        x = exact(H, g, C, lo, hi, level, b, info, self.name, self.exact_fallback)
        self.exact += 1
        return x

    def _complementary(self, res: QPResults, C: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                       gaps: Gaps | None = None) -> bool:
        return complementary(res, C, lo, hi, self.complementarity_tol, gaps)
