"""Self-collision avoidance: clearance between the robot's own collision spheres, and to its static parts.

Which sphere pairs get a row (``self_collision_pairs``):

- spheres on two different links that a chain joint moves relative to each other;
- not on links adjacent in the chain (parent and child share a joint: their
  spheres overlap around it by construction);
- not overlapping in more than ``always`` of ``samples`` seeded uniform draws of
  the joint box (a pair that overlaps nearly everywhere is one the geometry
  cannot separate, wherever home is).

Every other pair keeps its row, even ones the draws never brought close: a
missed draw must not turn a possible collision into an unguarded one. That
includes pairs that already overlap at ``q_home`` (the fitted spheres of a link
and the one two down across a short wrist link, as on the Panda and the iiwa,
overlap by 5–17 mm while the meshes are apart): their row may not get deeper
than at home (``SelfClearance.for_robot``). Leaving them out let Exp 3's
exploration fold the wrist onto the forearm (PyBullet: link 7 into link 5 by
5.5 mm on the Panda, 3 mm on the iiwa, with every other pair guarded).
Static parts (spheres on links no joint moves, e.g. YuMi's body: ``robot.static_spheres``)
are obstacles for the moving spheres, under the same rules.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np
import torch

from .._extensions import PYBIND11_HINT
from ..errors import InputError
from ..robot.kinematics import rows_extension
from .base import TaskDefinition, Vector
from .rows import TaskRows

if TYPE_CHECKING:
    from ..robot import Kinematics, Robot

__all__ = ["SelfClearance", "near_pairs_extension", "self_collision_pairs"]

_Pairs = torch.Tensor | Sequence[Sequence[int]]   # (P,2) sphere index pairs
# (a, b, bj, r_a + r_b, static centres): per row, its spheres' indices into the extended list, b's
# Jacobian index (S: the zero block of a static sphere), the summed radii; the static centres (k,3)
_RowIndex = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]


def _adjacent(robot: Robot) -> set[frozenset[str]]:
    """Link pairs that share a joint, counting links with no spheres as glue (panda_link8 sits between
    panda_link7 and panda_hand with a fixed joint: the two are adjacent)."""
    chain = robot.tables.chain
    has = {s.link for s in robot.collision_spheres} | {s.link for s in robot.static_spheres}
    out = set()
    names = robot.link_names
    for f, path in enumerate(chain.parents_indices):
        anc = [names[g] for g in path.tolist()[:-1]][::-1]     # nearest ancestor first
        for a in anc:
            out.add(frozenset((names[f], a)))
            if a in has:
                break
    return out


def self_collision_pairs(robot: Robot, margin: float = 0.0, samples: int = 1000, always: float = 0.95,
                         seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """(pairs (P,2) of moving sphere indices, static pairs (Q,2): moving index, static index), per the module doc."""
    S = robot.collision_spheres
    T = robot.static_spheres
    adjacent = _adjacent(robot)
    moves = robot.tables.ancestors                        # (F,n): joint j moves frame f
    frame = {name: i for i, name in enumerate(robot.link_names)}

    def relative(a: str, b: str) -> bool:                  # some joint moves one link and not the other
        return bool((moves[frame[a]] != moves[frame[b]]).any())

    cand = [(i, j) for i in range(len(S)) for j in range(i + 1, len(S))
            if S[i].link != S[j].link and frozenset((S[i].link, S[j].link)) not in adjacent
            and relative(S[i].link, S[j].link)]
    cand_s = [(i, k) for i in range(len(S)) for k in range(len(T))
              if frozenset((S[i].link, T[k].link)) not in adjacent and relative(S[i].link, T[k].link)]
    pairs = torch.tensor(cand, dtype=torch.long, device=robot.device).reshape(-1, 2)
    spairs = torch.tensor(cand_s, dtype=torch.long, device=robot.device).reshape(-1, 2)
    lo, hi = robot.q_lower.clamp(min=-math.pi), robot.q_upper.clamp(max=math.pi)
    u = torch.rand(samples, robot.n_dof, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    u = u.to(dtype=robot.dtype, device=robot.device)
    q = torch.cat([robot.q_home.unsqueeze(0), lo + u * (hi - lo)])
    if S:
        c = robot.kinematics(q).sphere_centers()
    else:
        c = torch.zeros(len(q), 0, 3, dtype=robot.dtype, device=robot.device)
    r = robot.sphere_radii
    sc, sr = robot.static_centers(), robot.static_radii

    def keep(d: torch.Tensor) -> torch.Tensor:             # d (1+samples, P) clearances
        return (d[1:] < margin).double().mean(0) <= always

    if len(pairs):
        d = (c[:, pairs[:, 0]] - c[:, pairs[:, 1]]).norm(dim=-1) - r[pairs[:, 0]] - r[pairs[:, 1]]
        pairs = pairs[keep(d)]
    if len(spairs):
        d = (c[:, spairs[:, 0]] - sc[spairs[:, 1]]).norm(dim=-1) - r[spairs[:, 0]] - sr[spairs[:, 1]]
        spairs = spairs[keep(d)]
    return pairs, spairs


# contacts(compiled=True): the C++ clearances pass every row within this (m) of its limit back to torch,
# far above the rounding between the two sums (~1e-15 m)
_NEAR = 1e-9


def _below(home: torch.Tensor) -> torch.Tensor:
    """10 % of each home clearance below it: the margin of a pair closer than the margin at home."""
    return home - 0.1 * home.abs()


def near_pairs_extension(who: str) -> ModuleType:
    """The C++ rows module with ``near_pairs``; ``InputError`` saying how to build it where it is not
    built, or built from a _clearance.cpp older than that function."""
    ext = rows_extension(who)
    if not hasattr(ext, "near_pairs"):
        raise InputError(f"{who} needs _clearance.near_pairs, which this build of {ext.__name__} lacks (built "
                         f"before it was added): rebuild it with {PYBIND11_HINT.removeprefix('build it with ')}")
    return ext


class SelfClearance(TaskDefinition):
    """Rows ``|c_a − c_b| − r_a − r_b ≥ margin`` for sphere pairs (a, b) of the robot, and
    ``|c_a − s| − r_a − r_s ≥ margin`` for moving spheres against static ones (``margins``: per row;
    ``for_robot`` lowers it below the home clearance for pairs closer than ``margin`` at home).

    With n = (c_a − c_b)/|c_a − c_b|, the row's Jacobian is nᵀ (J_a − J_b) (a static
    sphere has J = 0). ``n_closest`` keeps the k smallest rows per batch element.
    """

    def __init__(self, pairs: _Pairs, radii: Vector, margin: float = 0.0, static_pairs: _Pairs | None = None,
                 static_centers: torch.Tensor | Sequence[Sequence[float]] | None = None,
                 static_radii: Vector | None = None, n_closest: int | None = None) -> None:
        self.pairs = torch.as_tensor(pairs, dtype=torch.long).reshape(-1, 2)
        self.static_pairs = torch.as_tensor(static_pairs if static_pairs is not None else [],
                                            dtype=torch.long).reshape(-1, 2)
        self.radii = torch.as_tensor(radii, dtype=torch.float64).reshape(-1)
        self.static_centers = torch.as_tensor(static_centers if static_centers is not None else [],
                                              dtype=torch.float64).reshape(-1, 3)
        self.static_radii = torch.as_tensor(static_radii if static_radii is not None else [],
                                            dtype=torch.float64).reshape(-1)
        total = len(self.pairs) + len(self.static_pairs)
        if total == 0:
            raise InputError("SelfClearance: no sphere pair can meet (every pair is adjacent or overlaps at home)")
        if n_closest is not None and not 1 <= n_closest <= total:
            raise InputError(f"SelfClearance.n_closest must be in [1, {total}], got {n_closest}")
        self.margin = float(margin)
        self.margins = torch.full((total,), self.margin, dtype=torch.float64)   # per row (for_robot lowers some)
        self.home: torch.Tensor | None = None   # (P+Q,) clearances at q_home, where for_robot measured them
        self._cache: tuple[tuple[torch.device, torch.dtype], _RowIndex] | None = None   # (_index) on a device
        self.n_closest = n_closest
        self.dim = n_closest or total
        self._np_index: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None   # contacts(compiled=True)

    @classmethod
    def for_robot(cls, robot: Robot, margin: float = 0.0, n_closest: int | None = None,
                  samples: int = 1000, seed: int = 0) -> SelfClearance:
        # pairs chosen by overlap (clearance < 0), as the simulators count contacts; a pair closer than
        # the margin at home (overlapping ones included) gets a margin 10 % of its home clearance below
        # it: a row unmet at the start would leave slack that the levels below must keep exactly, and
        # the cascade's QPs then turn infeasible
        pairs, spairs = self_collision_pairs(robot, 0.0, samples=samples, seed=seed)
        total = len(pairs) + len(spairs)
        task = cls(pairs, robot.sphere_radii, margin, spairs, robot.static_centers(), robot.static_radii,
                   n_closest=None if n_closest is None else min(n_closest, total))
        home = task.distances(robot.kinematics(robot.q_home.unsqueeze(0)).sphere_centers())[0]
        task.home = home                                                                   # (P+Q,)
        task.margins = torch.minimum(torch.full_like(home, float(margin)), _below(home))
        return task

    def contacts(self, centers: torch.Tensor, tol: float = 1e-6, compiled: bool = False) -> torch.Tensor:
        """(B,) pairs overlapping at sphere centres (B,S,3): clearance below 0 (−``tol``), or, for a
        pair that overlaps at home (``for_robot``), deeper than the row lets it (its spheres overlap
        by construction, its meshes need not: only going deeper than guarded counts).

        ``compiled``: on CPU float64 centres, the C++ rows extension (``_clearance.near_pairs``) finds
        the few rows within 1e-9 m of their limit and only those are computed here, so the counts are
        the same bit for bit, ~20x faster at B = 1024; an ``InputError`` if it is not built.
        """
        lim = self.home_floor().to(centers) - tol
        if not (compiled and centers.device.type == "cpu" and centers.dtype == torch.float64
                and not centers.requires_grad and len(centers)):
            return (self.distances(centers) < lim).sum(dim=1)
        ext_mod = near_pairs_extension("SelfClearance.contacts(compiled=True)")
        a, b, _, rsum, sc = self._index(centers)
        ext = torch.cat([centers, sc.unsqueeze(0).expand(len(centers), -1, -1)], dim=1)   # as _geometry
        if self._np_index is None:
            self._np_index = (a.numpy(), b.numpy(), rsum.numpy())
        near = torch.from_numpy(ext_mod.near_pairs(ext.numpy(), *self._np_index, lim.numpy(), _NEAR))
        counts = torch.zeros(len(centers), dtype=torch.long)
        if len(near):
            arm, row = near[:, 0], near[:, 1]
            d = (ext[arm, a[row]] - ext[arm, b[row]]).norm(dim=-1) - rsum[row]   # _geometry's, row by row
            counts.index_add_(0, arm, (d < lim[row]).long())
        return counts

    def home_floor(self) -> torch.Tensor:
        """(P+Q,) the clearance each pair may not go below whatever the margin: 0, or 10 % of its
        home clearance below that clearance for pairs that overlap at home."""
        if self.home is None:
            return torch.zeros_like(self.margins)
        return _below(self.home).clamp(max=0.0)

    def _index(self, like: torch.Tensor) -> _RowIndex:
        """Every row as a pair (a, b) of an extended sphere list: the robot's S spheres, then the
        static ones (S + k); the Jacobian of a static sphere is an appended zero block (index S).
        Built once per device and dtype: the rows are re-evaluated every control step."""
        key = (like.device, like.dtype)
        if self._cache is None or self._cache[0] != key:
            S = len(self.radii)
            dev = like.device
            a = torch.cat([self.pairs[:, 0], self.static_pairs[:, 0]]).to(dev)
            b = torch.cat([self.pairs[:, 1], S + self.static_pairs[:, 1]]).to(dev)
            bj = torch.cat([self.pairs[:, 1], torch.full((len(self.static_pairs),), S, dtype=torch.long)]).to(dev)
            r = torch.cat([self.radii, self.static_radii]).to(like)
            self._cache = (key, (a, b, bj, r[a] + r[b], self.static_centers.to(like)))
        return self._cache[1]

    def _geometry(self, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(differences c_a − c_b (B,R,3), their lengths (B,R), clearances (B,R)) of every row at
        sphere centres (B,S,3)."""
        a, b, _, rsum, sc = self._index(c)
        ext = torch.cat([c, sc.unsqueeze(0).expand(len(c), -1, -1)], dim=1)
        diff = ext.index_select(1, a) - ext.index_select(1, b)   # ext[:, a] - ext[:, b], ~1.4x faster
        dist = diff.norm(dim=-1)
        return diff, dist, dist - rsum

    def distances(self, centers: torch.Tensor) -> torch.Tensor:
        """(B, P+Q) clearances of the pairs at sphere centres (B,S,3), static pairs last."""
        return self._geometry(centers)[2]

    def compute(self, kin: Kinematics) -> TaskRows:
        c = kin.sphere_centers()
        if c.ndim == 2:
            c = c.unsqueeze(0)
        diff, dist, e = self._geometry(c)
        a, _, bj, _, _ = self._index(c)
        lower = self.margins.to(e).unsqueeze(0).expand_as(e)
        rows = None
        if self.n_closest is not None:
            # the rows nearest their own bound, so the kept rows are the ones about to bind; only their
            # Jacobians are formed (some hundreds of pairs on a Panda, 24 kept)
            rows = (e - lower).topk(self.n_closest, dim=1, largest=False, sorted=False).indices   # (B,k)
            e, lower = e.gather(1, rows), lower.gather(1, rows)
            diff = diff.gather(1, rows.unsqueeze(-1).expand(-1, -1, 3))
            dist = dist.gather(1, rows)
        Jc = kin.sphere_jacobians()
        if Jc.ndim == 3:
            Jc = Jc.unsqueeze(0)
        Jext = torch.cat([Jc, Jc.new_zeros(Jc.shape[0], 1, *Jc.shape[2:])], dim=1)          # (B,S+1,3,n)
        ia, ib = (a, bj) if rows is None else (a[rows], bj[rows])                           # (R,) or (B,k)
        if rows is None:
            Jrel = Jext[:, ia] - Jext[:, ib]
        else:
            bidx = torch.arange(len(c), device=c.device).unsqueeze(1)
            Jrel = Jext[bidx, ia] - Jext[bidx, ib]
        nrm = diff / dist.clamp_min(1e-12).unsqueeze(-1)
        J = (nrm.unsqueeze(2) @ Jrel).squeeze(2)
        return TaskRows(e, J, lower, torch.full_like(lower, math.inf))
