"""A roll-out exported headless: a ``.viser`` recording (viser's scene serializer, played back by viser's
own client) and a video rendered from the page's first camera by a headless Chromium, frame by frame.

The video needs Chromium and chromedriver (Debian: ``chromium``, ``chromium-driver``) and selenium (the
``viewer`` extra); MP4 also needs imageio-ffmpeg (in the extra), GIF only pillow.
"""

from __future__ import annotations

import importlib.util
import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import viser

from ..errors import InputError

if TYPE_CHECKING:   # annotations only
    from .run_view import RunView, Tab

VIDEO_SUFFIXES = (".mp4", ".gif")
SIZE = "1280,800"


def check_export_path(out: Path) -> Path:
    """``out`` if it names a video this can write (.mp4 or .gif) in an existing folder; InputError otherwise."""
    out = Path(out)
    if out.suffix.lower() not in VIDEO_SUFFIXES:
        raise InputError(f"--export {out}: the video must end in .mp4 or .gif")
    if not out.parent.is_dir():
        raise InputError(f"--export {out}: no folder {out.parent}")
    return out


def frame_steps(T: int, dt: float, fps: float) -> list[int]:
    """The roll-out steps shown at ``fps`` frames per second of real time (the last step included)."""
    stride = max(1, round(1.0 / (fps * dt)))
    steps = list(range(0, T, stride))
    return steps if steps[-1] == T - 1 else [*steps, T - 1]


def _select(tab: Tab, trial: int, which: str, rollout: int, step: int) -> None:
    # viser's setters are there but mypy does not see them (see Tab.tick).
    tab.trial.value = str(trial)  # type: ignore[misc]
    tab.switch_trial()
    tab.set.value = which  # type: ignore[misc]
    tab.switch_set()
    n = len(tab.shown_trial().members(which))
    if not -n <= rollout < n:
        raise InputError(f"--rollout {rollout}: trial {trial} has {n} {which} roll-outs")
    tab.rollout.value = range(n)[rollout]  # type: ignore[misc]
    tab.step.value = step  # type: ignore[misc]
    tab.show()


def record(server: viser.ViserServer, tab: Tab, steps: list[int], fps: float) -> bytes:
    """The ``.viser`` recording of ``tab``'s roll-out over ``steps`` at ``fps``."""
    serializer = server.get_scene_serializer()
    for k in steps:
        tab.step.value = k  # type: ignore[misc]
        tab.show()
        serializer.insert_sleep(1.0 / fps)
    return serializer.serialize()


def _browser(url: str) -> Any:
    """A headless Chromium (software WebGL) at ``url``; InputError naming what is missing."""
    chromium, driver = shutil.which("chromium") or shutil.which("chromium-browser"), shutil.which("chromedriver")
    if chromium is None or driver is None:
        raise InputError("--export needs chromium and chromedriver on PATH (Debian: apt-get install chromium "
                         "chromium-driver)")
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.options import Options
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        raise InputError('--export needs selenium: pip install -e ".[viewer]"') from None
    opts = Options()
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", f"--window-size={SIZE}",
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader"):
        opts.add_argument(arg)
    opts.binary_location = chromium
    browser = webdriver.Chrome(service=Service(driver), options=opts)
    browser.set_page_load_timeout(300)
    browser.get(url)
    return browser


def _client(server: viser.ViserServer, timeout: float = 120.0) -> viser.ClientHandle:
    """The first client once its camera has reported (its canvas size is known then)."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        for client in server.get_clients().values():
            if client.camera.update_timestamp > 0:
                return client
        time.sleep(0.2)
    raise InputError(f"--export: the headless Chromium did not connect within {timeout:.0f} s")


def render_video(server: viser.ViserServer, tab: Tab, steps: list[int], fps: float, out: Path) -> int:
    """``out`` (.mp4 or .gif): ``tab``'s roll-out rendered by a headless Chromium from the page's first camera;
    returns the number of frames."""
    import imageio.v2 as imageio

    browser = _browser(f"http://127.0.0.1:{server.get_port()}/")
    try:
        client = _client(server)
        h, w = client.camera.image_height, client.camera.image_width
        h, w = h - h % 16, w - w % 16   # whole macro blocks for H.264
        tab.step.value = steps[0]  # type: ignore[misc]
        tab.show()
        client.get_render(h, w, timeout=120)   # the first frame waits for the scene to arrive
        frames: list[npt.ArrayLike] = []
        for k in steps:
            tab.step.value = k  # type: ignore[misc]
            tab.show()
            server.flush()
            frames.append(np.asarray(client.get_render(h, w, timeout=120))[..., :3])
    finally:
        browser.quit()
    if out.suffix.lower() == ".gif":
        imageio.mimsave(out, frames, duration=1000.0 / fps, loop=0)
    else:
        if importlib.util.find_spec("imageio_ffmpeg") is None:
            raise InputError('--export .mp4 needs imageio-ffmpeg: pip install -e ".[viewer]" (or write a .gif)')
        imageio.mimsave(out, frames, fps=fps, codec="libx264", quality=7, macro_block_size=16)
    return len(frames)


def export(server: viser.ViserServer, view: RunView, out: Path, trial: int, rollout: int,
           which: str = "learning", fps: float = 25.0) -> dict[str, Any]:
    """Roll-out ``rollout`` of ``trial`` as ``out`` (video) and ``out`` with suffix .viser (recording);
    returns {video, recording, frames}. ``view`` is built without tabs of its own (``per_tab=False``)."""
    out = check_export_path(out)
    tab = view.open(server)
    T = view.trial(trial).arrays(which)[0].shape[1]
    steps = frame_steps(T, view.dt, fps)
    _select(tab, trial, which, rollout, steps[0])
    tab.panel = False
    recording = out.with_suffix(".viser")
    recording.write_bytes(record(server, tab, steps, fps))
    n = render_video(server, tab, steps, fps, out)
    return {"video": out, "recording": recording, "frames": n}
