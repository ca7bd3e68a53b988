"""The browser viewer (stess-view, train.py view=true): a real run, a real server, a real headless Chromium.

The page test needs the ``viewer`` extra (viser, selenium) and Debian's
``chromium`` + ``chromium-driver``; it is skipped, saying which is missing, only
when they are absent. Everything else runs without them.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import socket
import subprocess
import sys
import time
import tomllib
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
CHROMIUM, CHROMEDRIVER = shutil.which("chromium"), shutil.which("chromedriver")
HAVE_EXTRA = all(importlib.util.find_spec(m) is not None for m in ("viser", "selenium"))
needs_extra = pytest.mark.skipif(not HAVE_EXTRA, reason='needs the viewer extra: pip install -e ".[viewer]"')
needs_browser = pytest.mark.skipif(not (CHROMIUM and CHROMEDRIVER),
                                   reason="needs Debian's chromium and chromium-driver (apt-get install chromium "
                                          "chromium-driver)")
# A page showing only the ground grid measured ~130 over this region, the reach run ~1300 (1280x800 window).
MIN_VARIANCE = 500.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _train(out: Path, *extra: str, timeout: int = 600) -> subprocess.CompletedProcess:
    # MKL's default kernels depend on buffer alignment: any extra import (viser's included) moves the heap
    # and the last bit of a float32 q with it. COMPATIBLE makes runs bitwise comparable.
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "train.py"), "exp=reach2d_plane", "sim=kinematic",
                           "workers=1", "progress=false", f"hydra.run.dir={out}", *extra],
                          env=dict(ENV, MKL_CBWR="COMPATIBLE"), cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def _trained(tmp_path_factory, name: str, *extra: str) -> Path:
    """A reach2d_plane run trained into a fresh folder ``name``/run (``_train``'s overrides plus ``extra``)."""
    out = tmp_path_factory.mktemp(name) / "run"
    done = _train(out, *extra)
    assert done.returncode == 0, done.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return _trained(tmp_path_factory, "viewer", "trials=1", "exp.rollouts=16")


def _view(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "view.py"), *args], env=ENV, cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


