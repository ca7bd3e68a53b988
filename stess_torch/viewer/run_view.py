"""A finished run directory in the browser: roll-out traces, sliders, the binding pair and each level's slack."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import torch
import viser

from .world import WorldView, binding_pair, colormap

if TYPE_CHECKING:   # annotations only
    from ..hierarchy import TaskHierarchy


def _short(level: str) -> str:
    """A level's name for the panel: its first task and how many more it stacks."""
    tasks = level.split("+")
    return tasks[0] if len(tasks) == 1 else f"{tasks[0]} (+{len(tasks) - 1} tasks)"


def _traces(ee: np.ndarray, returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Line segments (R*(T-1),2,3) of end-effector traces (R,T,3) and their colours by return."""
    seg = np.stack([ee[:, :-1], ee[:, 1:]], axis=2).reshape(-1, 2, 3)
    rgb = np.repeat(colormap(returns), ee.shape[1] - 1, axis=0)
    return seg.astype(np.float32), np.repeat(rgb[:, None], 2, axis=1)


# ------------------------------------------------------------------------- a finished run

class RunView:
    """One trial of a run directory: traces, roll-out slider, play/pause, clearance pair and slacks.

    ``hierarchy_at(q) -> list[(level name, max |slack|)]`` recomputes the cascade at q
    (the run's hierarchy, see ``cli/view.py``); None shows no slacks. ``rollout`` and
    ``step`` (negative: from the end) are where the sliders start.
    """

    def __init__(self, server: viser.ViserServer, world: WorldView, data: dict[str, Any], dt: float,
                 hierarchy_at: Callable[[np.ndarray], list[tuple[str, float]]] | None = None,
                 title: str = "", rollout: int = -1, step: int = 0) -> None:
        self.server, self.world, self.dt = server, world, float(dt)
        self.q, self.ee, self.R = data["q"], data["ee"], data["R"]
        self.hierarchy_at = hierarchy_at
        self._lock = threading.Lock()
        s, g = server.scene, server.gui
        if len(self.R):
            seg, rgb = _traces(self.ee, self.R)
            s.add_line_segments("/traces", seg, rgb, thickness=0.0015)
            self.current = s.add_spline_catmull_rom("/current", self.ee[0], thickness=0.007, color=(255, 120, 0))
        g.add_markdown(title)
        spheres = g.add_checkbox("collision spheres", initial_value=True)
        spheres.on_update(lambda _: world.show_spheres(spheres.value))
        n, T = len(self.R), self.q.shape[1] if len(self.R) else 1
        self.rollout = g.add_slider("roll-out", min=0, max=max(n - 1, 0), step=1,
                                    initial_value=range(max(n, 1))[rollout], disabled=n < 2)
        self.step = g.add_slider("step", min=0, max=T - 1, step=1, initial_value=range(T)[step])
        self.play = g.add_button("play / pause")
        self.info = g.add_markdown("")
        self.playing = False
        self.rollout.on_update(lambda _: self.show())
        self.step.on_update(lambda _: self.show())
        self.play.on_click(lambda _: self.toggle())
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        self.show()

    def toggle(self) -> None:
        self.playing = not self.playing

    def _loop(self) -> None:
        while not self._stop.wait(self.dt):
            if self.playing and len(self.R):
                # on_update calls show(). viser has a setter, but mypy does not see it: it is not defined right
                # after the getter in viser/_gui_handles.py (another method sits between them).
                self.step.value = (int(self.step.value) + 1) % self.q.shape[1]  # type: ignore[misc]

    def show(self) -> None:
        """Pose the arm at the current roll-out and step; update the pair and the slack panel."""
        if not len(self.R):
            self.info.content = "this trial logged no roll-out"
            return
        with self._lock:
            r, t = int(self.rollout.value), int(self.step.value)
            self.current.points = self.ee[r]
            centers = self.world.set_q(self.q[r, t])
            pair = binding_pair(self.world.robot, self.world.scene, centers)
            self.world.show_pair(pair)
            lines = [f"**roll-out {r}** return {self.R[r]:.3f}, step {t} (t = {t * self.dt:.2f} s)"]
            if pair is not None:
                lines.append(f"binding pair: sphere {pair['sphere']} ({pair['link']}) – {pair['obstacle']}, "
                             f"clearance {pair['clearance'] * 1e3:.1f} mm")
            if self.hierarchy_at is not None:
                lines.append("slack per level (max |w|):")
                lines += [f"- {_short(name)}: {value:.2e}" for name, value in self.hierarchy_at(self.q[r, t])]
            self.info.content = "\n\n".join(lines[:2]) + "\n\n" + "\n".join(lines[2:])

    def close(self) -> None:
        self._stop.set()


# ------------------------------------------------------------------------- live training


def level_slacks(hierarchy: TaskHierarchy, q: npt.ArrayLike) -> list[tuple[str, float]]:
    """(level name, max |slack|) of every level of ``hierarchy`` at q (n,)."""
    step = hierarchy.step(torch.as_tensor(np.asarray(q), dtype=torch.float64).reshape(1, -1))
    names = ["+".join(t.name for t in lvl) for lvl in hierarchy.levels]
    return [(n, float(w.abs().max()) if w.numel() else 0.0) for n, w in zip(names, step.solution.slacks, strict=True)]
