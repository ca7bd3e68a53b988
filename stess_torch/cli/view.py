"""See a run in the browser: stess-view RUN_DIR [--trial K] [--port P] [--host 127.0.0.1] [--rollout R] [--step T]
[--export OUT.mp4|OUT.gif [--fps 25]]

(or: python scripts/view.py RUN_DIR ...). Serves a local web page (viser, the
``viewer`` extra: ``pip install -e ".[viewer]"``) with the run's robot, the
collision spheres, the scene's obstacles, objects and target, the grasp
envelope, the RBF kernel centres coloured by the norm of their learned weights,
and the shown trial's logged roll-outs as end-effector traces coloured by
return. Each browser tab picks its own trial, roll-out set (learning,
evaluation, collided) and roll-out, and plays it over time; at the current step
the page shows the binding clearance pair (the sphere–obstacle pair of smallest
clearance) and each level's slack of the run's own cascade at that
configuration, with plots of the returns and of clearance and slacks along the
roll-out. ``--export OUT.mp4`` (or .gif) writes the roll-out ``--rollout`` of
``--trial`` as a video rendered by a headless Chromium, and OUT.viser, viser's
recording of it, then exits (viewer/export.py).

The slacks are recomputed with the trial's learned θ in the movement slot: the
exploration noise of a logged roll-out is not stored, so the movement level's
slack is that of the noise-free policy at the logged q; the levels above it do
not depend on the command.

Binds to 127.0.0.1 unless ``--host`` says otherwise. Reads only RUN_DIR
(summary.json, scene.json, the run's config, trial_XX/{rollouts.npz, policy.pt}
with ``weights_only=True``); the page itself serves nothing from disk. A folder
that is not a run directory, or a trial it does not hold, ends with one line
naming it, exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from stess_torch.errors import InputError, StessError

if TYPE_CHECKING:   # annotations only: viser and the experiments load when a view is built
    import viser

    from stess_torch.experiments.grasp import GraspSetup
    from stess_torch.experiments.reach import ReachSetup
    from stess_torch.viewer import RunView


def check_run_dir(run_dir: Path, trial: int) -> Path:
    """RUN_DIR/trial_KK of a train.py run directory; InputError naming what is missing."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir} is not a directory")
    missing = [name for name in ("scene.json", "summary.json") if not (run_dir / name).is_file()]
    if missing:
        raise InputError(f"{run_dir} is not a run directory of train.py (no {', '.join(missing)})")
    trial_dir = run_dir / f"trial_{trial:02d}"
    if not (trial_dir / "rollouts.npz").is_file():
        held = sorted(int(p.name[6:]) for p in run_dir.glob("trial_[0-9][0-9]") if (p / "rollouts.npz").is_file())
        raise InputError(f"{run_dir} has no trial {trial} ({trial_dir.name}/rollouts.npz); its trials: {held}")
    return trial_dir


def load_rollouts(trial_dir: Path) -> dict[str, np.ndarray]:
    """q (R,T,n), ee (R,T,3), R (R,) of a trial's rollouts.npz (plain arrays: no pickle)."""
    path = Path(trial_dir) / "rollouts.npz"
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in ("q", "ee", "R")}
    except (OSError, ValueError, KeyError) as e:
        raise InputError(f"{path}: not a readable rollouts.npz ({e})") from None


