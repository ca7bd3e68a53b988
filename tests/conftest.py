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
    """SphereClearance's C++ rows (robot/kinematics/_clearance.cpp; they need no headers but pybind11's)."""
    from stess_torch.tasks.clearance import _clearance_extension

    _require_extension(_clearance_extension, "the compiled clearance rows")


def require_compiled_chain() -> None:
    """The C++ chain (stess_torch/robot/kinematics/_chain.cpp, kinematics mode "compiled"; pybind11's headers only)."""
    from stess_torch.robot.kinematics.compiled_chain import load_extension

    _require_extension(load_extension, "the compiled chain")


def assert_plate_reach_matches_torch(ref_robot, fast_robot, plate) -> None:
    """60 closed-loop steps of benchmarks/bench.py's Exp 2 stack (joint limits, 8 clearance rows from ``plate``,
    the reach; DAQP) past the plate, whose clearance rows bind: at B = 5, 1 and an unbatched q, the step of
    ``fast_robot`` (its C++ rows) within 1e-9 of ``ref_robot``'s torch step."""
    import numpy as np

    from stess_torch.hierarchy.task_hierarchy import TaskHierarchy
    from stess_torch.tasks import FirstOrder, PointPosition, Task, safety_tasks

    def stack(robot):
        return TaskHierarchy(robot, [*safety_tasks(robot, {"plate": plate}, clearance_rows=8,
                                                   clearance_name="avoid_plate"),
                                     Task("reach", PointPosition([0.46, -0.20, 0.12]), FirstOrder(2.0))],
                             solver="daqp")

    ref_h, fast_h = stack(ref_robot), stack(fast_robot)
    gen = torch.Generator().manual_seed(0)
    q = ref_robot.q_home + 0.02 * torch.randn(5, ref_robot.n_dof, generator=gen, dtype=torch.float64)
    q[0] = ref_robot.q_home
    lowest = np.inf
    for _ in range(60):
        for qq in (q, q[:1], q[0]):
            ref, fast = ref_h.step(qq), fast_h.step(qq)
            assert fast.qdot.shape == ref.qdot.shape
            np.testing.assert_allclose(fast.qdot.numpy(), ref.qdot.numpy(), atol=1e-9, rtol=0)
        lowest = min(lowest, float(ref.rows["avoid_plate"].e.min()))
        q = q + 0.01 * ref_h.step(q).qdot
    assert lowest < 0.02   # the plate's rows came near their 0.01 margin
