"""The public API: a flat namespace, one root exception, typed."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from pathlib import Path

import stess_torch as st

OPTIONAL = {"stess_torch.viewer"}   # packages of optional extras (viser)


def test_every_exported_name_resolves_and_nothing_is_exported_twice():
    assert len(st.__all__) == len(set(st.__all__))
    missing = [n for n in st.__all__ if not hasattr(st, n)]
    assert not missing, missing


def test_every_exception_the_project_defines_derives_from_stess_error():
    classes = {}
    for mod in pkgutil.walk_packages(st.__path__, prefix="stess_torch."):
        if mod.name.startswith("stess_torch.cli"):
            continue   # the Hydra entry points: importing them is fine, but they define no exceptions
        try:
            module = importlib.import_module(mod.name)
        except ModuleNotFoundError as e:   # an optional extra (viser for the viewer) is not installed
            if any(mod.name == o or mod.name.startswith(o + ".") for o in OPTIONAL):
                continue
            raise AssertionError(f"{mod.name}: {e}") from e
        for name, obj in inspect.getmembers(module, inspect.isclass):
            if issubclass(obj, BaseException) and obj.__module__.startswith("stess_torch"):
                classes[f"{obj.__module__}.{name}"] = obj
    assert len(classes) >= 8, sorted(classes)   # the test must see them to check them
    rogue = sorted(k for k, c in classes.items() if not issubclass(c, st.StessError))
    assert not rogue, f"exceptions outside the StessError tree: {rogue}"


def test_bad_input_is_a_stess_error_and_a_value_error():
    for bad in (lambda: st.Box([0, 0], [1, 1, 1]), lambda: st.Robot.load("no_such_arm")):
        try:
            bad()
        except st.StessError as e:
            assert isinstance(e, ValueError) or isinstance(e, KeyError), type(e)
        else:
            raise AssertionError("no error raised")


def test_package_is_marked_typed_and_public_signatures_are_annotated():
    assert (Path(st.__file__).parent / "py.typed").is_file()
    unannotated = []
    for name in ("Robot", "TaskHierarchy", "Level", "CascadeSolver", "PoWER", "CEM", "KinematicSim", "Scene"):
        cls = getattr(st, name)
        for meth_name, meth in inspect.getmembers(cls, inspect.isfunction):
            if meth_name.startswith("_") and meth_name not in ("__init__", "__call__"):
                continue
            sig = inspect.signature(meth)
            if meth_name != "__init__" and sig.return_annotation is inspect.Signature.empty:
                unannotated.append(f"{name}.{meth_name} -> ?")
    assert not unannotated, unannotated
