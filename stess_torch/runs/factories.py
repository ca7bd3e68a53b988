"""The run's objects from their config groups: the robot (``robot``), its kinematics options
(``robot.kinematics``, ``robot.max_batch``, ``robot.compiled_rows``), policies and learners by name
(``policy``, ``learner``).

A learner is a plug-in: write a :class:`~stess_torch.learners.Learner`, a builder
``(cfg_learner, exp, policy, seed, cfg_policy) -> Learner`` and register it::

    from stess_torch.runs import register_learner
    register_learner("mine", lambda cl, exp, policy, seed, cp: MyLearner(policy, seed=seed))

Then ``learner.name: mine`` (a ``conf/learner/mine.yaml``) runs through the same
trial runner as PoWER: workers, checkpoints, TensorBoard, summary.json (``workers=N``
sends the builder to its processes: a module-level function there, not a lambda). The
learner keeps the counters ``n_rollouts`` and ``n_updates`` the runner reads.

A policy likewise: a builder ``(cfg_policy, setup, seed) -> Policy or nn.Module``
(a plain module is wrapped in :class:`~stess_torch.policies.ModulePolicy`), registered with
``register_policy("mine", builder)`` and chosen with ``policy.name: mine``. The name is what
summary.json, checkpoints and policy.pt record; resuming or replaying the run rebuilds the
policy from it, so the process that does must have registered it too.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import torch
from torch import nn

from ..errors import CheckpointError, ConfigError, InputError, config_context
from ..learners import CEM, GradientLearner, Learner, PoWER
from ..policies import MLPPolicy, ModulePolicy, Policy, RBFPolicy
from ..robot import KNOWN_ROBOTS, Robot
from ..robot.spheres import FitOptions

__all__ = ["make_robot", "make_policy", "load_policy", "make_learner", "register_learner", "register_policy",
           "LEARNERS", "POLICIES", "BUILTIN_LEARNERS", "BUILTIN_POLICIES", "use_config_kinematics"]


def make_robot(rc) -> Robot:
    """The arm of the ``robot`` config on the CPU (a run builds its setup there and moves it to ``device`` after).

    ``robot.ee_link`` (optional) replaces the robot's end-effector link; the
    TCP offset is kept only for the robot's own end-effector link.
    """
    ee = rc.get("ee_link")
    if rc.name == "urdf" and (rc.get("urdf") is None or (ee or rc.get("end_link")) is None):
        raise ConfigError("robot=urdf needs robot.urdf=PATH and robot.end_link=LINK")
    if rc.get("urdf") is not None:   # robot=urdf: any arm from its URDF (conf/robot/urdf.yaml)
        k, tol = rc.get("spheres_per_link", 3), rc.get("max_excess")
        with config_context(f"robot.spheres_per_link={k!r}, robot.max_excess={tol!r}"):
            fit = FitOptions(spheres_per_link=k, max_excess=tol)
        with config_context(f"robot.urdf={rc.urdf!r}"):
            return Robot.from_urdf(rc.urdf, str(ee or rc.end_link), rc.get("base_link"),
                                   tuple(rc.get("tcp_offset") or (0, 0, 0)), name=Path(str(rc.urdf)).stem,
                                   q_home=None if rc.get("q_home") is None else list(rc.q_home),
                                   sphere_fit=fit, package_dirs=[str(d) for d in rc.get("package_dirs") or ()])
    if ee is None or rc.name not in KNOWN_ROBOTS:
        return Robot.load(rc.name)   # an unknown name raises, listing the known robots
    spec = KNOWN_ROBOTS[rc.name]
    with config_context(f"robot.ee_link={ee!r}"):
        return Robot.from_urdf(spec["urdf"](), str(ee), spec.get("base_link"),
                               spec.get("tcp_offset", (0, 0, 0)) if ee == spec["end_link"] else (0, 0, 0),
                               name=rc.name, q_home=spec["q_home"], collision_spheres=spec.get("collision_spheres"),
                               off_chain_joint_positions=spec.get("off_chain_joint_positions"))


def use_config_kinematics(robot: Robot, cfg_robot) -> Robot:
    """``robot.use_kinematics`` with the config's options (defaults: the fastest available, ``fastest`` and
    ``auto``; ``robot.kinematics=torch`` is the reference path); returns robot. ``robot.compiled_rows=true``
    goes with any ``robot.kinematics`` (the C++ rows act wherever the frames are CPU float64 without
    gradients). A bad value is a ConfigError naming the keys."""
    opts = {k: cfg_robot.get(k, d) for k, d in (("kinematics", "fastest"), ("max_batch", None),
                                                       ("compiled_rows", "auto"))}
    with config_context(", ".join(f"robot.{k}={v!r}" for k, v in opts.items())):
        return robot.use_kinematics(str(opts["kinematics"]), opts["max_batch"], opts["compiled_rows"])


def _rbf(cfg_policy, setup, seed: int) -> Policy:
    return RBFPolicy(setup.kernel_centers, setup.out_dim, sigma=cfg_policy.get("sigma"),
                     learn_centers=bool(cfg_policy.get("learn_centers", False)),
                     learn_widths=bool(cfg_policy.get("learn_widths", False)))


def _mlp(cfg_policy, setup, seed: int) -> Policy:
    lo, hi = setup.state_lower, setup.state_upper
    return MLPPolicy(setup.kernel_centers.shape[1], setup.out_dim, hidden=tuple(cfg_policy.hidden),
                     activation=cfg_policy.activation, output_scale=float(cfg_policy.output_scale),
                     input_shift=(lo + hi) / 2, input_scale=(hi - lo) / 2, init_seed=seed)


# (cfg_policy, setup, seed) -> a Policy, or an nn.Module mapping (B, d) states to (B, D) (wrapped in ModulePolicy);
# d = setup.kernel_centers.shape[1], D = setup.out_dim, the search box setup.state_lower/state_upper (d,).
PolicyBuilder = Callable[..., Policy | nn.Module]
POLICIES: dict[str, PolicyBuilder] = {"rbf": _rbf, "mlp": _mlp}
BUILTIN_POLICIES = tuple(POLICIES)


def register_policy(name: str, builder: PolicyBuilder) -> None:
    """Make ``policy.name: NAME`` build a policy with ``builder(cfg_policy, setup, seed)``.

    The builder may return a :class:`Policy` or any ``nn.Module`` from (B, d) states to (B, D)
    (``ModulePolicy`` wraps it). Register it in every process that runs, resumes or replays such a run.
    """
    if not isinstance(name, str) or not name:
        raise InputError(f"register_policy: name must be a non-empty string, got {name!r}")
    if not callable(builder):
        raise InputError(f"register_policy({name!r}, ...): builder must be callable, got a {type(builder).__name__}")
    POLICIES[name] = builder


def make_policy(cfg_policy, setup, seed: int = 0) -> Policy:
    """The policy named by ``policy.name`` (a built-in or a ``register_policy`` one) for a setup."""
    name = cfg_policy.get("name")
    if name not in POLICIES:
        registered = sorted(n for n in POLICIES if n not in BUILTIN_POLICIES)
        raise ConfigError(f"policy.name={name!r} is not registered in this process (built in: 'rbf', 'mlp'; "
                          f"registered: {registered}); call stess_torch.register_policy({name!r}, builder) "
                          f"before running, resuming or replaying a run with it")
    policy = POLICIES[name](cfg_policy, setup, seed)
    if isinstance(policy, Policy):
        return policy
    if isinstance(policy, nn.Module):
        return ModulePolicy(policy, setup.kernel_centers.shape[1], setup.out_dim)
    raise InputError(f"policy {name!r}: its builder returned a {type(policy).__name__}, not a Policy or nn.Module")


def load_policy(cfg_policy, setup, state: dict, source: object) -> Policy:
    """The policy of ``policy.name`` for ``setup`` with a saved ``state`` (policy.pt's, a checkpoint's) loaded.

    A state that does not fit what this process builds under that name (another class registered
    under it, other sizes) is a CheckpointError naming ``source`` and the name.
    """
    policy = make_policy(cfg_policy, setup)
    try:
        policy.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"{source}: the saved policy does not fit policy.name={cfg_policy.get('name')!r} as "
                              f"built in this process ({type(policy).__name__}): {first}") from None
    return policy


def _gamma(exp, policy, cfg_policy) -> float | list[float] | torch.Tensor:
    """exp.gamma, per parameter for an RBF with learned centers/widths: ``policy.explore_centers``
    (units of σ²) and ``policy.explore_widths`` (of log σ) on those, so centers are not perturbed by metres."""
    gamma: float | list[float] | torch.Tensor = (list(exp.gamma) if not isinstance(exp.gamma, (int, float))
                                                 else float(exp.gamma))
    if isinstance(policy, RBFPolicy) and policy.n_params > policy.n_kernels * policy.out_dim:
        cp = cfg_policy or {}
        gamma = policy.exploration_rates(gamma, centers=float(cp.get("explore_centers", 0.0)),
                                         widths=float(cp.get("explore_widths", 0.0)))
    return gamma


def _power(cl, exp, policy, seed: int, cp) -> PoWER:
    """PoWER over ``policy`` with the experiment's γ, K, β rule and memory."""
    return PoWER(policy, gamma=_gamma(exp, policy, cp),
                 n_initial=int(exp.n_initial), n_best_importance=int(exp.n_best_importance),
                 n_best_beta=int(exp.n_best_beta), seed=seed, weighting=cl.weighting,
                 memory=exp.get("memory"), beta_max=exp.get("beta_max"))