def test_the_package_never_imports_viser():
    code = ("import sys, stess_torch, stess_torch.runs.run, stess_torch.cli.view; "
            "print('viser' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], env=ENV, cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0 and done.stdout.strip().splitlines()[-1] == "False", done.stdout + done.stderr


def test_stess_view_is_an_entry_point_and_viser_an_extra():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert meta["scripts"]["stess-view"] == "stess_torch.cli.view:main"
    assert any(r.startswith("viser") for r in meta["optional-dependencies"]["viewer"])
    assert not any(r.startswith("viser") for r in meta["dependencies"])


def test_a_folder_that_is_no_run_dir_is_one_error_line(tmp_path):
    done = _view(str(tmp_path))
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert done.returncode == 2 and len(errors) == 1 and str(tmp_path) in errors[0], done.stderr
    assert "Traceback" not in done.stderr


def test_a_trial_the_run_lacks_is_one_error_line(run_dir):
    done = _view(str(run_dir), "--trial", "7")
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert done.returncode == 2 and len(errors) == 1, done.stderr
    assert "trial 7" in errors[0] and str(run_dir) in errors[0], errors


def test_observers_see_every_iteration(run_dir, tmp_path):
    """The runner's hook: called once per lockstep iteration with the rows and results it rolled out."""
    from omegaconf import OmegaConf

    from stess_torch.runs.runner import TrialRunner

    cfg = OmegaConf.load(run_dir / "config.yaml")
    cfg.trials, cfg.exp.rollouts = 2, 3
    runner = TrialRunner(cfg, tmp_path, checkpoint=False)
    seen = []
    runner.observers.append(lambda r, rows, results: seen.append(
        (r.iteration, sorted({t.index for t, kind, _ in rows if kind == "learn"}), len(results) == len(rows))))
    try:
        runner.run()
    finally:
        runner.close()
    assert [s[0] for s in seen] == list(range(runner.iteration)) and runner.iteration > 0
    assert seen[0][1] == [0, 1] and all(s[2] for s in seen)


@needs_extra
def test_binding_pair_is_the_smallest_clearance(run_dir):
    import torch

    from stess_torch.sim import KinematicSim
    from stess_torch.sim.scene import Scene
    from stess_torch.viewer import binding_pair

    scene = Scene.from_json(run_dir / "scene.json")
    robot = scene.load_robot()
    q = torch.as_tensor(np.load(run_dir / "trial_00" / "rollouts.npz")["q"][0, -1], dtype=torch.float64)
    pair = binding_pair(robot, scene, robot.kinematics(q.unsqueeze(0)).sphere_centers()[0])
    sim = KinematicSim(robot, scene)
    sim.reset(q.unsqueeze(0))
    assert pair["clearance"] == pytest.approx(float(sim.min_clearance()[0]), abs=1e-9)
    # The drawn segment joins the sphere's surface to the obstacle's surface: its length is the clearance.
    assert np.linalg.norm(pair["p_obstacle"] - pair["p_sphere"]) == pytest.approx(abs(pair["clearance"]), abs=1e-6)


@needs_extra
def test_demo_loop_follows_a_moved_target_and_stays_clear_of_a_moved_plate():
    """The loop behind examples/01_safe_hierarchy.py --view, driven the way its gizmos drive it."""

    from stess_torch.geometry import Box, axis_rotation
    from stess_torch.hierarchy.task_hierarchy import TaskHierarchy
    from stess_torch.robot import Robot
    from stess_torch.sim import KinematicSim, Scene
    from stess_torch.tasks import (
        FirstOrder,
        JointLimitDynamics,
        JointPositions,
        PointPosition,
        SphereClearance,
        Task,
    )
    from stess_torch.viewer import DemoLoop

    robot = Robot.load("yumi_right")
    plate = Box([0.413, -0.256, 0.231], [0.07, 0.07, 0.004], axis_rotation("z", 50.0) @ axis_rotation("x", 23.0))
    scene = Scene(robot.name, obstacles={"plate": plate}, target=[0.46, -0.20, 0.12])
    h = TaskHierarchy(robot, [
        Task("joint_limits", JointPositions.for_robot(robot, margin=0.05), JointLimitDynamics(5.0, robot.qd_max)),
        Task("avoid_plate", SphereClearance.for_robot(robot, scene.obstacles, margin=0.01), FirstOrder(5.0)),
        Task("reach", PointPosition([0.46, -0.20, 0.12]), FirstOrder(2.0))])
    loop = DemoLoop(robot, scene, h, h.task("reach").definition.target, plate, KinematicSim(robot, scene, dt=0.02))
    for _ in range(200):
        out = loop.step()
    assert out["distance"] < 0.01
    loop.set_obstacle([0.413, -0.256, 0.17])         # the plate down onto the hand under it
    for _ in range(100):
        out = loop.step()
    assert float(plate.center[2]) == pytest.approx(0.17, abs=1e-9)   # it got there, at 0.1 m/s
    loop.set_target([0.40, -0.12, 0.30])            # then up beside the plate
    first = loop.step()
    for _ in range(150):
        out = loop.step()
    assert out["distance"] < 0.2 * first["distance"]
    # Measured 5.9 mm while the plate came down (the task takes it as static each step, margin 10 mm): clear.
    assert loop.lowest > 0.0, f"the arm entered the plate: {loop.lowest * 1e3:.1f} mm"


@needs_extra
def test_run_view_plays_and_follows_the_sliders(run_dir):
    """Play advances the step; the panel follows the roll-out and step sliders (no browser needed)."""
    from stess_torch.cli.view import build_view

    server, view = build_view(run_dir, 0, port=_free_port(), rollout=0, step=0, per_tab=False)
    tab = view.open(server)
    try:
        assert "roll-out 0**" in tab.info.content and "step 0 " in tab.info.content
        tab.rollout.value = 5
        deadline = time.time() + 60
        while "roll-out 5**" not in tab.info.content and time.time() < deadline:
            time.sleep(0.1)
        assert "roll-out 5**" in tab.info.content
        assert tab.play.label == "play"
        tab.toggle()
        assert tab.play.label == "pause"   # the button says what a click does next
        time.sleep(1.0)
        tab.toggle()
        # The last frame may still be drawing (the loop thread, or viser's callback thread): let it land.
        deadline = time.time() + 60
        while f"step {int(tab.step.value)} " not in tab.info.content and time.time() < deadline:
            time.sleep(0.1)
        # 1 s at 1x real time is ~100 steps of 10 ms; the loop draws at most 25 frames/s whatever the speed.
        assert 20 < int(tab.step.value) < 200, tab.step.value
        assert f"step {int(tab.step.value)} " in tab.info.content, tab.info.content
        assert "avoid_plate" in tab.info.content and "binding pair" in tab.info.content
        # The plots: one point per learning roll-out, and the clearance along the roll-out's 200 steps.
        assert len(tab.return_plot.data[0]) == 16
        assert all(len(d) == 200 for d in tab.clearance_plot.data)
    finally:
        view.close()
        server.stop()


def _listen_addresses(port: int) -> set[str]:
    """IPv4/IPv6 addresses a TCP socket listens on at ``port`` (Linux /proc/net/tcp*)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            pytest.skip(f"{table} is absent: cannot see which address the server bound")
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:   # 0A: LISTEN
                raw = bytes.fromhex(addr)
                found.add(socket.inet_ntop(socket.AF_INET if len(raw) == 4 else socket.AF_INET6,
                                           b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))))
    return found


def _serve(run_dir: Path, port: int, *extra: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "view.py"), str(run_dir), "--port", str(port),
                             *extra],
                            env=ENV, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 600
    while time.time() < deadline:
        line = proc.stdout.readline()
        if line.startswith("viewer: http"):
            return proc
        if proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"stess-view did not come up: {proc.stdout.read()}")


@needs_extra
def test_server_binds_localhost_and_serves_no_run_files(run_dir):
    port = _free_port()
    proc = _serve(run_dir, port)
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=60) as r:
            assert r.status == 200 and b"<html" in r.read(2000).lower()
        for path in ("/summary.json", "/scene.json", "/trial_00/policy.pt",
                     "/../../../etc/passwd", "/%2e%2e/etc/passwd"):
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=60)
            assert e.value.code == 404, path
        # Bound to the loopback interface only: the kernel's table of listening sockets says where.
        assert _listen_addresses(port) == {"127.0.0.1"}
    finally:
        proc.kill()
        proc.wait()


def _screenshot(driver, path: Path, tries: int = 5) -> None:
    """A screenshot, asked again when chromedriver's fixed wait for the renderer runs out (a busy CPU
    draws the software-WebGL frame slowly); the page itself is not reloaded."""
    from selenium.common.exceptions import TimeoutException
    for attempt in range(tries):
        try:
            driver.save_screenshot(str(path))
            return
        except TimeoutException:
            if attempt == tries - 1:
                raise
            time.sleep(2)


def _chrome():
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1280,800",
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader"):   # WebGL without a GPU
        opts.add_argument(arg)
    opts.binary_location = CHROMIUM
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(300)   # software WebGL on a loaded machine: seconds per frame are possible
    driver.set_script_timeout(300)
    return driver


def _open(driver, port: int, text: str) -> str:
    """Load the page and wait until its panel shows ``text`` (it arrives over the websocket); returns the body."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get(f"http://localhost:{port}/")
    WebDriverWait(driver, 120).until(lambda d: d.find_elements(By.TAG_NAME, "canvas"))
    WebDriverWait(driver, 120).until(lambda d: text in d.find_element(By.TAG_NAME, "body").text)
    return driver.find_element(By.TAG_NAME, "body").text


