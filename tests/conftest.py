"""Test-session settings."""

import torch

# The suite runs many small tensor ops; on a shared 2-core machine extra intra-op
# threads only spin and wait (a control step got ~20x slower under load).
torch.set_num_threads(1)


def _require_extension(load, what: str) -> None:
    """Skip (a test, or a whole module when called at its top) when a C++ extension is not built and cannot
    be: no pybind11 here. Where pybind11 is installed (the test extra, so in CI) ``pip install`` compiles it,
    and a missing extension is a failed build (setup.py's Extensions are optional): then fail, do not skip."""
    import importlib.util

    import pytest

    from stess_torch.errors import InputError

    try:
        load()
    except InputError as e:
        if importlib.util.find_spec("pybind11") is not None:
            pytest.fail(f"pybind11 is installed, yet {what} did not get built: {e}")
        pytest.skip(str(e), allow_module_level=True)


def require_compiled_cascade() -> None:
    """The C++ cascade (backends/_cascade.cpp), as ``_require_extension`` says."""
    from stess_torch.hierarchy.backends.compiled_cascade import load_extension

    _require_extension(load_extension, "the compiled cascade")


def require_compiled_clearance() -> None:
    """SphereClearance's C++ rows (tasks/_clearance.cpp; they need no headers but pybind11's)."""
    from stess_torch.tasks.definitions import _clearance_extension

    _require_extension(_clearance_extension, "the compiled clearance rows")


def require_compiled_chain() -> None:
    """The C++ chain (stess_torch/_chain.cpp, kinematics mode "compiled"; pybind11's headers only)."""
    from stess_torch.compiled_chain import load_extension

    _require_extension(load_extension, "the compiled chain")