def build_view(run_dir: Path, trial: int, host: str = "127.0.0.1", port: int = 8080, rollout: int = -1,
               step: int = 0, per_tab: bool = True) -> tuple[viser.ViserServer, RunView]:
    """Start the server and serve every trial of ``run_dir``, each tab starting at trial ``trial``,
    ``rollout``, ``step``; returns (server, RunView). ``per_tab=False``: no tab of its own per browser
    (draw one with ``RunView.open(server)``, as the export does)."""
    from stess_torch.cli.replay import (
        _solver_spec,
        load_run,
        recorded_scene,
        replay_robot,
    )
    from stess_torch.experiments.rollout import ExploringCommand
    from stess_torch.runs.factories import load_policy

    trial_dir = check_run_dir(run_dir, trial)
    cfg, _ = load_run(trial_dir)
    data = load_rollouts(trial_dir)
    n, T = data["q"].shape[:2]
    if n and not (-n <= rollout < n and -T <= step < T):
        raise InputError(f"{trial_dir}: --rollout {rollout} / --step {step} outside its {n} roll-outs of {T} steps")
    scene = recorded_scene(trial_dir)
    assert scene is not None   # check_run_dir found the run's scene.json
    robot = replay_robot(cfg, scene)
    kind = cfg.exp.get("kind", "reach")
    setup: GraspSetup | ReachSetup
    if kind == "grasp":
        from stess_torch.experiments.grasp import build_grasp

        setup = build_grasp(cfg.exp, robot, solver=_solver_spec(cfg, grasp=True), damping=float(cfg.solver.damping))
    elif kind == "reach":
        from stess_torch.experiments.reach import build_reach

        setup = build_reach(cfg.exp, robot, solver=_solver_spec(cfg), damping=float(cfg.solver.damping))
    else:
        raise InputError(f"{run_dir}: exp.kind={kind!r} is not viewable (reach and grasp runs are)")

    from stess_torch import (
        viewer,  # viser only from here on: the checks above need no extra
    )
    from stess_torch.viewer.run_data import Series, read_trial
    from stess_torch.viewer.world import Target

    trials = []
    for d in sorted(p for p in Path(run_dir).glob("trial_[0-9][0-9]") if (p / "rollouts.npz").is_file()):
        t = read_trial(d / "rollouts.npz", int(d.name[6:]), robot)
        if (d / "policy.pt").is_file():
            _, saved = load_run(d)
            state = saved["policy"]
            if "centers" in state:
                t.kernels = viewer.kernel_points(setup, state["centers"])
                t.weights = state["weights"].numpy() if "weights" in state else None
            policy = load_policy(cfg.policy, setup, state, d / "policy.pt")
            theta = policy.get_flat().detach()
            t.set_policy = lambda p=policy, th=theta: setup.policy_slot.set_policy(
                ExploringCommand(p, th, None, guard=False))
        trials.append(t)
    envelope = scene.extra.get("grasp_envelope") if scene.extra else None
    if envelope is not None and "heights" not in envelope and hasattr(setup, "envelope"):
        envelope = dict(envelope, heights=list(setup.envelope.heights()))   # runs from before scene.json had them

    def make_world(target: Target) -> viewer.WorldView:
        world = viewer.WorldView(target, robot, scene)
        if envelope is not None:
            world.draw_envelope(envelope)
        return world

    server = viewer.start_server(host, port)
    title = f"**{cfg.exp.name}**: {len(trials)} trials, robot {robot.name}, sim {cfg.sim.name}"
    series = Series(robot, scene, setup.hierarchy)
    view = viewer.RunView(server, make_world, trials, float(cfg.sim.get("dt", 0.01)), series, title=title,
                          trial=trial, rollout=rollout, step=step, per_tab=per_tab)
    return server, view


def main(argv: list[str] | None = None) -> None:
    """``stess-view``: serve one trial of a run directory until Ctrl-C; bad input: one line, exit 2."""
    ap = argparse.ArgumentParser(prog="stess-view", description=__doc__.split("\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--trial", type=int, default=0, help="which trial_KK (default 0)")
    ap.add_argument("--port", type=int, default=8080)
    ap.add_argument("--host", default="127.0.0.1", help="interface to bind (default: this machine only)")
    ap.add_argument("--rollout", type=int, default=-1, help="roll-out shown first (negative: from the last)")
    ap.add_argument("--step", type=int, default=0, help="time step shown first (negative: from the end)")
    ap.add_argument("--export", type=Path, default=None, metavar="OUT.mp4|OUT.gif",
                    help="write roll-out --rollout of --trial as a video and OUT.viser (a recording), headless; "
                         "then exit")
    ap.add_argument("--fps", type=float, default=25.0, help="--export: frames per second of real time")
    args = ap.parse_args(argv)
    try:
        check_run_dir(args.run_dir, args.trial)   # before importing viser: a typo is named even without the extra
        if args.export is not None:
            if args.fps <= 0:
                raise InputError(f"--fps {args.fps}: must be positive")
            export_path = Path(args.export)
            if export_path.suffix.lower() not in (".mp4", ".gif"):
                raise InputError(f"--export {export_path}: the video must end in .mp4 or .gif")
        try:
            import viser  # noqa: F401  (only whether the extra is installed)
        except ImportError:
            raise InputError('stess-view needs the viewer extra: pip install -e ".[viewer]"') from None
        server, view = build_view(args.run_dir, args.trial, args.host, args.port, args.rollout, args.step,
                                  per_tab=args.export is None)
        if args.export is not None:
            from stess_torch.viewer.export import export

            try:
                done = export(server, view, args.export, args.trial, args.rollout, fps=args.fps)
            finally:
                view.close()
                server.stop()
            print(f"wrote {done['video']} ({done['frames']} frames) and {done['recording']}", flush=True)
            return
    except StessError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    print(f"viewer: http://{'localhost' if args.host in ('127.0.0.1', '::1') else args.host}:{server.get_port()}"
          f"  (Ctrl-C to stop)", flush=True)
    from stess_torch.viewer import wait_forever

    wait_forever([view.close, server.stop])


if __name__ == "__main__":
    main()
