"""``stess_torch.conf`` for a source checkout on ``sys.path``: that checkout's own top-level ``conf/``.

The configs live once, at the top of the repository. An install (a wheel, ``pip install .``,
``pip install -e .``) maps that folder onto ``stess_torch.conf`` (setup.py's ``package_dir``). A
checkout that is only on ``sys.path`` (``PYTHONPATH=checkout``, pytest's ``pythonpath``, a second
worktree) has no such mapping and would read the configs of whichever copy is installed, or none:
this maps its own, so code and configs always come from the same tree.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path


def map_checkout_conf() -> None:
    """Register ``<checkout>/conf`` as ``stess_torch.conf`` when this package runs from a checkout."""
    if "stess_torch.conf" in sys.modules:
        return
    package = Path(__file__).resolve().parent
    if (package / "conf").is_dir():   # an installed copy carries the configs inside the package
        return
    root = package.parent
    conf = root / "conf"
    if not ((root / "setup.py").is_file() and (conf / "__init__.py").is_file() and (conf / "config.yaml").is_file()):
        return   # not a checkout (an editable install's finder, if any, maps the configs)
    spec = importlib.util.spec_from_file_location("stess_torch.conf", conf / "__init__.py",
                                                  submodule_search_locations=[str(conf)])
    if spec is None or spec.loader is None:
        return
    module = importlib.util.module_from_spec(spec)
    sys.modules["stess_torch.conf"] = module
    spec.loader.exec_module(module)
    parent = sys.modules.get(__package__ or "stess_torch")
    if parent is not None:   # as an import would: stess_torch.conf reachable as an attribute
        parent.conf = module  # type: ignore[attr-defined]


map_checkout_conf()