def _gradient(cl, exp, policy, seed: int, cp) -> GradientLearner:
    std = float(cl.get("init_std", 0.0))
    if std > 0:
        # Trials that differ from their first roll-out on: the output parameters (θ of an RBF,
        # an MLP's last layer; Policy.output_index() >= 0) start at N(0, init_std²), seeded per trial.
        g = torch.Generator().manual_seed(20_000 + seed)
        theta = policy.get_flat()
        out = policy.output_index() >= 0
        theta[out] += std * torch.randn(int(out.sum()), dtype=theta.dtype, generator=g)
        policy.set_flat(theta)
    clip = cl.get("grad_clip", 1.0)
    return GradientLearner(policy, lr=float(cl.lr), optimizer=str(cl.get("optimizer", "adam")),
                           grad_clip=None if clip is None else float(clip),
                           weight_decay=float(cl.get("weight_decay", 0.0)), seed=seed,
                           lr_decay=float(cl.get("lr_decay", 1.0)), objective=str(cl.get("objective", "return")))


def _cem(cl, exp, policy, seed: int, cp) -> CEM:
    # σ₀ from the experiment's exploration rate (a variance, as PoWER reads γ) unless given.
    std = cl.get("init_std")
    if std is None:
        std = policy.per_parameter(_gamma(exp, policy, cp), "exp.gamma").sqrt()
    return CEM(policy, init_std=std, population=int(cl.population), n_elite=int(cl.n_elite),
               std_floor=float(cl.get("std_floor", 0.01)), seed=seed)


