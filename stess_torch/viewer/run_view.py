"""A finished run directory in the browser, each tab with its own trial, roll-out, step and playback."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import torch
import viser

from .colors import (
    KERNEL_FLOOR,
    KERNEL_MAP,
    TRACE_MAP,
    colormap,
    format_return,
    legend_html,
    return_scale,
    scale_returns,
)
from .measures import binding_pair
from .plots import add_return_plot, add_time_plot, return_plot_data, time_plot_data
from .run_data import LEARNING, Series, TrialData
from .world import Target, WorldView, frame_camera

if TYPE_CHECKING:   # annotations only
    from ..hierarchy import TaskHierarchy

FRAME_S = 0.04   # at most 25 frames/s, as the live view: a playing tab must not starve the renderer
# While playing, the panel's text and plots follow at most 5 times a second: re-rendering them at every
# frame kept a software-rendered page from answering (chromedriver timed out after 120 s under load 14).
PANEL_S = 0.2


def _short(level: str) -> str:
    """A level's name for the panel: its first task and how many more it stacks."""
    tasks = level.split("+")
    return tasks[0] if len(tasks) == 1 else f"{tasks[0]} (+{len(tasks) - 1} tasks)"


def traces(ee: np.ndarray, colours: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Line segments (R*(T-1),2,3) of end-effector traces (R,T,3) and their (R,3) colours per segment."""
    seg = np.stack([ee[:, :-1], ee[:, 1:]], axis=2).reshape(-1, 2, 3)
    rgb = np.repeat(colours, ee.shape[1] - 1, axis=0)
    return seg.astype(np.float32), np.repeat(rgb[:, None], 2, axis=1)


class RunView:
    """The trials of a run directory; every browser tab gets a :class:`Tab` of its own (``per_tab``), or one
    tab is drawn into the whole server (:meth:`open`, as the export and the headless tests use).

    ``make_world(target)`` draws the robot and scene into a server or client; ``series`` gives a roll-out's
    clearance and slacks along time. ``trial``, ``rollout`` and ``step`` (negative: from the end) are where a
    tab starts.
    """

    def __init__(self, server: viser.ViserServer, make_world: Callable[[Target], WorldView],
                 trials: Sequence[TrialData], dt: float, series: Series, title: str = "", trial: int = 0,
                 rollout: int = -1, step: int = 0, per_tab: bool = True) -> None:
        self.server, self.make_world, self.trials, self.dt = server, make_world, list(trials), float(dt)
        self.series, self.title, self.start = series, title, (trial, rollout, step)
        self.tabs: dict[int, Tab] = {}
        self._lock = threading.Lock()
        all_R = np.concatenate([t.R for t in self.trials] + [t.eval_R for t in self.trials])
        self.scaled_all, self.scale_name = return_scale(all_R)
        finite = self.scaled_all[np.isfinite(self.scaled_all)]
        self.R_range = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        # Every tab starts from this camera (a client's own camera is not known until it reports it).
        q = self.trials[0].q
        frame_camera(server, series.robot, series.scene, q.reshape(-1, q.shape[-1]),
                     [t.ee for t in self.trials] + [t.eval_ee for t in self.trials]
                     + [t.kernels for t in self.trials if t.kernels is not None])
        if per_tab:
            server.on_client_connect(self._connect)
            server.on_client_disconnect(lambda c: self._drop(c.client_id))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def scaled(self, R: np.ndarray) -> np.ndarray:
        """Returns on the scale of the whole run's (:func:`return_scale`)."""
        return scale_returns(R, self.scale_name)

    def trial(self, index: int) -> TrialData:
        return next(t for t in self.trials if t.index == index)

    def open(self, target: Target) -> Tab:
        """A tab drawn into ``target`` (a client, or the server for every tab at once)."""
        tab = Tab(self, target)
        key = target.client_id if isinstance(target, viser.ClientHandle) else -1
        with self._lock:
            self.tabs[key] = tab
        return tab

    def _connect(self, client: viser.ClientHandle) -> None:
        self.open(client)

    def _drop(self, key: int) -> None:
        with self._lock:
            self.tabs.pop(key, None)

    def _loop(self) -> None:
        while not self._stop.wait(FRAME_S):
            with self._lock:
                tabs = list(self.tabs.values())
            now = time.perf_counter()
            for tab in tabs:
                tab.tick(now)

    def close(self) -> None:
        self._stop.set()


class Tab:
    """One browser tab's controls, drawing and playback (a reload is a new tab, paused at its start)."""

    def __init__(self, view: RunView, target: Target) -> None:
        self.view, self.target = view, target
        self.world = world = view.make_world(target)
        self.playing, self._last = False, time.perf_counter()
        self.panel = True   # False: steps pose the scene only (the export: no panel re-rendered per frame)
        self._panel_at = 0.0
        self._lock = threading.RLock()
        self._shown: tuple[Any, ...] | None = None
        trial, rollout, step = view.start
        g = target.gui
        with target.atomic():
            g.add_markdown(view.title)
            self.trial = g.add_dropdown("trial", [str(t.index) for t in view.trials], initial_value=str(trial))
            self.set = g.add_dropdown("roll-outs", view.trial(trial).sets(), initial_value=LEARNING)
            n, T = len(view.trial(trial).R), view.trial(trial).q.shape[1]
            self.rollout = g.add_slider("roll-out", min=0, max=max(n - 1, 1), step=1,
                                        initial_value=range(max(n, 1))[rollout], disabled=n < 2)
            self.step = g.add_slider("step", min=0, max=max(T - 1, 1), step=1, initial_value=range(T)[step])
            self.play = g.add_button("play", icon=viser.Icon.PLAYER_PLAY)
            self.speed = g.add_slider("speed (x real time)", min=0.1, max=4.0, step=0.1, initial_value=1.0)
            self.info = g.add_markdown("")
            with g.add_folder("show"):
                toggles = {name: g.add_checkbox(name, initial_value=True)
                           for name in ("collision spheres", "kernels", "traces", "envelope")}
            lo, hi = view.R_range
            self.legends = g.add_html(legend_html(f"traces: {view.scale_name}", lo, hi, TRACE_MAP))
            self.kernel_legend = g.add_html("")
            self.return_plot = add_return_plot(g, view.trials, trial, None)
            self.clearance_plot: viser.GuiUplotHandle | None = None
            self.slack_plot: viser.GuiUplotHandle | None = None
        toggles["collision spheres"].on_update(lambda e: world.show_spheres(bool(e.target.value)))
        toggles["kernels"].on_update(lambda e: world.show_kernels(bool(e.target.value)))
        toggles["envelope"].on_update(lambda e: world.show_envelope(bool(e.target.value)))
        toggles["traces"].on_update(lambda e: self._show_traces(bool(e.target.value)))
        self.toggles = toggles
        self.trial.on_update(lambda _: self.switch_trial())
        self.set.on_update(lambda _: self.switch_set())
        self.rollout.on_update(lambda _: self.show())
        self.step.on_update(lambda _: self.show())
        self.play.on_click(lambda _: self.toggle())
        self.traces: viser.SceneNodeHandle | None = None
        self.current: viser.SceneNodeHandle | None = None
        self.draw_trial()
        self.show()

    # ------------------------------------------------------------------ selection

    def shown_trial(self) -> TrialData:
        return self.view.trial(int(self.trial.value))

    def draw_trial(self) -> None:
        """The shown trial's traces (coloured by return on the scale over all trials) and its kernels."""
        t, s = self.shown_trial(), self.target.scene
        lo, hi = self.view.R_range
        with self.target.atomic():
            if len(t.R):
                seg, rgb = traces(t.ee, colormap(self.view.scaled(t.R), TRACE_MAP, lo=lo, hi=hi))
                self.traces = s.add_line_segments("/traces", seg, rgb, thickness=0.0015,
                                                  visible=bool(self.toggles["traces"].value))
                self.current = s.add_spline_catmull_rom("/current", t.ee[0], thickness=0.007, color=(255, 120, 0))
            if t.kernels is not None:
                self.world.draw_kernels(t.kernels, t.weights)
                self.world.show_kernels(bool(self.toggles["kernels"].value))
                w = np.zeros(len(t.kernels)) if t.weights is None else \
                    np.linalg.norm(t.weights.reshape(len(t.kernels), -1), axis=1)
                self.kernel_legend.content = legend_html(f"kernels of trial {t.index}: |weight|", 0.0,
                                                         float(w.max()), KERNEL_MAP, KERNEL_FLOOR)

    def _show_traces(self, on: bool) -> None:
        if self.traces is not None:
            self.traces.visible = on

    def switch_trial(self) -> None:
        t = self.shown_trial()
        with self._lock:
            self.set.options = t.sets()
            self.set.value = LEARNING  # type: ignore[misc]  # (viser's setter: see tick)
            self._members()
            self.draw_trial()
            self.return_plot.data = return_plot_data(self.view.trials, t.index, int(self.rollout.value))
        self.show()

    def switch_set(self) -> None:
        with self._lock:
            self._members()
        self.show()

    def _members(self) -> list[tuple[int, str]]:
        members = self.shown_trial().members(str(self.set.value))
        n = len(members)
        self.rollout.max = max(n - 1, 1)
        self.rollout.disabled = n < 2
        if int(self.rollout.value) >= n:
            self.rollout.value = max(n - 1, 0)  # type: ignore[misc]  # (viser's setter: see tick)
        return members

    def selected(self) -> tuple[TrialData, str, int, str] | None:
        """(trial, set, index into its arrays, label) of the selected roll-out; None if the set is empty."""
        t, which = self.shown_trial(), str(self.set.value)
        members = t.members(which)
        if not members:
            return None
        i, label = members[min(int(self.rollout.value), len(members) - 1)]
        return t, which, i, label

    # ------------------------------------------------------------------ playback

    def toggle(self) -> None:
        """Play or pause; the button says what a click does next."""
        with self._lock:
            self.playing = not self.playing
            self._last = time.perf_counter()
            self.play.label = "pause" if self.playing else "play"
            self.play.icon = viser.Icon.PLAYER_PAUSE if self.playing else viser.Icon.PLAYER_PLAY
            self._shown = None   # paused: the panel catches up with the frame shown
        self.show()

    def tick(self, now: float) -> None:
        """Advance a playing tab by the time since its last frame at its speed (a frame every FRAME_S or more)."""
        if not self.playing:
            return
        sel = self.selected()
        if sel is None:
            return
        T = sel[0].q.shape[1]
        steps = int(float(self.speed.value) * (now - self._last) / self.view.dt)
        if steps < 1:
            return
        self._last += steps * self.view.dt / float(self.speed.value)
        # on_update calls show(). viser has a setter, but mypy does not see it: it is not defined right
        # after the getter in viser/_gui_handles.py (another method sits between them).
        self.step.value = (int(self.step.value) + steps) % T  # type: ignore[misc]
        self.show()

    def show(self) -> None:
        """Pose the arm at the selected roll-out and step; update the pair, the panel and the plots."""
        with self._lock:
            sel = self.selected()
            if sel is None:
                self.info.content = "this trial logged no roll-out"
                return
            t, which, i, label = sel
            step = min(int(self.step.value), t.q.shape[1] - 1)
            key = (t.index, which, i, step)
            if key == self._shown:
                return
            q, ee, R = t.arrays(which)
            clearance, names, slacks = self.view.series.of(t, which, i)
            with self.target.atomic():
                if self.current is not None:
                    self.current.points = ee[i]   # type: ignore[attr-defined]
                centers = self.world.set_q(q[i, step])
                pair = binding_pair(self.world.robot, self.world.scene, centers)
                self.world.show_pair(pair)
                now = time.perf_counter()
                if not self.panel or (self.playing and now - self._panel_at < PANEL_S):
                    self._shown = key
                    return
                self._panel_at = now
                flag = " (collided)" if which != "evaluation" and t.collided[i] else ""
                lines = [f"**trial {t.index}, {label}**{flag}: return {format_return(float(R[i]))}, step {step} "
                         f"(t = {step * self.view.dt:.2f} s)"]
                if pair is not None:
                    lines.append(f"binding pair: sphere {pair['sphere']} ({pair['link']}) – {pair['obstacle']}, "
                                 f"clearance {pair['clearance'] * 1e3:.1f} mm")
                if names:
                    lines.append("slack per level (max |w|):")
                    lines += [f"- {_short(n)}: {slacks[k, step]:.2e}" for k, n in enumerate(names)]
                self.info.content = "\n\n".join(lines[:2]) + "\n\n" + "\n".join(lines[2:])
                self._plots(t, which, i, step, clearance, names, slacks)
            self._shown = key

    def _plots(self, t: TrialData, which: str, i: int, step: int, clearance: np.ndarray, names: list[str],
               slacks: np.ndarray) -> None:
        time_s = np.arange(len(clearance)) * self.view.dt
        rows = [clearance * 1e3]
        logs = [np.log10(np.maximum(s, 1e-12)) for s in slacks]
        key = (t.index, which, i)
        if self.clearance_plot is None or getattr(self, "_plotted", None) != key:
            for h in (self.clearance_plot, self.slack_plot):
                if h is not None:
                    h.remove()
            g = self.target.gui
            self.clearance_plot = add_time_plot(g, "clearance (mm)", time_s, rows, ["clearance"], step)
            self.slack_plot = add_time_plot(g, "log10 slack per level", time_s, logs,
                                            [_short(n) for n in names], step) if names else None
            self._plotted = key
            learn = int(i) if which == LEARNING or which == "collided" else None
            self.return_plot.data = return_plot_data(self.view.trials, t.index, learn)
            return
        self.clearance_plot.data = time_plot_data(time_s, rows, step)
        if self.slack_plot is not None:
            self.slack_plot.data = time_plot_data(time_s, logs, step)


def level_slacks(hierarchy: TaskHierarchy, q: npt.ArrayLike) -> list[tuple[str, float]]:
    """(level name, max |slack|) of every level of ``hierarchy`` at q (n,)."""
    step = hierarchy.step(torch.as_tensor(np.asarray(q), dtype=torch.float64).reshape(1, -1))
    names = ["+".join(t.name for t in lvl) for lvl in hierarchy.levels]
    return [(n, float(w.abs().max()) if w.numel() else 0.0) for n, w in zip(names, step.solution.slacks, strict=True)]
