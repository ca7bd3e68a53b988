"""The optional C++ extensions (setup.py builds them where it can): the module, or an InputError saying how to build it.

Each opt-in that needs one (``solver.compiled``, ``robot.kinematics=compiled``,
``robot.compiled_rows``) asks here; there is no silent fallback to the Python path.
"""

from __future__ import annotations

import importlib
import sys
from types import ModuleType

from .errors import InputError

__all__ = ["load_extension", "PYBIND11_HINT"]

# for the extensions that need no headers but pybind11's (robot/kinematics/_chain.cpp, _clearance.cpp)
PYBIND11_HINT = ("build it with `pip install -e .` (pybind11 is a build requirement) or, in a checkout with "
                 "pybind11 installed, `python setup.py build_ext --inplace`")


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