def _scene(path: Path) -> np.ndarray:
    """The 3-D scene's part of a 1280-wide screenshot: below the WebGL notice, left of the control panel."""
    from PIL import Image
    return np.asarray(Image.open(path).convert("RGB"), dtype=np.float64)[150:, :900]


def _has_colour(img: np.ndarray, rgb, tol: float = 12.0) -> int:
    """How many pixels of img (H,W,3) are within ``tol`` of colour rgb."""
    return int((np.abs(img - np.asarray(rgb, dtype=np.float64)).max(axis=-1) <= tol).sum())


@needs_extra
@needs_browser
def test_page_draws_the_run_and_tabs_play_independently(run_dir, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    port = _free_port()
    proc = _serve(run_dir, port)
    driver = _chrome()
    try:
        body = _open(driver, port, "binding pair")
        time.sleep(3)   # let the frame render
        shot = tmp_path / "viewer.png"
        _screenshot(driver, shot)
        plots = driver.find_elements(By.CSS_SELECTOR, ".uplot")
        logs = driver.get_log("browser")
        # Tab B, opened beside tab A, plays; tab A has its own playback: still paused at step 0.
        first = driver.current_window_handle
        driver.switch_to.new_window("tab")
        _open(driver, port, "binding pair")
        driver.find_element(By.XPATH, "//button[normalize-space()='play']").click()
        WebDriverWait(driver, 120).until(lambda d: d.find_elements(By.XPATH, "//button[normalize-space()='pause']"))
        driver.switch_to.window(first)
        body_a = driver.find_element(By.TAG_NAME, "body").text
        paused_a = driver.find_elements(By.XPATH, "//button[normalize-space()='play']")
        logs += driver.get_log("browser")
    finally:
        driver.quit()
        proc.kill()
        proc.wait()
    severe = [e for e in logs if e["level"] == "SEVERE"]
    assert not severe, severe
    assert "reach2d_plane" in body and "slack per level" in body and "avoid_plate" in body, body
    assert "return per learning roll-out" in body and "clearance (mm)" in body, body
    assert len(plots) == 3   # returns per roll-out, clearance and slacks along the roll-out
    assert paused_a and "step 0 " in body_a, body_a
    img = _scene(shot).mean(axis=-1)
    assert img.var() > MIN_VARIANCE, f"canvas looks blank: pixel variance {img.var():.0f} (screenshot {shot})"


@pytest.fixture(scope="module")
def reach2_dir(tmp_path_factory) -> Path:
    return _trained(tmp_path_factory, "viewer2", "trials=2", "exp.rollouts=4")


@needs_extra
def test_trial_selector_switches_the_drawn_traces(reach2_dir):
    from stess_torch.cli.view import build_view

    server, view = build_view(reach2_dir, 0, port=_free_port(), per_tab=False)
    tab = view.open(server)
    try:
        ee = {t: np.load(reach2_dir / f"trial_{t:02d}" / "rollouts.npz")["ee"] for t in (0, 1)}
        assert not np.allclose(ee[0], ee[1])
        assert np.allclose(tab.traces.points[:, 0], ee[0][:, :-1].reshape(-1, 3))
        assert "trial 0," in tab.info.content
        tab.trial.value = "1"
        deadline = time.time() + 60
        while "trial 1," not in tab.info.content and time.time() < deadline:
            time.sleep(0.1)
        assert np.allclose(tab.traces.points[:, 0], ee[1][:, :-1].reshape(-1, 3))
        assert "trial 1," in tab.info.content
        # Every trial's return curve, a point per roll-out; the shown roll-out marked on trial 1's.
        x, r0, r1, _evals, _collided, shown = tab.return_plot.data
        assert len(x) == 4 and np.isfinite(r0).sum() == 4 and np.isfinite(r1).sum() == 4
        assert np.isfinite(shown).sum() == 1 and shown[np.isfinite(shown)][0] in r1
    finally:
        view.close()
        server.stop()


@pytest.fixture(scope="module")
def grasp_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("grasp") / "run"
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "train.py"), "exp=grasp_box", "trials=1",
                           "exp.rollouts=2", "exp.n_initial=2", "workers=1", "progress=false",
                           f"hydra.run.dir={out}"], env=ENV, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    return out


