"""The one config loader: ``stess_torch/conf/config.yaml`` and its groups composed by Hydra, without a Hydra app.

``compose_config`` gives the whole run config (what ``stess-train OVERRIDES``
runs); ``load_exp`` the ``exp`` group alone (what the gym environments read).
Both compose through Hydra itself, so an exp file's defaults list (parents,
``@package _global_`` files, ``override /group`` entries) means what it means
to ``stess-train``. An environment may be built inside another Hydra app
(``stess-train-rl``): Hydra's global state is set aside while composing and put
back after.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from importlib.resources import files

from omegaconf import DictConfig, OmegaConf

from ..errors import ConfigError, InputError

__all__ = ["CONF_MODULE", "compose_config", "load_exp", "exp_names"]

CONF_MODULE = "stess_torch.conf"   # package data: found from a wheel as from a checkout


@contextmanager
def _own_global_hydra() -> Iterator[None]:
    """Hydra keeps one global instance; a running Hydra app's is cleared for our compose and restored."""
    from hydra.core.global_hydra import GlobalHydra

    outer = GlobalHydra.instance().hydra
    GlobalHydra.instance().clear()
    try:
        yield
    finally:
        # initialize_config_module put back a copy of the cleared instance: hand the app its own again.
        GlobalHydra.instance().hydra = outer


def compose_config(overrides: Sequence[str] = ()) -> DictConfig:
    """What ``stess-train OVERRIDES`` would run, e.g. ``compose_config(["exp=reach2d_plane", "trials=2"])``."""
    from hydra import compose, initialize_config_module

    with _own_global_hydra(), initialize_config_module(CONF_MODULE, version_base="1.3"):
        return compose("config", overrides=list(overrides))


def exp_names() -> list[str]:
    """The experiments ``exp=NAME`` can name (``conf/exp/*.yaml``), read through importlib.resources."""
    return sorted(p.name[:-5] for p in (files(CONF_MODULE) / "exp").iterdir() if p.name.endswith(".yaml"))


def load_exp(name: str, overrides: Mapping | None = None) -> DictConfig:
    """The composed ``exp`` config of ``exp=<name>``, with ``overrides`` merged on top.

    A config of its own (no struct flag, no parent): a caller may add keys, as ``overrides`` may.
    """
    if name not in exp_names():
        raise InputError(f"unknown exp {name!r}; available: {exp_names()}")
    exp = OmegaConf.create(OmegaConf.to_container(compose_config([f"exp={name}"]).exp))
    if overrides:
        exp = OmegaConf.merge(exp, OmegaConf.create(dict(overrides)))
    if not isinstance(exp, DictConfig):
        raise ConfigError(f"exp={name}: conf/exp/{name}.yaml composes to a {type(exp).__name__}, not a mapping")
    return exp
