"""The live view of a training run: a TrialRunner observer that draws the newest roll-out of each trial."""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .colors import colormap, format_return
from .measures import binding_pair, kernel_points
from .world import WorldView, frame_camera, start_server

if TYPE_CHECKING:   # annotations only
    from ..runs.runner import TrialRunner


class LiveView:
    """A ``TrialRunner`` observer: the newest roll-out of each trial, streamed while the run trains.

    Called as ``view(runner, rows, results)`` at the end of every lockstep
    iteration (``TrialRunner.observers``). Draws each trial's newest learning
    roll-out as a trace coloured by return (over everything seen so far), poses
    the arm along the newest roll-out of the trial the slider picks, and shows
    its binding clearance pair and the largest safety slack the roll-out logged
    (the cascade is not re-solved here: the training thread owns the hierarchy).
    """

    def __init__(self, runner: TrialRunner, host: str = "127.0.0.1", port: int = 8080) -> None:
        self.server = start_server(host, port)
        self.world = WorldView(self.server, runner.robot, runner.setup.scene)
        centers = getattr(runner.setup, "kernel_centers", None)
        self.kernel_xyz = kernel_points(runner.setup, centers) if centers is not None else None
        self.world.draw_kernels(self.kernel_xyz, None)
        frame_camera(self.server, runner.robot, runner.setup.scene,
                     points=[] if self.kernel_xyz is None else [self.kernel_xyz])
        self.dt = runner.dt
        g = self.server.gui
        g.add_markdown(f"**live: {runner.exp.name}** ({runner.robot.name}, {len(runner.trials)} trials)")
        spheres = g.add_checkbox("collision spheres", initial_value=True)
        spheres.on_update(lambda _: self.world.show_spheres(spheres.value))
        self.trial = g.add_slider("trial", min=0, max=max(len(runner.trials) - 1, 1), step=1, initial_value=0,
                                  disabled=len(runner.trials) < 2)
        self.status = g.add_markdown("training …")
        self.info = g.add_markdown("waiting for the first roll-out")
        self.finished = False
        self.newest: dict[int, dict[str, Any]] = {}
        self._all_R: list[float] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        served = self.server.get_host()
        print(f"viewer: http://{'localhost' if served in ('127.0.0.1', '::1') else served}:{self.server.get_port()}",
              flush=True)

    def __call__(self, runner: TrialRunner, rows: Sequence[tuple[Any, ...]],
                 results: Sequence[tuple[Any, ...]]) -> None:
        # One result per row (TrialRunner._run_rows).
        for (t, kind, _), (batch, b, _d, _Q, R, _ok) in zip(rows, results, strict=True):
            if kind != "learn":
                continue
            self.newest[t.index] = {"q": batch.q[b].float().numpy(), "ee": batch.ee[b].float().numpy(), "R": R,
                                    "slack": float(batch.safety_slack[b]), "n": t.learner.n_rollouts}
            self._all_R.append(R)
        lo, hi = min(self._all_R, default=0.0), max(self._all_R, default=1.0)
        for i, v in self.newest.items():
            rgb = colormap(np.array([lo, v["R"], hi]))[1] if hi > lo else (120, 120, 120)
            self.server.scene.add_spline_catmull_rom(f"/traces/trial_{i}", v["ee"], thickness=0.003, color=rgb)
        if self.kernel_xyz is not None:
            trial = next((t for t in runner.trials if t.index == int(self.trial.value)), runner.trials[0])
            weights = getattr(trial.policy, "weights", None)
            if weights is not None:
                self.world.draw_kernels(self.kernel_xyz, weights.detach().numpy())

    def _loop(self) -> None:
        # ~25 frames/s, stepping through the roll-out at its own pace, and only while a browser watches: the
        # training thread shares the GIL with this one (per-step frames at load 6 cost it ~40% wall time).
        t, last = 0, time.perf_counter()
        while not self._stop.wait(max(self.dt, 0.04)):
            now = time.perf_counter()
            v = self.newest.get(int(self.trial.value))
            if v is None or not self.server.get_clients():
                last = now
                continue
            t = (t + max(1, round((now - last) / self.dt))) % len(v["q"])
            last = now
            centers = self.world.set_q(v["q"][t])
            pair = binding_pair(self.world.robot, self.world.scene, centers)
            self.world.show_pair(pair)
            text = f"trial {int(self.trial.value)}, roll-out {v['n']}: return {format_return(v['R'])}, step {t}"
            if pair is not None:
                text += f"\n\nbinding pair: {pair['link']} – {pair['obstacle']}, {pair['clearance'] * 1e3:.1f} mm"
            self.info.content = text + f"\n\nlargest safety slack of the roll-out: {v['slack']:.2e}"

    def finish(self, summary: dict[str, Any] | None = None) -> None:
        """Training has ended: the page says so and keeps showing each trial's last roll-out."""
        self.finished = True
        text = "**finished**: training ended"
        if summary:
            rows = summary.get("trials", [])
            text += (f"; {sum(bool(t.get('converged')) for t in rows)}/{len(rows)} trials converged, "
                     f"{sum(bool(t.get('collided')) for t in rows)} collided")
        self.status.content = text

    def close(self) -> None:
        self._stop.set()
        self.server.stop()


# ------------------------------------------------------------------------- the demo hierarchy
