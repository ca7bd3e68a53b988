"""Load an experiment config (``conf/exp/NAME.yaml``) without Hydra's global state.

The exp files extend each other through a Hydra defaults list (``- parent``,
``- _self_``); an environment may be built inside a Hydra app or a plain
script, so this resolves that list itself: parents first, then the file.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ..errors import InputError

CONF_EXP = Path(__file__).resolve().parents[2] / "conf" / "exp"


def load_exp(name: str, overrides: dict | None = None) -> DictConfig:
    """The composed ``exp`` config of ``conf/exp/<name>.yaml``, with ``overrides`` merged on top."""
    path = CONF_EXP / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in CONF_EXP.glob("*.yaml"))
        raise InputError(f"unknown exp {name!r}; available: {known}")
    raw = OmegaConf.load(path)
    defaults = list(raw.pop("defaults", []) or [])
    cfg = OmegaConf.create({})
    for entry in defaults:
        if entry == "_self_":
            cfg = OmegaConf.merge(cfg, raw)
        elif isinstance(entry, str):
            cfg = OmegaConf.merge(cfg, load_exp(entry))
        else:
            raise InputError(f"{path}: unsupported defaults entry {entry!r}")
    if "_self_" not in defaults:
        cfg = OmegaConf.merge(cfg, raw)
    if overrides:
        cfg = OmegaConf.merge(cfg, OmegaConf.create(dict(overrides)))
    return cfg
