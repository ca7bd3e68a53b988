"""The run config without a Hydra app: ``stess_torch/conf/config.yaml`` and its groups, composed with overrides."""

from __future__ import annotations

from collections.abc import Sequence

from omegaconf import DictConfig

__all__ = ["CONF_MODULE", "compose_config"]

CONF_MODULE = "stess_torch.conf"   # package data: found from a wheel as from a checkout


def compose_config(overrides: Sequence[str] = ()) -> DictConfig:
    """What ``stess-train OVERRIDES`` would run, e.g. ``compose_config(["exp=reach2d_plane", "trials=2"])``."""
    from hydra import compose, initialize_config_module

    with initialize_config_module(CONF_MODULE, version_base="1.3"):
        return compose("config", overrides=list(overrides))