@needs_extra
@needs_browser
def test_grasp_page_shows_kernels_envelope_and_returns_that_differ(grasp_dir, tmp_path):
    import torch

    from stess_torch.viewer.colors import kernel_colours

    state = torch.load(grasp_dir / "trial_00" / "policy.pt", weights_only=True)["policy"]
    w = np.linalg.norm(state["weights"].numpy().reshape(len(state["centers"]), -1), axis=1)
    kernel_rgb = kernel_colours(w)
    from stess_torch.cli.view import build_view

    port = _free_port()
    server, view = build_view(grasp_dir, 0, port=port)   # served from this process: its tabs can be reached
    driver = _chrome()
    try:
        body = _open(driver, port, "binding pair")
        time.sleep(3)
        shots = [tmp_path / "grasp.png", tmp_path / "grasp_no_envelope.png"]
        _screenshot(driver, shots[0])
        (tab,) = view.tabs.values()
        tab.toggles["envelope"].value = False   # as its checkbox does
        time.sleep(3)
        _screenshot(driver, shots[1])
    finally:
        driver.quit()
        view.close()
        server.stop()
    img, bare = (_scene(p) for p in shots)
    # Kernels (points, unlit: their exact colours).
    assert sum(_has_colour(img, c) for c in {tuple(c) for c in kernel_rgb}) > 30, shots[0]
    # The envelope: hiding it changes the picture, and takes away cyan (the outer cylinder and its ring) and
    # magenta (the principal axis). Thin lines come antialiased: counted by hue.
    def hues(x):
        r, g, b = x[..., 0], x[..., 1], x[..., 2]
        return ((r < 110) & (g > 140) & (np.abs(g - b) < 45)).sum(), ((r > 170) & (g < 110) & (b > 100)).sum()
    (c1, m1), (c0, m0) = hues(img), hues(bare)
    changed = int((np.abs(img - bare).max(axis=-1) > 30).sum())
    assert changed > 300 and c1 - c0 > 30 and m1 - m0 > 10, (changed, c1, c0, m1, m0, shots)
    # Eq. 9's returns (~1e-17) on the scale that tells them apart, printed with their digits.
    assert "log10 return" in body and "return 0.000" not in body, body


