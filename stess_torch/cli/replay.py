"""Replay a trial's learned policy in PyBullet and save a picture strip (and a GIF) of the motion.

    stess-replay RUN_DIR/trial_XX [--frames 6] [--gif] [--gui] [--initial | --compare]
    (or: python scripts/replay.py RUN_DIR/trial_XX ...)

Rebuilds the experiment from the run's own config (RUN_DIR/.hydra/config.yaml,
or RUN_DIR/config.yaml), loads trial_XX/policy.pt and rolls the noise-free
policy out through the same hierarchy in BulletSim. The robot and the world
come from RUN_DIR/scene.json when the run wrote one (URDF, end-effector link,
base pose, obstacles and the finger positions the run held), so that the
replay sees what the run saw. Writes trial_XX/replay.png (and replay.gif).

Grasp experiments (exp.kind=grasp) replay the roll-out and then the grasp
(close in, close the fingers, lift) and print whether it held. ``--initial``
replays the unlearned policy (θ = 0) instead (replay_initial.png/.gif);
``--compare`` writes replay_compare.png, the initial grasp above the learned
one (the paper's Fig. 9), and both GIFs.

policy.pt is read with ``torch.load(weights_only=True)``: replaying someone
else's run never runs code from its files.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from PIL import Image

from stess_torch.errors import InputError, StessError
from stess_torch.experiments.reach import build_reach
from stess_torch.experiments.rollout import ExploringCommand
from stess_torch.robot import Robot
from stess_torch.runs.checkpoint import load_run_file
from stess_torch.runs.factories import load_policy, use_config_kinematics
from stess_torch.sim import BulletSim
from stess_torch.sim.scene import Scene
from stess_torch.sim.scene_robot import check_config

CAMERA = {"target": [0.4, -0.25, 0.25], "distance": 0.9, "yaw": 120, "pitch": -20}
GRASP_CAMERA = {"target": [0.42, -0.16, 0.08], "distance": 0.6, "yaw": 0, "pitch": -28}
TABLE_COLOR = (0.75, 0.75, 0.72, 1.0)


def load_run(trial: Path) -> tuple[DictConfig, dict[str, Any]]:
    """(cfg, saved policy.pt dict) of a trial folder; CheckpointError if policy.pt is unsafe or damaged."""
    trial = Path(trial)
    cfg_path = next((p for p in (trial.parent / ".hydra" / "config.yaml", trial.parent / "config.yaml") if p.exists()),
                    None)
    if not (trial / "policy.pt").exists() or cfg_path is None:
        raise InputError(f"{trial} must be a trial folder of a train.py run (policy.pt, ../.hydra/config.yaml)")
    saved = load_run_file(trial / "policy.pt")
    if "policy" not in saved:
        raise InputError(f"{trial / 'policy.pt'} lacks key 'policy' (the policy's state_dict)")
    cfg = OmegaConf.load(cfg_path)
    if not isinstance(cfg, DictConfig):
        raise InputError(f"{cfg_path} is not a run's config (a mapping), got a list")
    return cfg, saved


def recorded_scene(trial: Path) -> Scene | None:
    """RUN_DIR/scene.json of a trial folder, or None for a run that wrote none."""
    path = Path(trial).parent / "scene.json"
    return Scene.from_json(path) if path.exists() else None


def replay_robot(cfg: DictConfig, scene: Scene | None) -> Robot:
    """The run's robot: rebuilt from scene.json when there is one, else ``Robot.load(robot.name)``;
    with the run's ``robot.kinematics`` options (the FK it ran on, to rounding the same, not bit for bit)."""
    if scene is None:
        return use_config_kinematics(Robot.load(cfg.robot.name), cfg.robot)
    check_config(scene, cfg.robot)
    return use_config_kinematics(scene.load_robot(), cfg.robot)


def _solver_spec(cfg: DictConfig, grasp: bool = False) -> dict[str, Any]:
    """The cascade solver the run used: its backend and options (the runner's ``solver_spec``)."""
    spec = {str(k): v for k, v in cfg.solver.items() if k != "damping"}
    if grasp and cfg.exp.get("solver_backend"):
        spec["backend"] = cfg.exp.solver_backend
    return spec