LearnerBuilder = Callable[..., Learner]
LEARNERS: dict[str, LearnerBuilder] = {"power": _power, "gradient": _gradient, "cem": _cem}
BUILTIN_LEARNERS = tuple(LEARNERS)


def register_learner(name: str, builder: LearnerBuilder) -> None:
    """Make ``learner.name: NAME`` build a learner with ``builder(cfg_learner, exp, policy, seed, cfg_policy)``.

    Register it in every process that runs or resumes such a run.
    """
    if not isinstance(name, str) or not name:
        raise InputError(f"register_learner: name must be a non-empty string, got {name!r}")
    if not callable(builder):
        raise InputError(f"register_learner({name!r}, ...): builder must be callable, got a {type(builder).__name__}")
    LEARNERS[name] = builder


def make_learner(cfg_learner, exp, policy, seed: int, cfg_policy=None) -> Learner:
    """The learner named by ``learner.name`` over ``policy``."""
    name = cfg_learner.name
    if name not in LEARNERS:
        registered = sorted(n for n in LEARNERS if n not in BUILTIN_LEARNERS)
        raise ConfigError(f"learner.name={name!r} is not registered in this process (built in: "
                          f"{', '.join(map(repr, BUILTIN_LEARNERS))}; registered: {registered}); call "
                          f"stess_torch.register_learner({name!r}, builder) before running or resuming a run with it")
    learner = LEARNERS[name](cfg_learner, exp, policy, seed, cfg_policy)
    if not isinstance(learner, Learner):
        raise InputError(f"learner {name!r}: its builder returned a {type(learner).__name__}, not a Learner")
    for counter, what in (("n_rollouts", "roll-outs told to update so far"), ("n_updates", "updates of θ so far")):
        value = getattr(learner, counter, None)
        if not isinstance(value, int) or isinstance(value, bool):
            raise InputError(f"learner {name!r} ({type(learner).__name__}): the runner reads its counter {counter} "
                             f"({what}), found {value!r}; set self.{counter} = 0 in __init__ and count in update "
                             f"(the Learner protocol, docs/ARCHITECTURE.md)")
    return learner