@needs_extra
@needs_browser
def test_live_page_says_finished_and_stays_up(tmp_path):
    port = _free_port()
    proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "train.py"), "exp=reach2d_plane",
                             "sim=kinematic", "workers=1", "progress=false", "trials=1", "exp.rollouts=4",
                             "view=true", f"view_port={port}", f"hydra.run.dir={tmp_path / 'live'}"],
                            env=ENV, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    driver = None
    try:
        deadline, seen = time.time() + 600, ""
        while time.time() < deadline and "training finished" not in seen:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, seen
            seen += line
        assert "training finished" in seen, seen
        assert proc.poll() is None   # view_keep (default true): the server stays up
        driver = _chrome()
        body = _open(driver, port, "finished")
    finally:
        if driver is not None:
            driver.quit()
        proc.kill()
        proc.wait()
    assert "finished" in body and "roll-out" in body, body


@needs_extra
@needs_browser
def test_export_writes_a_video_that_moves_and_starts_as_the_page(run_dir, tmp_path):
    import imageio.v2 as imageio
    from PIL import Image

    from stess_torch.viewer.export import frame_steps

    out = tmp_path / "rollout.gif"
    done = _view(str(run_dir), "--rollout", "3", "--export", str(out), "--fps", "3", "--port", str(_free_port()))
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert out.is_file() and out.with_suffix(".viser").stat().st_size > 1000
    frames = [np.asarray(f)[..., :3].astype(np.float64) for f in imageio.mimread(out)]
    assert len(frames) == len(frame_steps(200, 0.01, 3.0)) == 8   # 2 s at 3 frames/s, and the last step
    assert np.abs(frames[-1] - frames[0]).mean() > 0.5   # the arm moves
    # The page at the same roll-out and step, from the same first camera: the same objects in view.
    port = _free_port()
    proc = _serve(run_dir, port, "--rollout", "3")
    driver = _chrome()
    try:
        _open(driver, port, "binding pair")
        time.sleep(3)
        shot = tmp_path / "page.png"
        _screenshot(driver, shot)
    finally:
        driver.quit()
        proc.kill()
        proc.wait()
    page = np.asarray(Image.open(shot).convert("L"), dtype=np.float64)
    first = np.asarray(Image.fromarray(frames[0].astype(np.uint8)).convert("L").resize(page.shape[::-1]),
                       dtype=np.float64)
    a, b = page[150:, :900], first[150:, :900]   # the scene left of the panel, below the notice
    small = [np.asarray(Image.fromarray(x.astype(np.uint8)).resize((90, 60)), dtype=np.float64) for x in (a, b)]
    corr = np.corrcoef(small[0].ravel(), small[1].ravel())[0, 1]
    assert corr > 0.8, f"first frame and page differ: correlation {corr:.2f} ({shot}, {out})"


@needs_extra
def test_train_with_view_streams_and_writes_the_same_run(run_dir, tmp_path):
    port = _free_port()
    done = _train(tmp_path / "live", "trials=1", "exp.rollouts=16", "view=true", f"view_port={port}", "view_keep=false")
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"viewer: http://localhost:{port}" in done.stdout
    a = np.load(run_dir / "trial_00" / "rollouts.npz")
    b = np.load(tmp_path / "live" / "trial_00" / "rollouts.npz")
    assert np.array_equal(a["q"], b["q"]) and np.array_equal(a["R"], b["R"])   # watching changes nothing


def test_view_with_several_worker_processes_is_one_error_line(tmp_path):
    done = _train(tmp_path / "w2", "trials=2", "workers=2", "view=true")
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert done.returncode == 2 and len(errors) == 1 and "workers=2" in errors[0], done.stderr[-2000:]