def _sim_kwargs(cfg: DictConfig, gui: bool) -> dict[str, Any]:
    """BulletSim's settings: the run's own when it ran in PyBullet (substeps, forces, solver), else dt only."""
    if cfg.sim.name == "bullet":
        kw = {str(k): v for k, v in cfg.sim.items() if k not in ("name", "gui")}
    else:
        kw = {"dt": float(cfg.sim.dt)}
    return {**kw, "gui": gui}


def _world(setup_scene: Scene, recorded: Scene | None) -> tuple[Scene, dict[str, float] | None]:
    """The scene BulletSim builds and the off-chain joint values it holds (None: the robot's own)."""
    if recorded is None:
        return setup_scene, None
    return recorded, recorded.off_chain_joint_positions


def replay_reach(trial: Path, cfg: DictConfig, saved: dict[str, Any], frames_n: int = 6, gif: bool = False,
                 gui: bool = False) -> dict[str, float]:
    """Roll the learned policy out once; writes trial/replay.png, returns final distance and min clearance."""
    trial = Path(trial)
    recorded = recorded_scene(trial)
    robot = replay_robot(cfg, recorded)
    setup = build_reach(cfg.exp, robot, solver=_solver_spec(cfg), damping=float(cfg.solver.damping))
    policy = load_policy(cfg.policy, setup, saved["policy"], trial / "policy.pt")
    command = ExploringCommand(policy, policy.get_flat().unsqueeze(0), None, guard=False)
    setup.policy_slot.set_policy(command)

    scene, passive = _world(setup.scene, recorded)
    sim_kw = _sim_kwargs(cfg, gui)
    colors = {"plate": (0.1, 0.1, 0.1, 1)} if "plate" in scene.obstacles else {}
    sim = BulletSim(robot, scene, colors=colors, passive_positions=passive, **sim_kw)
    steps = int(round(float(cfg.exp.horizon_s) / float(sim_kw["dt"])))
    keep = set(np.linspace(0, steps, frames_n).round().astype(int).tolist())
    frames: list[tuple[int, np.ndarray]] = []
    q = sim.reset(setup.q0.unsqueeze(0))
    min_clear = float(sim.min_clearance()[0])
    for t in range(steps + 1):
        if t in keep or gif and t % 5 == 0:
            frames.append((t, sim.render(320, 240, camera=CAMERA)))
        if t == steps:
            break
        q = sim.step(setup.hierarchy(q))
        min_clear = min(min_clear, float(sim.min_clearance()[0]))
    ee = robot.kinematics(q).ee_position()[0]
    sim.close()
    strip = np.concatenate([img for t, img in frames if t in keep], axis=1)
    Image.fromarray(strip).save(trial / "replay.png")
    final = (ee - setup.target.to(ee)).norm().item()
    print(f"final distance {final:.4f} m, min clearance {min_clear:.4f} m")
    print(f"wrote {trial / 'replay.png'}")
    if gif:
        imgs = [Image.fromarray(img) for _, img in frames]
        imgs[0].save(trial / "replay.gif", save_all=True, append_images=imgs[1:], duration=50, loop=0)
        print(f"wrote {trial / 'replay.gif'}")
    return {"final_distance": final, "min_clearance": min_clear}


