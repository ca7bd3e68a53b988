"""The page's plots (viser's uPlot): return against roll-out for every trial, and along the selected
roll-out its clearance and each level's slack against time, with a marker at the current step.

uPlot draws NaN as nothing; every axis gets an explicit range so that no NaN reaches its autoscaling.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import viser

from .colors import return_scale
from .run_data import TrialData

_TRIAL_RGB = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
              (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))


def _css(rgb: Sequence[int], alpha: float = 1.0) -> str:
    return f"rgba({rgb[0]},{rgb[1]},{rgb[2]},{alpha})"


def _range(*arrays: np.ndarray) -> tuple[float, float]:
    v = np.concatenate([np.ravel(a) for a in arrays]) if arrays else np.zeros(0)
    v = v[np.isfinite(v)]
    if not v.size:
        return 0.0, 1.0
    lo, hi = float(v.min()), float(v.max())
    pad = 0.05 * (hi - lo) if hi > lo else max(abs(lo) * 0.1, 1e-3)
    return lo - pad, hi + pad


def _points(label: str, rgb: Sequence[int], size: float) -> dict[str, Any]:
    return {"label": label, "stroke": _css(rgb), "width": 0, "points": {"show": True, "size": size, "fill": _css(rgb)}}


def return_plot_data(trials: Sequence[TrialData], shown: int, marker: int | None) -> tuple[np.ndarray, ...]:
    """x = learning roll-out (1-based), one series per trial (the scale of :func:`return_scale` over all of
    them), then the shown trial's evaluation returns (at the roll-out count they followed), its collided
    roll-outs, and the current roll-out."""
    n = max((len(t.R) for t in trials), default=0)
    scaled, _ = return_scale(np.concatenate([t.R for t in trials] + [t.eval_R for t in trials]))
    x = np.arange(1, max(n, 1) + 1, dtype=np.float64)
    out, k = [x], 0
    parts = {}
    for t in trials:
        y = np.full(len(x), np.nan)
        y[:len(t.R)] = scaled[k:k + len(t.R)]
        k += len(t.R)
        parts[t.index] = y
        out.append(y)
    evals = {}
    for t in trials:
        evals[t.index] = scaled[k:k + len(t.eval_R)]
        k += len(t.eval_R)
    t = next(t for t in trials if t.index == shown)
    ev = np.full(len(x), np.nan)
    for after, v in zip(t.eval_after, evals[t.index], strict=True):
        ev[min(max(int(after), 1), len(x)) - 1] = v
    col = np.where(np.arange(len(x)) < len(t.collided), np.pad(t.collided, (0, len(x) - len(t.collided))), False)
    now = np.full(len(x), np.nan)
    if marker is not None and 0 <= marker < len(t.R):
        now[marker] = parts[t.index][marker]
    out += [ev, np.where(col, parts[t.index], np.nan), now]
    return tuple(out)


def add_return_plot(gui: viser.GuiApi, trials: Sequence[TrialData], shown: int, marker: int | None
                    ) -> viser.GuiUplotHandle:
    data = return_plot_data(trials, shown, marker)
    _, name = return_scale(np.concatenate([t.R for t in trials]))
    series: list[dict[str, Any]] = [{"label": "roll-out"}]
    series += [{"label": f"trial {t.index}", "stroke": _css(_TRIAL_RGB[t.index % 10]), "width": 1.5}
               for t in trials]
    series += [_points("evaluation", (0, 0, 0), 7), _points("collided", (230, 0, 0), 9),
               _points("shown", (255, 120, 0), 11)]
    lo, hi = _range(*data[1:])
    return gui.add_uplot(data, tuple(series), title=f"{name} per learning roll-out", aspect=1.6,  # type: ignore[arg-type]
                         scales={"x": {"time": False, "auto": False, "range": [0.0, float(len(data[0]) + 1)]},
                                 "y": {"auto": False, "range": [lo, hi]}})


def time_plot_data(t: np.ndarray, rows: Sequence[np.ndarray], step: int) -> tuple[np.ndarray, ...]:
    """x = time (s), the rows, then a marker on the first row at the current step."""
    marker = np.full(len(t), np.nan)
    if rows and 0 <= step < len(t):
        marker[step] = rows[0][step]
    return (t, *rows, marker)


def add_time_plot(gui: viser.GuiApi, title: str, t: np.ndarray, rows: Sequence[np.ndarray], labels: Sequence[str],
                  step: int) -> viser.GuiUplotHandle:
    data = time_plot_data(t, rows, step)
    series: list[dict[str, Any]] = [{"label": "t (s)"}]
    series += [{"label": lab, "stroke": _css(_TRIAL_RGB[k % 10]), "width": 1.5} for k, lab in enumerate(labels)]
    series.append(_points("now", (255, 120, 0), 10))
    lo, hi = _range(*rows)
    return gui.add_uplot(data, tuple(series), title=title, aspect=1.8,  # type: ignore[arg-type]
                         scales={"x": {"time": False, "auto": False, "range": [0.0, float(t[-1]) if len(t) else 1.0]},
                                 "y": {"auto": False, "range": [lo, hi]}})
