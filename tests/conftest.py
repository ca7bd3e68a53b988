"""Test-session settings."""

import torch

# The suite runs many small tensor ops; on a shared 2-core machine extra intra-op
# threads only spin and wait (a control step got ~20x slower under load).
torch.set_num_threads(1)


def require_compiled_cascade() -> None:
    """Skip (a test, or a whole module when called at its top) when the C++ cascade (backends/_cascade.cpp) is not built and cannot be: no pybind11
    here. Where pybind11 is installed (the test extra, so in CI) ``pip install`` compiles it, and a
    missing extension is a failed build (setup.py's Extension is optional): then fail, do not skip."""
    import importlib.util

    import pytest

    from stess_torch.errors import InputError
    from stess_torch.hierarchy.backends.compiled_cascade import load_extension

    try:
        load_extension()
    except InputError as e:
        if importlib.util.find_spec("pybind11") is not None:
            pytest.fail(f"pybind11 is installed but the compiled cascade is not built: {e}")
        pytest.skip(str(e), allow_module_level=True)


def require_compiled_clearance() -> None:
    """As ``require_compiled_cascade``, for SphereClearance's C++ rows (tasks/_clearance.cpp): skip where
    pybind11 is not installed, fail where it is (``pip install`` then builds it; it needs no other headers)."""
    import importlib.util

    import pytest

    from stess_torch.errors import InputError
    from stess_torch.tasks.definitions import _clearance_extension

    try:
        _clearance_extension()
    except InputError as e:
        if importlib.util.find_spec("pybind11") is not None:
            pytest.fail(f"pybind11 is installed but the compiled clearance rows are not built: {e}")
        pytest.skip(str(e), allow_module_level=True)
