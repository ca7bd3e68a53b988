"""The repository's top level: conf/ is the one copy of the Hydra configs, read as stess_torch.conf."""

import os
import subprocess
import sys
from pathlib import Path

from hydra import compose, initialize_config_module

ROOT = Path(__file__).resolve().parents[1]
GROUPS = ("exp", "robot", "policy", "learner", "sim", "solver")


def tracked_files() -> list[str]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=False)
    if out.returncode:   # not a git checkout (an sdist): every file below the root
        return [p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*") if p.is_file() and ".venv" not in p.parts]
    return out.stdout.split()


def test_conf_at_the_top_level_is_the_only_copy_of_the_configs():
    conf = ROOT / "conf"
    assert (conf / "config.yaml").is_file() and all((conf / g).is_dir() for g in GROUPS)
    assert not (ROOT / "stess_torch" / "conf").exists(), "a second copy of the configs inside the package"
    ours = {p.relative_to(conf).as_posix() for p in conf.rglob("*.yaml")}
    elsewhere = []
    for rel in tracked_files():
        if not rel.endswith(".yaml") or rel.startswith("conf/"):
            continue
        tail = rel.split("/")
        # a file laid out like one of ours (config.yaml, exp/NAME.yaml, ...) anywhere else is a copy
        if any("/".join(tail[i:]) in ours for i in range(len(tail))):
            elsewhere.append(rel)
    assert not elsewhere, f"config files outside conf/: {elsewhere}"


def test_the_checkout_reads_its_own_conf():
    # In this process (pytest puts the checkout first on sys.path), and in a bare interpreter that has
    # only PYTHONPATH=checkout: both resolve stess_torch.conf to this checkout's conf/.
    import stess_torch.conf
    assert Path(stess_torch.conf.__file__).resolve() == (ROOT / "conf" / "__init__.py").resolve()
    # -S: no .pth file runs, so no editable install's finder can answer; this environment's own path
    # entries (site-packages, proxsuite's cmeel prefix) come as plain PYTHONPATH entries after the checkout.
    paths = [p for p in sys.path if p and Path(p).is_dir() and Path(p).resolve() != ROOT.resolve()]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"PYTHONPATH": os.pathsep.join([str(ROOT),
                                                                                                         *paths])}
    code = ("import sys; from importlib.resources import files; import stess_torch.conf as c; "
            "print(c.__file__); print((files('stess_torch.conf') / 'exp' / 'reach3d_avoid.yaml').is_file()); "
            "print(not any('editable' in type(f).__name__.lower() or 'editable' in str(f) for f in sys.meta_path))")
    out = subprocess.run([sys.executable, "-S", "-c", code], env=env, cwd="/", capture_output=True, text=True,
                         timeout=600, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    where, found, no_finder = out.stdout.split()[-3:]
    assert no_finder == "True", "an editable install's finder was active: the test proves nothing"
    assert Path(where).resolve() == (ROOT / "conf" / "__init__.py").resolve() and found == "True", out.stdout


def test_runs_go_to_outputs_by_default():
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        cfg = compose("config", overrides=["exp=reach3d_avoid"], return_hydra_config=True)
    assert str(cfg.hydra.run.dir).startswith("outputs/reach3d_avoid/"), cfg.hydra.run.dir
    assert "outputs/" in (ROOT / ".gitignore").read_text().split()


def test_modules_stay_short_and_scale_md_current():
    # One concept a module: a module past 400 lines holds two. docs/scale.md is the current page; its
    # history belongs in CHANGELOG.md.
    long = {p.relative_to(ROOT).as_posix(): n for p in (ROOT / "stess_torch").rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 400}
    assert not long, f"modules over 400 lines: {long}"
    n = len((ROOT / "docs" / "scale.md").read_text().splitlines())
    assert n <= 300, f"docs/scale.md has {n} lines (at most 300: its history goes to CHANGELOG.md)"
