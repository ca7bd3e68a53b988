"""PoWER, time-invariant variant (paper sec. II-B; docs/protocol.md, "PoWER, time-invariant"), behind ask/tell.

Exploration. One noise draw per roll-out, E_j ~ N(0, γ·β) over the whole flat
parameter vector (P,). For a local policy (RBF) only the parameters of the
most active kernel k*(x_t) are perturbed at step t, ε_{j,t} = e_k* e_k*ᵀ E_j,
so the command is y(x_t; θ_j + ε_{j,t}). For a global policy (MLP) all of E_j
acts at every step. ``Exploration.act`` evaluates that and records k*(x_t).

Update, after every roll-out once the ``n_initial`` initial ones are done,
over the K = ``n_best_importance`` best roll-outs so far (ranked by their
episode return), group by group (an RBF kernel's row θ_k is a group):

    θ_k ← θ_k + Σ_j w_jk (θ̃_j − θ)_k / Σ_j w_jk

with θ̃_j = θ_j + E_j the roll-out's absolute perturbed parameters, so the
stored ε is always taken relative to the *current* θ. Weights:

* ``weighting="per_step"`` (default for local policies): w_jk = Σ_{t∈A_jk} Q_{j,t},
  A_jk the steps of roll-out j at which k was the most active kernel and
  Q_{j,t} the reward-to-go. A group never active in the best roll-outs
  (Σ_j w_jk = 0) stays unchanged.
* ``weighting="episodic"`` (default for global policies): w_jk = R_j, the episode
  return, for every group: θ ← θ + Σ_j ε_j R_j / Σ_j R_j.

An update whose K best are the very roll-outs of the previous update is
skipped: θ is then already their weighted mean (the update's fixed point), and
recomputing it would only add rounding. ``n_updates`` counts the updates that
ran, and the runner evaluates θ only after one (runs/runner.py).

Noise level. β = 1 while fewer than ``n_initial`` roll-outs have been told (so
the initial roll-outs are all drawn around the initial θ, 0 for an RBF);
after that β = 1/Σ_{k≤K_β} r_k² over the K_β = ``n_best_beta`` best episode
returns so far (β = 1 if that sum is 0). β is fixed at ``ask`` time.

Memory. By default (the paper) the sampler looks over every roll-out so far.
With ``memory=W`` it looks only over the last W told roll-outs, for the K best
and for β. Why: θ is a per-kernel weighted mean of the K best, so it lies in
their convex hull; when they took different routes (in front of an obstacle
and over it) the mean can take neither, and if no roll-out drawn around that
mean beats the K-th best the memory never changes again and θ is frozen for
good. A window lets such stale roll-outs expire; while new roll-outs keep
entering the K best it changes nothing.

``beta_max`` caps β (None: no cap): with returns far below 1 (eq. 9's
exp(−η1·d) with η1 = 700) 1/Σ r² explodes.

What is ranked: the ``episode_return`` passed to ``tell`` (default: the
reward-to-go of the first step, i.e. the total return). The same number goes
into ``history``, β and the K-best selection.

Usage::

    learner = PoWER(policy, gamma=0.2, n_initial=15, n_best_importance=5, n_best_beta=10, seed=0)
    for _ in range(300):
        exp = learner.ask()                       # noise drawn with the learner's own generator
        x = x0
        for t in range(T):
            xdot = exp.act(policy, x)             # y(x_t; θ_j + ε_{j,t}); records k*(x_t)
            ...                                   # step the system, collect rewards r_t
        learner.tell(exp, returns_to_go=Q)        # Q (T,) reward-to-go; or episode_return=R too
        y = policy(x)                             # the policy holds the updated, noise-free θ

Several roll-outs may be asked before they are told (e.g. the initial ones in
parallel); each keeps the θ and β it was drawn with.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import torch

from ..errors import InputError
from ..policies.base import Policy, TensorLike
from .base import Learner, Outcome, Proposal
from .exploration import Exploration

_WEIGHTINGS = ("auto", "per_step", "episodic")


@dataclass
class _Memory:
    """A roll-out kept for the importance sampler."""

    params: torch.Tensor  # (P,) absolute perturbed parameters θ_j + E_j
    weights: torch.Tensor  # (G,) w_jk, fixed at tell time
    ret: float
    index: int
    told: int = 0  # its position in ``history`` (for the memory window)


class PoWER(Learner):
    """Time-invariant PoWER with β-scaled exploration (see the module docstring).

    policy: any ``Policy``; the learner starts from its current parameters and
        writes every update back into it (``set_flat``).
    gamma: exploration rate, a float, a (D,) tensor (per output dimension,
        mapped through ``policy.output_index()``; parameters feeding several
        outputs get the mean of γ) or a (P,) tensor (per parameter). When
        D == P the per-output reading is used.
    n_initial: roll-outs drawn around the initial θ with β = 1 before the first update.
    n_best_importance: K, how many best roll-outs the update averages over.
    n_best_beta: K_β, how many best returns set β.
    seed: seeds the learner's own ``torch.Generator``.
    memory: look back over the last ``memory`` roll-outs only (None: all, the paper).
    beta_max: upper bound on β (None: none, the paper).
    weighting: "auto", "per_step" or "episodic" (auto: per_step for a local policy).
    """

    def __init__(
        self,
        policy: Policy,
        gamma: TensorLike,
        n_initial: int = 15,
        n_best_importance: int = 5,
        n_best_beta: int = 10,
        seed: int = 0,
        weighting: str = "auto",
        memory: int | None = None,
        beta_max: float | None = None,
    ) -> None:
        if not isinstance(policy, Policy):
            raise TypeError(f"policy must be a stess_torch Policy, got {type(policy).__name__}")
        if int(n_initial) < 0:
            raise InputError(f"n_initial must be >= 0, got {n_initial}")
        if int(n_best_importance) < 1 or int(n_best_beta) < 1:
            raise InputError(
                f"n_best_importance and n_best_beta must be >= 1, got {n_best_importance}, {n_best_beta}"
            )
        if memory is not None and int(memory) < int(n_best_importance):
            raise InputError(f"memory must be None or >= n_best_importance ({n_best_importance}), got {memory}")
        if beta_max is not None and not float(beta_max) > 0:
            raise InputError(f"beta_max must be None or > 0, got {beta_max}")
        if weighting not in _WEIGHTINGS:
            raise InputError(f"weighting must be one of {_WEIGHTINGS}, got {weighting!r}")
        self.policy = policy
        self.n_initial = int(n_initial)
        self.n_best_importance = int(n_best_importance)
        self.n_best_beta = int(n_best_beta)
        self.seed = int(seed)
        self.memory = None if memory is None else int(memory)
        self.beta_max = None if beta_max is None else float(beta_max)
        if weighting == "auto":
            weighting = "per_step" if policy.local_exploration else "episodic"
        self.weighting = weighting

        self._theta = policy.get_flat()
        self._groups = policy.exploration_groups()
        self._n_groups = policy.n_groups
        self.gamma = self._gamma_vector(gamma)
        self._generator = torch.Generator(device="cpu")
        self._generator.manual_seed(self.seed)
        self.history: list[float] = []
        self._best: list[_Memory] = []  # the K best (no window) or every roll-out in the window
        self.n_asked = 0
        self.n_updates = 0
        self._updated_from: tuple[int, ...] | None = None   # told indices of the roll-outs the last update used

    name = "power"

    # ------------------------------------------------------------------ queries
    @property
    def theta(self) -> torch.Tensor:
        """(P,) a copy of the current (noise-free) parameters."""
        return self._theta.clone()

    @property
    def n_rollouts(self) -> int:
        """Roll-outs told so far (initial ones included)."""
        return len(self.history)

    @property
    def best_return(self) -> float:
        """The best episode return told so far (-inf before any)."""
        return max(self.history) if self.history else -math.inf

    @property
    def beta(self) -> float:
        """The β the next ``ask`` will use."""
        if self.n_rollouts < self.n_initial:
            return 1.0
        recent = self.history if self.memory is None else self.history[-self.memory :]
        top = sorted(recent, reverse=True)[: self.n_best_beta]
        s = sum(r * r for r in top)
        beta = 1.0 / s if s > 0 else 1.0
        return beta if self.beta_max is None else min(beta, self.beta_max)

    @property
    def best_rollouts(self) -> list[tuple[int, float]]:
        """(index, episode return) of the roll-outs the importance sampler holds, best first."""
        return [(m.index, m.ret) for m in self._k_best()]

    # ---------------------------------------------------------------- ask / tell
    def ask(self) -> Exploration:
        """Draw the next roll-out's noise E ~ N(0, γβ) around the current θ."""
        beta = self.beta
        std = (self.gamma * beta).sqrt()
        eps = torch.randn(self._theta.numel(), generator=self._generator, dtype=torch.float64)
        noise = (eps * std).to(dtype=self._theta.dtype, device=self._theta.device)
        exp = Exploration(base=self._theta.clone(), noise=noise, beta=beta, index=self.n_asked)
        self.n_asked += 1
        return exp

    def tell(self, exploration: Exploration, returns_to_go: TensorLike | None = None,
             episode_return: float | None = None, most_active: torch.Tensor | Sequence[int] | None = None) -> bool:
        """Report a finished roll-out; updates θ (and the policy) once past the initial roll-outs.

        returns_to_go: (T,) Q_{j,t} >= 0, required for per-step weighting.
        episode_return: the number that is ranked and logged; defaults to
            returns_to_go[0]. Required (and >= 0) for episodic weighting.
        most_active: (T,) long active group per step; defaults to what
            ``exploration.act`` recorded.
        Returns True when θ was updated.
        """
        if not isinstance(exploration, Exploration):
            raise TypeError(f"exploration must be an Exploration from ask(), got {type(exploration).__name__}")
        P = self._theta.numel()
        params = exploration.params.reshape(-1)
        if params.numel() != P:
            raise InputError(f"exploration has {params.numel()} parameters, the learner {P}")

        q = None
        if returns_to_go is not None:
            q = torch.as_tensor(returns_to_go, dtype=torch.float64).reshape(-1).cpu()
            if q.numel() == 0 or not torch.isfinite(q).all():
                raise InputError(f"returns_to_go must be a non-empty finite (T,) tensor, got {q.tolist()}")
        if episode_return is None:
            if q is None:
                raise InputError("tell needs episode_return or returns_to_go")
            episode_return = float(q[0])
        ret = float(episode_return)
        if not math.isfinite(ret):
            raise InputError(f"episode_return must be finite, got {episode_return}")

        if self.weighting == "per_step":
            if q is None:
                raise InputError("per-step weighting needs returns_to_go (T,)")
            if (q < 0).any():
                raise InputError(f"returns_to_go must be >= 0 (they weight the update), got min {float(q.min())}")
            k = exploration.most_active if most_active is None else torch.as_tensor(most_active)
            k = k.reshape(-1).to(torch.long).cpu()
            if k.numel() != q.numel():
                raise InputError(
                    f"most_active has {k.numel()} steps but returns_to_go has {q.numel()}"
                    + (" (did the roll-out call exploration.act every step?)" if most_active is None else "")
                )
            if k.numel() and (k.min() < 0 or k.max() >= self._n_groups):
                raise InputError(f"most_active must lie in [0, {self._n_groups}), got {k.min()}..{k.max()}")
            weights = torch.zeros(self._n_groups, dtype=torch.float64).index_add_(0, k, q)
        else:
            if ret < 0:
                raise InputError(f"episodic weighting needs episode_return >= 0, got {ret}")
            weights = torch.full((self._n_groups,), ret, dtype=torch.float64)

        self.history.append(ret)
        self._remember(_Memory(params.detach().clone(), weights, ret, exploration.index, len(self.history) - 1))
        if self.n_rollouts < self.n_initial:
            return False
        return self._update()

    # ------------------------------------------------------- the runner's protocol
    def n_proposals(self, per_iteration: int) -> int:
        """The ``n_initial`` roll-outs around θ₀ together, then ``per_iteration`` at a time."""
        return max(self.n_initial, 1) if self.n_rollouts == 0 else per_iteration

    def propose(self, n: int) -> list[Proposal]:
        return [Proposal(e.base, e.noise, token=e) for e in (self.ask() for _ in range(n))]

    def update(self, proposal: Proposal, outcome: Outcome) -> bool:
        # The token is the Exploration propose() made (tell checks it).
        return self.tell(cast(Exploration, proposal.token), returns_to_go=outcome.returns_to_go,
                         episode_return=outcome.episode_return, most_active=outcome.most_active)

    def scalars(self) -> dict[str, float]:
        return {"beta": self.beta}

    # ------------------------------------------------------------------ internals
    def _remember(self, mem: _Memory) -> None:
        # Without a window a roll-out that drops out of the K best never comes back
        # (returns are fixed), so only the K best are kept. Ties keep the earlier roll-out.
        self._best.append(mem)
        self._best.sort(key=lambda m: -m.ret)
        if self.memory is None:
            del self._best[self.n_best_importance :]
        else:
            oldest = len(self.history) - self.memory
            self._best = [m for m in self._best if m.told >= oldest]

    def _k_best(self) -> list[_Memory]:
        return self._best[: self.n_best_importance]

    def _update(self) -> bool:
        best = self._k_best()
        used = tuple(m.told for m in best)
        if used == self._updated_from:   # the fixed point already: θ = their weighted mean
            return False
        self._updated_from = used
        th = self._theta
        params = torch.stack([m.params for m in best]).to(th)  # (J, P)
        w = torch.stack([m.weights for m in best]).to(th)[:, self._groups]  # (J, P)
        den = w.sum(0)
        num = (w * (params - th)).sum(0)
        step = torch.where(den > 0, num / torch.where(den > 0, den, torch.ones_like(den)), torch.zeros_like(num))
        self._theta = th + step
        self.policy.set_flat(self._theta)
        self.n_updates += 1
        return True

    def _gamma_vector(self, gamma: TensorLike) -> torch.Tensor:
        g = torch.as_tensor(gamma, dtype=torch.float64).reshape(-1).cpu()
        if not (torch.isfinite(g).all() and (g >= 0).all()):
            raise InputError(f"gamma must be finite and >= 0, got {g.tolist()}")
        return self.policy.per_parameter(g, "gamma")

    # -------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly: θ, memory, history, counters, RNG state."""
        P, G = self._theta.numel(), self._n_groups
        best = self._best
        return {
            "config": {
                "n_params": P,
                "n_groups": G,
                "n_initial": self.n_initial,
                "n_best_importance": self.n_best_importance,
                "n_best_beta": self.n_best_beta,
                "weighting": self.weighting,
                "seed": self.seed,
                "memory": self.memory,
                "beta_max": self.beta_max,
            },
            "theta": self._theta.clone(),
            "gamma": self.gamma.clone(),
            "history": torch.tensor(self.history, dtype=torch.float64),
            "best_params": (torch.stack([m.params for m in best]) if best
                            else torch.zeros(0, P, dtype=self._theta.dtype)),
            "best_weights": torch.stack([m.weights for m in best]) if best else torch.zeros(0, G, dtype=torch.float64),
            "best_returns": torch.tensor([m.ret for m in best], dtype=torch.float64),
            "best_index": torch.tensor([m.index for m in best], dtype=torch.long),
            "best_told": torch.tensor([m.told for m in best], dtype=torch.long),
            "n_asked": self.n_asked,
            "n_updates": self.n_updates,
            "updated_from": torch.tensor(self._updated_from or (), dtype=torch.long),
            "rng_state": self._generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a ``state_dict`` (the policy's parameters are set to the saved θ)."""
        cfg = state["config"]
        P, G = self._theta.numel(), self._n_groups
        if cfg["n_params"] != P or cfg["n_groups"] != G:
            raise InputError(
                f"checkpoint is for {cfg['n_params']} parameters / {cfg['n_groups']} groups, "
                f"this learner has {P} / {G}"
            )
        self.n_initial = int(cfg["n_initial"])
        self.n_best_importance = int(cfg["n_best_importance"])
        self.n_best_beta = int(cfg["n_best_beta"])
        self.weighting = cfg["weighting"]
        self.seed = int(cfg["seed"])
        self.memory = cfg.get("memory")
        self.beta_max = cfg.get("beta_max")
        self._theta = state["theta"].clone().to(self._theta)
        self.gamma = state["gamma"].clone().to(torch.float64)
        self.history = [float(r) for r in state["history"].tolist()]
        told = state.get("best_told", torch.zeros(len(state["best_returns"]), dtype=torch.long))
        # One entry per kept roll-out in each (all saved from the same list).
        self._best = [
            _Memory(p.clone().to(self._theta), w.clone(), float(r), int(i), int(k))
            for p, w, r, i, k in zip(state["best_params"], state["best_weights"], state["best_returns"],
                                     state["best_index"], told, strict=True)
        ]
        self.n_asked = int(state["n_asked"])
        self.n_updates = int(state["n_updates"])
        used = state.get("updated_from")   # absent in older checkpoints: the next update runs
        self._updated_from = tuple(int(i) for i in used.tolist()) if used is not None and len(used) else None
        self._generator.set_state(state["rng_state"].clone())
        self.policy.set_flat(self._theta)
