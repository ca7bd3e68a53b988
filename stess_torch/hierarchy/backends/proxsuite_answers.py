"""ProxQP's answers checked and, where they fail, rescued: complementarity, a certified active set,
DAQP; and every answer polished to the exact KKT point at its active set (repeatable bit for bit).

Any status but "solved", and any answer whose multipliers do not belong to the
bounds their rows are at (``complementary``: ProxQP once returned such a point,
1e-2 from the optimum, as "solved"), gets a cold retry if it was warm-started;
one still not answered is kept if the exact KKT point at its active set passes
the checks (``certify``), else solved by DAQP (``exact``, an active-set
method: at degenerate vertices ProxQP can creep for thousands of iterations),
else ``SolverError`` is raised.
"""

from __future__ import annotations

from collections.abc import Callable

import daqp
import numpy as np

from .active_set import multiplier_gaps, polish, polish_one
from .base import SolverError
from .proxsuite_qp import QPInfo, QPResults

__all__ = ["Gaps", "Answer", "complementary", "certify", "exact", "polish_answers"]

# active_set.multiplier_gaps of an answer: (C x, y > 0, distance of each row from its multiplier's bound)
Gaps = tuple[np.ndarray, np.ndarray, np.ndarray]
# one answer to polish: (index in z, H or None, g, C, lo, hi, x, y, gaps or None)
Answer = tuple[int, np.ndarray | None, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
               Gaps | None]


def complementary(res: QPResults, C: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float,
                  gaps: Gaps | None = None) -> bool:
    """Whether every multiplier of ``res`` belongs to a bound its row is at (capped distance × |z|).

    ProxQP has been seen to return, with status "solved" and a duality gap of
    1e-11, a warm-started point whose multiplier on a row at its upper bound
    had the lower bound's sign (|z| 5e-6, the row 14 away from that bound):
    1e-2 from the optimum. Such an answer gets the cold retries.
    """
    z = res.z
    if not len(z):
        return True
    # how far each row is from the bound its multiplier belongs to (the polish reads the same gaps)
    gap = (gaps if gaps is not None else multiplier_gaps(C, lo, hi, res.x, z))[2]
    # Capped at 1: an infinite distance times a 1e-90 multiplier is no violation. NaN fails.
    return float(np.max(np.abs(z) * np.minimum(gap, 1.0))) <= tol


def certify(H: np.ndarray, g: np.ndarray, C: np.ndarray, lo: np.ndarray, hi: np.ndarray, res: QPResults,
            kkt_tol: float) -> np.ndarray | None:
    """The exact optimum at the active set of an answer that failed ``complementary``, or None
    when that set fails the KKT checks (active_set.polish_one).

    Seen on a Panda Exp 3 level with the self-clearance rows (H's diagonal 1e-4..5e-2, g ~1e-5):
    ProxQP at eps_abs 1e-11 stalls, at 1e-9 it is "solved" with a 2e-9 multiplier on a row with
    no upper bound. That multiplier is the tolerance's noise; the held set the other multipliers
    give passes stationarity, feasibility and the signs, so the point is the optimum (2e-17
    from DAQP's), and a certified optimum needs no other check.
    """
    xp, ok = polish_one(H, g, C, lo, hi, res.x, res.z, kkt_tol)
    return xp if ok else None


def exact(H: np.ndarray, g: np.ndarray, C: np.ndarray, lo: np.ndarray, hi: np.ndarray, level: int, b: int,
          info: QPInfo, backend: str, fallback: bool) -> np.ndarray:
    """DAQP's answer where ProxQP gave none. A Panda Exp 3 movement level under the
    self-clearance rows once took ProxQP 134,337 inner iterations (1.2 s; its primal
    factorization, which such shapes no longer get: proxsuite_backend.py, "Factorization"); DAQP, an
    active-set method, lands on that vertex in 4. Raises ``SolverError`` when DAQP fails too."""
    x, flag = None, "off"
    if fallback:
        x, _, flag, _ = daqp.solve(H, g, C, hi, lo, np.zeros(len(lo), dtype=np.int32))
    if flag not in (1, 2):
        raise SolverError(level, b, info.status.name, backend,
                          f"{info.iter} iterations, primal residual {info.pri_res:.2e}, dual residual "
                          f"{info.dua_res:.2e}; DAQP's fallback exit flag {flag}")
    return np.asarray(x)


def polish_answers(answers: list[Answer], r: int, z: np.ndarray, kkt_tol: float,
                   full_H: Callable[[np.ndarray | None, int, int], np.ndarray]) -> int:
    """Replace each answer by the exact optimum at the active set it identifies (active_set.polish).

    ProxSuite's vectorized builds (AVX2, AVX-512; the package loads the best one) return
    answers that differ by up to 1e-13 with where the QP's workspace lies in memory: the
    same arrays, fresh QP objects, give two different answers; the SSE2 build does not
    (docs/scale.md, "Bit for bit"). Along a roll-out such bits grow (the RBF's most
    active kernel flips), so identical runs gave different results. The active set does
    not move with those bits, and the KKT point at it is computed here by numpy alone:
    the same inputs give the same answer. It is also exact, not eps_abs-accurate. An
    answer whose set fails the checks (a degenerate row, say) keeps ProxSuite's x.

    ``answers``: (index in z, H or None, g, C, lo, hi, x, y, gaps) per answer; z's rows are
    replaced in place. Returns how many answers kept ProxSuite's x.
    """
    if len(answers) == 1:   # B=1 and small levels: no stacking (half the cost)
        i, Hj, g, C, lo, hi, x, y, gaps = answers[0]
        x1, ok1 = polish_one(full_H(Hj, r, len(g)), g, C, lo, hi, x, y, kkt_tol, gaps=gaps)
        if ok1:
            z[i] = x1[:r]
        return 0 if ok1 else 1
    misses = 0
    by_shape: dict[tuple[int, int], list[Answer]] = {}
    for a in answers:
        by_shape.setdefault((len(a[2]), len(a[4])), []).append(a)
    for (nv, _), grp in by_shape.items():
        H = np.stack([full_H(a[1], r, nv) for a in grp])
        # (g, C, lo, hi, x, y) of every answer, each stacked over the group
        g, C, lo, hi, x, y = (np.stack(column) for column in zip(*(a[2:8] for a in grp), strict=True))
        xp, ok = polish(H, g, C, lo, hi, x, y, kkt_tol)
        misses += int(len(grp) - np.count_nonzero(ok))
        for a, xa, good in zip(grp, xp, ok, strict=True):
            if good:
                z[a[0]] = xa[:r]
    return misses
