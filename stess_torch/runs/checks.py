"""A run's setup mistakes, named before any roll-out: counts, the solver's options, a start inside an obstacle.

Each raises :class:`ConfigError` naming the config key (or link and obstacle) to change.
"""

from __future__ import annotations

import torch

from ..errors import ConfigError
from ..geometry import quaternion_to_matrix
from ..hierarchy.task_hierarchy import make_solver

__all__ = ["count", "check_counts", "solver_spec", "check_solver", "check_start"]


def count(value, key: str, least: int | None = 1) -> int:
    """A whole number (>= least) from config key ``key``; a ConfigError naming it otherwise (``abc``, 2.5, 0)."""
    if isinstance(value, bool) or not (isinstance(value, int) or isinstance(value, float) and value.is_integer()):
        at_least = "" if least is None else f" (at least {least})"
        raise ConfigError(f"{key}={value!r}: must be a whole number{at_least}")
    if least is not None and int(value) < least:
        raise ConfigError(f"{key}={value}: need at least {least}")
    return int(value)


def check_counts(cfg) -> None:
    """Counts that would make the protocol run forever, not at all, or with a number it was not given."""
    exp = cfg.exp
    for key, value, least in (("trials", cfg.trials, 1), ("exp.rollouts", exp.rollouts, 1),
                              ("exp.max_batch", exp.get("max_batch", 64), 1),
                              ("rollouts_per_iteration", cfg.get("rollouts_per_iteration", 1), 1),
                              ("exp.n_initial", exp.get("n_initial", 1), 1)):
        count(value, key, least)
    if cfg.get("seed") is not None:
        count(cfg.seed, "seed", None)


def solver_spec(cfg_solver) -> dict:
    """The ``solver`` config minus ``damping``: the backend and its options (conf/solver/)."""
    spec = {str(k): v for k, v in cfg_solver.items() if k != "damping"}
    if not spec.get("backend"):
        raise ConfigError("solver.backend is missing (proxsuite, daqp or naive)")
    return spec


def check_solver(spec: dict, damping: float) -> None:
    """Build the cascade solver of ``spec`` once, so that a bad option is named before any roll-out."""
    try:
        make_solver(spec, damping)
    except (TypeError, ValueError) as e:
        opts = sorted(k for k in spec if k != "backend")
        raise ConfigError(f"solver={spec['backend']!r} with options {opts}: {e}") from e


def check_start(setup, sim, robot) -> None:
    """Refuse a scene whose obstacles already overlap the arm at the start configuration ``setup.q0``."""
    scene = setup.scene
    if not scene.obstacles or not robot.collision_spheres:
        return
    sim.reset(setup.q0.unsqueeze(0).clone())
    clear = {k: float(v[0]) for k, v in sim.clearances().items()}
    bad = {k: v for k, v in clear.items() if v < 0}
    if not bad:
        return
    name = min(bad, key=bad.__getitem__)
    # Which link: the robot's collision sphere deepest inside that obstacle.
    c = robot.kinematics(setup.q0.unsqueeze(0)).sphere_centers()[0]
    c = c @ quaternion_to_matrix(scene.base_orientation).to(c).T + torch.as_tensor(scene.base_position).to(c)
    d = scene.obstacles[name].signed_distance(c) - robot.sphere_radii.to(c)
    link = robot.collision_spheres[int(d.argmin())].link
    raise ConfigError(f"obstacle {name!r} overlaps the robot at the start configuration: link {link!r} is "
                      f"{-bad[name] * 1000:.1f} mm inside it; move the obstacle (exp.{name}) or the start "
                      f"(robot.q_home, or exp.start_q)")
