"""The viewer's colour scales (kernels by weight, traces by return), the scale returns are shown on, legends."""

from __future__ import annotations

import numpy as np

# Kernels: yellow (no weight) to red (the largest), apart from the traces' viridis colours.
KERNEL_MAP, KERNEL_FLOOR = "YlOrRd", 0.25
TRACE_MAP = "viridis"


def colormap(values: np.ndarray, name: str = TRACE_MAP, floor: float = 0.0,
             lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """(N,3) uint8 colours of values scaled to [lo, hi] (default: their own finite range; constant: the
    middle colour), from ``floor`` to the end of the matplotlib colormap ``name``."""
    from matplotlib import colormaps

    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    if lo is None or hi is None:
        lo, hi = (float(v[finite].min()), float(v[finite].max())) if finite.any() else (0.0, 1.0)
    t = np.clip(np.where(finite, (v - lo) / (hi - lo), 0.0), 0, 1) if hi > lo else np.full(v.shape, 0.5)
    return (colormaps[name](floor + (1 - floor) * t)[:, :3] * 255).astype(np.uint8)


def kernel_colours(norms: np.ndarray) -> np.ndarray:
    """(N,3) colours of kernels by the norm of their weights, from 0 (pale yellow: no weight) to the largest
    (red); all zero (nothing learned yet): all pale yellow."""
    hi = float(np.max(norms, initial=0.0))
    return colormap(norms, KERNEL_MAP, KERNEL_FLOOR, 0.0, hi if hi > 0 else 1.0)


def return_scale(R: np.ndarray) -> tuple[np.ndarray, str]:
    """Returns on the scale that shows their differences, and its name.

    Eq. 9's grasp returns are e^(-700 d): 1e-23 … 3e-17 in one run, all "0.000"
    on a linear scale. Positive returns spanning more than two decades are shown
    as log10(R); others as they are.
    """
    R = np.asarray(R, dtype=np.float64)
    finite = R[np.isfinite(R)]
    if finite.size and (finite > 0).all() and finite.max() > 100 * finite.min():
        return np.log10(np.where(R > 0, R, np.nan)), "log10 return"
    return R, "return"


def scale_returns(R: np.ndarray, name: str) -> np.ndarray:
    """Returns on the scale ``name`` that :func:`return_scale` chose (log10 of non-positive ones: NaN)."""
    R = np.asarray(R, dtype=np.float64)
    return np.log10(np.where(R > 0, R, np.nan)) if name == "log10 return" else R


def format_return(R: float) -> str:
    """A return as the panel prints it: enough digits at any magnitude (1e-17 is not "0.000")."""
    return f"{R:.4g}" if R == 0 or 1e-3 <= abs(R) < 1e4 else f"{R:.3e}"


def legend_html(title: str, lo: float, hi: float, name: str, floor: float = 0.0) -> str:
    """A horizontal colour bar from ``lo`` to ``hi`` of the colormap ``name``, as GUI HTML."""
    stops = colormap(np.linspace(0.0, 1.0, 6), name, floor, 0.0, 1.0)
    grad = ", ".join(f"rgb({r},{g},{b})" for r, g, b in stops)
    return (f'<div style="font-size:0.8em;padding:0 0.5em">{title}'
            f'<div style="height:10px;border-radius:3px;background:linear-gradient(to right, {grad})"></div>'
            f'<div style="display:flex;justify-content:space-between"><span>{lo:.3g}</span>'
            f'<span>{hi:.3g}</span></div></div>')
