"""The C++ extensions (setup.py builds them where it can): the module, or an InputError saying how to build it,
and what "the fastest available" resolves to.

The fast paths are the defaults: ``solver.compiled``, ``robot.kinematics`` and ``robot.compiled_rows`` ask
``available`` here when left at "auto" / "fastest", and get the torch (Python) path where an extension cannot
be imported, said once per process in one logging warning naming every missing extension and how to build
it. An explicit request (``compiled=True``, ``kinematics="compiled"``) goes through ``load_extension``: an
``InputError`` where the extension is missing, never a silent fallback.
"""

from __future__ import annotations

import importlib
import logging
import sys
from types import ModuleType

from .errors import InputError

__all__ = ["load_extension", "available", "resolve_switch", "FAST_EXTENSIONS", "PYBIND11_HINT", "BUILD_HINT"]

log = logging.getLogger(__name__)

# for the extensions that need no headers but pybind11's (robot/kinematics/_chain.cpp, _clearance.cpp)
PYBIND11_HINT = ("build it with `pip install -e .` (pybind11 is a build requirement) or, in a checkout with "
                 "pybind11 installed, `python setup.py build_ext --inplace`")
# all of them: the cascade's also needs cmeel-eigen and proxsuite's headers (its build requirements)
BUILD_HINT = ("build them with `pip install -e .` (its build requirements bring pybind11, cmeel-eigen and proxsuite's "
              "headers) or, in a checkout with those installed, `python setup.py build_ext --inplace`")

#: Every extension a default fast path uses, and what it runs.
FAST_EXTENSIONS = {
    "stess_torch.hierarchy.backends._cascade": "the cascade's level loop (solver.compiled)",
    "stess_torch.robot.kinematics._chain": "the small-batch FK chain (robot.kinematics)",
    "stess_torch.robot.kinematics._clearance": "the task rows (robot.compiled_rows)",
}

_warned = False   # the one line of a process that lacks some of them has been logged


def load_extension(module: str, who: str, hint: str = PYBIND11_HINT) -> ModuleType:
    """``module`` (a dotted name), imported once; ``InputError`` "``who`` needs the C++ extension ..., which is
    not built (why); ``hint``" where it cannot be imported."""
    ext = sys.modules.get(module)   # a dict look-up where a step asks; a test hides the module there (None)
    if ext is not None:
        return ext
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise InputError(f"{who} needs the C++ extension {module}, which is not built ({e}); {hint}") from None


def _importable(module: str) -> str | None:
    """None where ``module`` imports, else why not."""
    if sys.modules.get(module) is not None:
        return None
    try:
        importlib.import_module(module)
    except ImportError as e:
        return str(e)
    return None


def available(module: str) -> bool:
    """Whether ``module`` (one of ``FAST_EXTENSIONS``) can be imported. The first time one cannot, one warning
    names every missing one, what falls back to the torch path, and how to build them."""
    global _warned
    if _importable(module) is None:
        return True
    if not _warned:
        _warned = True
        missing = {m: why for m in FAST_EXTENSIONS if (why := _importable(m)) is not None}
        log.warning("stess_torch: C++ extension%s not built: %s; the torch path runs instead (slower, same answers "
                    "to ~1e-12); %s", "s" if len(missing) > 1 else "",
                    "; ".join(f"{m} for {FAST_EXTENSIONS[m]} ({why})" for m, why in missing.items()), BUILD_HINT)
    return False


def resolve_switch(value: object, module: str, who: str, hint: str = PYBIND11_HINT) -> bool:
    """A fast-path switch: True (``module`` is loaded: an ``InputError`` saying how to build it where it is
    missing), False, or "auto" (whether ``module`` is ``available``). Anything else is an ``InputError``
    naming ``who``."""
    if value is True:
        load_extension(module, f"{who}=True", hint)
        return True
    if value is False:
        return False
    if value == "auto":
        return available(module)
    raise InputError(f"{who} must be true, false or 'auto' (the fastest available), got {value!r}")
