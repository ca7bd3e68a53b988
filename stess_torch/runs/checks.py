"""A run's setup mistakes, named before any roll-out: counts, the solver's options, a start inside an obstacle.

Each raises :class:`ConfigError` naming the config key (or link and obstacle) to change.
"""

from __future__ import annotations

import torch

from ..errors import ConfigError
from ..geometry import quaternion_to_matrix
from ..hierarchy.task_hierarchy import make_solver

__all__ = ["check_counts", "solver_spec", "check_solver", "check_start"]


def check_counts(cfg) -> None:
    """Counts that would make the protocol run forever or not at all."""
    exp = cfg.exp
    for key, value, least in (("trials", cfg.trials, 1), ("exp.rollouts", exp.rollouts, 1),
                              ("exp.max_batch", exp.get("max_batch", 64), 1),
                              ("rollouts_per_iteration", cfg.get("rollouts_per_iteration", 1), 1),
                              ("exp.n_initial", exp.get("n_initial", 1), 1)):
        if value is None or int(value) < least:
            raise ConfigError(f"{key}={value}: need at least {least}")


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
    name = min(bad, key=bad.get)
    # Which link: the robot's collision sphere deepest inside that obstacle.
    c = robot.kinematics(setup.q0.unsqueeze(0)).sphere_centers()[0]
    c = c @ quaternion_to_matrix(scene.base_orientation).to(c).T + torch.as_tensor(scene.base_position).to(c)
    d = scene.obstacles[name].signed_distance(c) - robot.sphere_radii.to(c)
    link = robot.collision_spheres[int(d.argmin())].link
    raise ConfigError(f"obstacle {name!r} overlaps the robot at the start configuration: link {link!r} is "
                      f"{-bad[name] * 1000:.1f} mm inside it; move the obstacle (exp.{name}) or the start "
                      f"(robot.q_home, or exp.start_q)")
