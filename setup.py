"""The package list, conf/ mapped into the package, and the optional C++ extensions (metadata: pyproject.toml).

The Hydra configs live at the top level of the repository (conf/), and the package reads them as
``stess_torch.conf`` (``pkg://stess_torch.conf``): ``package_dir`` maps the one folder onto that name,
so a wheel, ``pip install .`` and ``pip install -e .`` all carry it and no second copy exists.

The extensions:

* stess_torch/hierarchy/backends/_cascade.cpp, the compiled cascade: needs pybind11, ProxSuite's
  headers (shipped in the proxsuite wheel under site-packages/cmeel.prefix/include) and Eigen's
  (the cmeel-eigen wheel, cmeel.prefix/include/eigen3);
* stess_torch/robot/kinematics/_clearance.cpp, the point, axis and SphereClearance rows on the kinematics'
  frames: needs pybind11 only;
* stess_torch/robot/kinematics/_chain.cpp, the chain's forward kinematics for a batch of arms
  (``Robot.use_kinematics("compiled")``, robot/kinematics/compiled_chain.py): needs pybind11 only.

pyproject's build requirements bring all three into an isolated build. Without them, or when
a compile fails, the package installs without that extension (``optional=True``) and
``ProxsuiteBackend(compiled=True)`` / ``compiled_rows=True`` / ``use_kinematics("compiled")`` say how
to build it.
"""

from __future__ import annotations

import os
import site
import sys
import sysconfig
from pathlib import Path

from setuptools import Extension, find_namespace_packages, setup


def _roots() -> list[Path]:
    """Every directory a wheel's files may lie in: sys.path (an isolated build env's too) and site-packages."""
    seen, out = set(), []
    paths = list(sys.path) + list(getattr(site, "getsitepackages", lambda: [])())
    paths += [sysconfig.get_paths()[k] for k in ("purelib", "platlib")]
    for p in paths:
        try:
            p = Path(p).resolve()
        except (OSError, RuntimeError):
            continue
        if p.is_dir() and p not in seen:
            seen.add(p)
            out.append(p)
    return out


def _pybind11_include() -> str | None:
    try:
        import pybind11
    except ImportError:
        print("stess_torch: pybind11 not found; building without the compiled cascade, "
              "the compiled clearance rows and the compiled chain", file=sys.stderr)
        return None
    return pybind11.get_include()


def _cascade_include_dirs(pybind11_include: str) -> list[str] | None:
    """[pybind11, ProxSuite, Eigen] include directories, or None when a header is missing."""
    proxsuite = eigen = None
    for root in _roots():
        inc = root / "cmeel.prefix" / "include"
        if proxsuite is None and (inc / "proxsuite" / "proxqp" / "dense" / "dense.hpp").is_file():
            proxsuite = inc
        if eigen is None and (inc / "eigen3" / "Eigen" / "Dense").is_file():
            eigen = inc / "eigen3"
    if eigen is None and Path("/usr/include/eigen3/Eigen/Dense").is_file():
        eigen = Path("/usr/include/eigen3")
    if proxsuite is None or eigen is None:
        print(f"stess_torch: headers not found (proxsuite: {proxsuite}, eigen: {eigen}); "
              "building without the compiled cascade", file=sys.stderr)
        return None
    return [pybind11_include, str(proxsuite), str(eigen)]


# -g0: no debug info (a 10x smaller .so)
_FLAGS = ["-O2", "-g0", "-std=c++17", "-fvisibility=hidden"]
ext_modules = []
pybind11_include = _pybind11_include()
cascade_includes = None if pybind11_include is None else _cascade_include_dirs(pybind11_include)
if cascade_includes is not None:
    ext_modules.append(Extension(
        "stess_torch.hierarchy.backends._cascade",
        ["stess_torch/hierarchy/backends/_cascade.cpp"],
        # the one-call step (_step.h) runs the chain's FK and the rows of the two pybind11-only extensions
        depends=["stess_torch/hierarchy/backends/_step.h", "stess_torch/robot/kinematics/_chain.h",
                 "stess_torch/robot/kinematics/_rows.h", "stess_torch/robot/kinematics/_checked_array.h"],
        include_dirs=cascade_includes,
        language="c++",
        # Eigen's own maybe-uninitialized warnings are noise; -pthread: the loop splits large batches over std::threads
        extra_compile_args=_FLAGS + ["-Wno-maybe-uninitialized", "-pthread"],
        extra_link_args=["-pthread"],
        optional=True,   # a failed compile leaves the package without it, never breaks the install
    ))
if pybind11_include is not None:   # no Eigen or ProxSuite: it builds wherever pybind11 is
    ext_modules.append(Extension(
        "stess_torch.robot.kinematics._clearance",
        ["stess_torch/robot/kinematics/_clearance.cpp"],
        # the argument checks both pybind11-only extensions share; the row code the one-call step shares
        depends=["stess_torch/robot/kinematics/_checked_array.h", "stess_torch/robot/kinematics/_rows.h"],
        include_dirs=[pybind11_include],
        language="c++",
        extra_compile_args=_FLAGS,
        optional=True,
    ))
    ext_modules.append(Extension(
        "stess_torch.robot.kinematics._chain",
        ["stess_torch/robot/kinematics/_chain.cpp"],
        depends=["stess_torch/robot/kinematics/_checked_array.h", "stess_torch/robot/kinematics/_chain.h"],
        include_dirs=[pybind11_include],
        language="c++",
        extra_compile_args=_FLAGS,
        optional=True,
    ))

# STESS_TORCH_BUILD_EXTENSIONS=0: a pure-Python build (no compile), e.g. where a compiler is missing.
if os.environ.get("STESS_TORCH_BUILD_EXTENSIONS", "1") == "0":
    ext_modules = []

# namespace packages too (folders without __init__.py), as pyproject's packages.find did
packages = find_namespace_packages(include=["stess_torch", "stess_torch.*"], exclude=["*.__pycache__"])
packages.append("stess_torch.conf")
setup(packages=packages, package_dir={"stess_torch.conf": "conf"}, ext_modules=ext_modules)