def replay_grasp(trial: Path, cfg: DictConfig, saved: dict[str, Any], frames_n: int = 6, gif: bool = False,
                 gui: bool = False, initial: bool = False, name: str | None = None
                 ) -> tuple[np.ndarray, dict[str, Any]]:
    """Roll out (learned or initial θ) and grasp; returns the picture strip and what happened.

    Writes trial/<name>.png (and .gif); name defaults to replay or replay_initial.
    """
    from stess_torch.experiments.grasp import build_grasp
    from stess_torch.experiments.grasping import GraspPhase

    trial = Path(trial)
    recorded = recorded_scene(trial)
    robot = replay_robot(cfg, recorded)
    solver = _solver_spec(cfg, grasp=True)
    setup = build_grasp(cfg.exp, robot, solver=solver, damping=float(cfg.solver.damping))
    policy = load_policy(cfg.policy, setup, saved["policy"], trial / "policy.pt")
    theta = torch.zeros_like(policy.get_flat()) if initial else policy.get_flat()
    setup.policy_slot.set_policy(ExploringCommand(policy, theta.unsqueeze(0), None, guard=False))
    sim_kw = _sim_kwargs(cfg, gui)
    dt = float(sim_kw["dt"])
    grasp = GraspPhase(setup, cfg.exp.grasp, dt, solver=solver, damping=float(cfg.solver.damping))
    scene, passive = _world(setup.scene, recorded)
    colors = {"table": TABLE_COLOR} if "table" in scene.obstacles else {}
    sim = BulletSim(robot, scene, colors=colors, passive_positions=passive, **sim_kw)
    steps = int(round(float(cfg.exp.horizon_s) / dt))
    total = steps + grasp.steps
    keep = set(np.linspace(0, total, frames_n).round().astype(int).tolist())
    frames: list[tuple[int, np.ndarray]] = []
    clock = [0]

    def snap() -> None:
        t = clock[0]
        if t in keep or gif and t % 5 == 0:
            frames.append((t, sim.render(320, 240, camera=GRASP_CAMERA)))
        clock[0] += 1

    q = sim.reset(setup.q0.unsqueeze(0))
    snap()
    for _ in range(steps):
        q = sim.step(setup.hierarchy(q))
        snap()
    ee = robot.kinematics(q).ee_position()
    d = float(setup.principal.distance(ee)[0])
    out = grasp.run(sim, q, on_step=lambda phase, t, q: snap())
    sim.close()
    name = name or ("replay_initial" if initial else "replay")
    strip = np.concatenate([img for t, img in frames if t in keep], axis=1)
    Image.fromarray(strip).save(trial / f"{name}.png")
    info: dict[str, Any] = {"policy": "initial" if initial else "learned", "distance_to_v": d,
                            "success": bool(out.success[0]), "opening": float(out.opening[0]),
                            "rise": float(out.rise[0])}
    print(f"{info['policy']}: d = {d:.4f} m, grasp {'held' if info['success'] else 'failed'} "
          f"(opening {info['opening'] * 1e3:.1f} mm, object rose {info['rise'] * 1e3:.1f} mm); "
          f"wrote {trial / (name + '.png')}")
    if gif:
        imgs = [Image.fromarray(img) for _, img in frames]
        imgs[0].save(trial / f"{name}.gif", save_all=True, append_images=imgs[1:], duration=50, loop=0)
        print(f"wrote {trial / (name + '.gif')}")
    return strip, info


def compare_grasps(trial: Path, cfg: DictConfig, saved: dict[str, Any], frames_n: int = 6, gif: bool = True) -> Path:
    """The initial grasp above the learned one (Fig. 9): trial/replay_compare.png."""
    top, _ = replay_grasp(trial, cfg, saved, frames_n, gif, initial=True)
    bottom, _ = replay_grasp(trial, cfg, saved, frames_n, gif, initial=False)
    path = trial / "replay_compare.png"
    Image.fromarray(np.concatenate([top, bottom], axis=0)).save(path)
    print(f"wrote {path}")
    return path


def main(argv: list[str] | None = None) -> None:
    """``stess-replay``: a bad or unsafe run directory ends with one line naming the file, exit status 2."""
    ap = argparse.ArgumentParser(prog="stess-replay", description=__doc__.split("\n")[0])
    ap.add_argument("trial_dir", type=Path)
    ap.add_argument("--frames", type=int, default=6, help="pictures in the strip")
    ap.add_argument("--gif", action="store_true", help="also write an animated GIF")
    ap.add_argument("--gui", action="store_true")
    ap.add_argument("--initial", action="store_true", help="grasp: replay the unlearned policy (θ = 0)")
    ap.add_argument("--compare", action="store_true", help="grasp: initial above learned, as the paper's Fig. 9")
    args = ap.parse_args(argv)
    try:
        cfg, saved = load_run(args.trial_dir)
        if cfg.exp.get("kind") == "grasp":
            if args.compare:
                compare_grasps(args.trial_dir, cfg, saved, args.frames, args.gif)
            else:
                replay_grasp(args.trial_dir, cfg, saved, args.frames, args.gif, args.gui, initial=args.initial)
        else:
            if args.initial or args.compare:
                raise InputError("--initial and --compare are for grasp experiments (exp.kind=grasp)")
            replay_reach(args.trial_dir, cfg, saved, args.frames, args.gif, args.gui)
    except StessError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
