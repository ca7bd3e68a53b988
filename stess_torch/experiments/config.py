"""The run config without a Hydra app: ``conf/config.yaml`` and its groups, composed with overrides."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig

__all__ = ["CONF_DIR", "compose_config"]

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


def compose_config(overrides: Sequence[str] = ()) -> DictConfig:
    """What ``scripts/train.py OVERRIDES`` would run, e.g. ``compose_config(["exp=reach2d_plane", "trials=2"])``."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=list(overrides))
