"""Builds the optional C++ cascade, stess_torch/hierarchy/backends/_cascade.cpp (metadata: pyproject.toml).

The extension needs pybind11, ProxSuite's headers (shipped in the proxsuite wheel under
site-packages/cmeel.prefix/include) and Eigen's (the cmeel-eigen wheel, cmeel.prefix/include/eigen3):
pyproject's build requirements bring all three into an isolated build. Without them, or when
the compile fails, the package installs without the extension (``optional=True``) and
``ProxsuiteBackend(compiled=True)`` says how to build it.
"""

from __future__ import annotations

import site
import sys
import sysconfig
from pathlib import Path

from setuptools import Extension, setup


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


def _include_dirs() -> list[str] | None:
    """[pybind11, ProxSuite, Eigen] include directories, or None when one is missing."""
    try:
        import pybind11
    except ImportError:
        print("stess_torch: pybind11 not found; building without the compiled cascade", file=sys.stderr)
        return None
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
    return [pybind11.get_include(), str(proxsuite), str(eigen)]


includes = _include_dirs()
ext_modules = [] if includes is None else [
    Extension(
        "stess_torch.hierarchy.backends._cascade",
        ["stess_torch/hierarchy/backends/_cascade.cpp"],
        include_dirs=includes,
        language="c++",
        # -g0: no debug info (a 10x smaller .so); Eigen's own maybe-uninitialized warnings are noise
        # -pthread: the loop splits large batches over std::threads
        extra_compile_args=["-O2", "-g0", "-std=c++17", "-fvisibility=hidden", "-Wno-maybe-uninitialized", "-pthread"],
        extra_link_args=["-pthread"],
        optional=True,   # a failed compile leaves the package without it, never breaks the install
    )
]

setup(ext_modules=ext_modules)
