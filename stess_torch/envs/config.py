"""Load an experiment config (``stess_torch/conf/exp/NAME.yaml``) without Hydra's global state.

The exp files extend each other through a Hydra defaults list (``- parent``,
``- _self_``); an environment may be built inside a Hydra app or a plain
script, so this resolves that list itself: parents first, then the file.
A file headed ``# @package _global_`` (one that also picks the learner, policy
or sim it was measured with) keeps its own keys under ``exp:`` and names its
parent ``- parent@exp``; its ``override /group: ...`` entries and other
top-level keys concern the whole run, not the experiment, and are skipped here.
"""

from __future__ import annotations

from importlib.resources import files

from omegaconf import DictConfig, OmegaConf

from ..errors import InputError

# Read through importlib.resources so that an installed wheel finds the configs it ships.
CONF_EXP = files("stess_torch.conf") / "exp"


def _is_global(text: str) -> bool:
    for line in text.splitlines():
        if not line.startswith("#"):
            return False
        if line.lstrip("# ").startswith("@package _global_"):
            return True
    return False


def load_exp(name: str, overrides: dict | None = None) -> DictConfig:
    """The composed ``exp`` config of ``conf/exp/<name>.yaml``, with ``overrides`` merged on top."""
    path = CONF_EXP / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.name[:-5] for p in CONF_EXP.iterdir() if p.name.endswith(".yaml"))
        raise InputError(f"unknown exp {name!r}; available: {known}")
    text = path.read_text()
    raw = OmegaConf.create(text)
    defaults = list(raw.pop("defaults", []) or [])
    if _is_global(text):
        raw = raw.get("exp", OmegaConf.create({}))
    cfg = OmegaConf.create({})
    for entry in defaults:
        if entry == "_self_":
            cfg = OmegaConf.merge(cfg, raw)
        elif isinstance(entry, str):
            cfg = OmegaConf.merge(cfg, load_exp(entry.removesuffix("@exp")))
        elif OmegaConf.is_dict(entry) and all(str(k).startswith("override /") for k in entry):
            continue   # another group's choice (learner, policy, sim): not part of exp
        else:
            raise InputError(f"{path}: unsupported defaults entry {entry!r}")
    if "_self_" not in defaults:
        cfg = OmegaConf.merge(cfg, raw)
    if overrides:
        cfg = OmegaConf.merge(cfg, OmegaConf.create(dict(overrides)))
    return cfg
