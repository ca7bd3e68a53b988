"""The package's import graph: no circle between modules, and no import of a higher floor.

Every ``.py`` under stess_torch/ is parsed (not imported): each ``import`` / ``from ... import``
anywhere in it (function-local and ``TYPE_CHECKING`` ones included: a circle of annotations is
still a circle of concepts), and each string that names one of the package's modules or compiled
extensions (``load_extension(f"{__package__}.tasks._clearance")`` is an import that the ast does
not show as one), gives an edge. The floors below are the layering; a module may import its own
floor or lower ones.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = "stess_torch"
ROOT = Path(__file__).resolve().parents[1] / PACKAGE

# Higher number: higher floor. The longest matching prefix decides a module's floor (PACKAGE itself:
# its __init__ only; a new module at the package root needs a line here).
FLOORS: dict[str, int] = {
    PACKAGE: 100,                          # the package's __init__: the public API, re-exports everything
    f"{PACKAGE}.cli": 90,
    f"{PACKAGE}.viewer": 85,               # may import anything below cli
    f"{PACKAGE}.envs": 80,
    f"{PACKAGE}.safety": 75,               # the safe-exploration methods the envs' safety= picks (on the hierarchy)
    f"{PACKAGE}.experiments": 70,          # the paper's experiments: builders, and runners that extend TrialRunner
    f"{PACKAGE}.runs": 65,                 # the run machinery: finds the experiments by exp.kind (runs/kinds.py)
    f"{PACKAGE}.experiments.rollout": 62,  # the roll-out every kind shares, which the runner drives
    f"{PACKAGE}.hierarchy": 60,
    f"{PACKAGE}.sim": 60,
    f"{PACKAGE}.tasks": 50,
    f"{PACKAGE}.robot": 40,
    f"{PACKAGE}.learners": 40,
    f"{PACKAGE}.robot.kinematics": 35,     # the back-ends take ChainTables, never the Robot above them
    f"{PACKAGE}.policies": 30,
    f"{PACKAGE}.geometry": 30,
    f"{PACKAGE}.conf": 10,                 # data (the Hydra configs)
    f"{PACKAGE}._constants": 5,            # helpers everything may use
    f"{PACKAGE}._extensions": 5,
    f"{PACKAGE}._checkout_conf": 5,        # maps a checkout's conf/ at import; imports nothing of the package
    f"{PACKAGE}.errors": 0,
}


# What the code did before these checks, to be fixed where it lives (each entry must still be true: the
# test below fails once it is fixed, so that the entry goes too). Nothing else may be added here.
KNOWN_CYCLES: dict[frozenset[str], str] = {
    frozenset({f"{PACKAGE}.sim", f"{PACKAGE}.sim.bullet", f"{PACKAGE}.sim.kinematic"}):
        "Simulator is defined in sim/__init__.py, which imports bullet.py and kinematic.py (at its end), which "
        "import Simulator from it: Simulator belongs in a module of its own (sim/base.py)",
}
KNOWN_UPWARD: dict[tuple[str, str], str] = {
    (f"{PACKAGE}.runs.run", f"{PACKAGE}.viewer"):
        "the run loop opens the live viewer (a function-local import, only when asked for): the viewer should "
        "be handed in by the cli, or the run report to a callback",
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> tuple[dict[str, Path], set[str]]:
    """({module: file} of the .py files, the names of the packages)."""
    files = {_module_name(p): p for p in sorted(ROOT.rglob("*.py")) if "__pycache__" not in p.parts}
    packages = {_module_name(p) for p in ROOT.rglob("__init__.py")}
    return files, packages


def _extensions() -> set[str]:
    """Compiled extension modules, named by their C++ source (setup.py builds each beside it)."""
    return {_module_name(p) for p in ROOT.rglob("*.cpp")}


def _string(node: ast.AST, module: str, is_package: bool) -> str | None:
    """A str constant, or an f-string of constants and ``__package__`` / ``__name__``, as its value."""
    package = module if is_package else module.rpartition(".")[0]
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        out = []
        for v in node.values:
            if isinstance(v, ast.Constant) and isinstance(v.value, str):
                out.append(v.value)
            elif isinstance(v, ast.FormattedValue) and isinstance(v.value, ast.Name) and v.value.id in (
                    "__package__", "__name__") and v.format_spec is None:
                out.append(package if v.value.id == "__package__" else module)
            else:
                return None
        return "".join(out)
    return None


def _imports(module: str, path: Path, known: set[str], packages: set[str]) -> set[str]:
    """The package's modules that ``module`` imports (those for annotations only too: a type is a dependency)."""
    is_package = module in packages
    here = module if is_package else module.rpartition(".")[0]
    out: set[str] = set()

    def add(name: str) -> None:
        # an import of a.b.c runs a, a.b and a.b.c: the deepest known one is what it names
        while name and name not in known:
            name = name.rpartition(".")[0]
        if name.startswith(PACKAGE) and name != module:
            out.add(name)

    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:   # ``from pkg import sub``: sub is a module when it is one
                sub = f"{target}.{alias.name}"
                add(sub if sub in known else target)
        else:
            s = _string(node, module, is_package)
            if s is not None and s in known and s.startswith(f"{PACKAGE}."):
                add(s)
    return out


def _graph() -> dict[str, set[str]]:
    files, packages = _modules()
    known = set(files) | _extensions()
    return {m: _imports(m, p, known, packages) for m, p in files.items()}


def _floor(module: str) -> int | None:
    best = max((p for p in FLOORS if module == p or (p != PACKAGE and module.startswith(p + "."))), key=len,
               default=None)
    return None if best is None else FLOORS[best]


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iteratively)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in graph:
                    continue
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    comp.append(m)
                    if m == node:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def _upward(graph: dict[str, set[str]]) -> set[tuple[str, str]]:
    # A compiled extension imports nothing of the package, so loading one (``_extensions.py`` probes
    # which are built) cannot close a circle: it counts as no floor.
    binary = _extensions()
    return {(a, b) for a, targets in graph.items() for b in targets
            if b not in binary and None not in (_floor(a), _floor(b)) and _floor(b) > _floor(a)}


def test_the_walk_sees_the_package():
    graph = _graph()
    assert f"{PACKAGE}.robot" in graph and f"{PACKAGE}.tasks" in graph
    assert f"{PACKAGE}.errors" in graph[f"{PACKAGE}._extensions"]
    # a function-local import, a TYPE_CHECKING one and an extension named by an f-string all count
    assert f"{PACKAGE}.tasks.self_collision" in graph[f"{PACKAGE}.sim.kinematic"]
    assert f"{PACKAGE}.robot" in graph[f"{PACKAGE}.tasks.clearance"]
    assert f"{PACKAGE}.robot.kinematics._clearance" in graph[f"{PACKAGE}.robot.kinematics.torch_kinematics"]


def test_every_module_has_a_floor():
    missing = sorted(m for m in _graph() if _floor(m) is None)
    assert not missing, f"modules without a floor (add their package to FLOORS): {missing}"


def test_no_import_cycle():
    graph = _graph()
    # every edge counts: a submodule that imports its package's __init__, which imports it back, is a circle too
    cycles = [c for c in _cycles(graph) if frozenset(c) not in KNOWN_CYCLES]
    detail = []
    for comp in cycles:
        members = set(comp)
        edges = sorted(f"{a} -> {b}" for a in comp for b in graph[a] & members)
        detail.append(" | ".join(edges))
    assert not cycles, "import cycles:\n" + "\n".join(detail)


def test_no_upward_import():
    upward = sorted(f"{a} ({_floor(a)}) -> {b} ({_floor(b)})" for a, b in _upward(_graph()) - set(KNOWN_UPWARD))
    assert not upward, "imports of a higher floor:\n" + "\n".join(upward)


def test_the_known_exceptions_are_still_there():
    graph = _graph()
    cycles = {frozenset(c) for c in _cycles(graph)}
    fixed = [sorted(c) for c in KNOWN_CYCLES if c not in cycles]
    fixed += [edge for edge in KNOWN_UPWARD if edge not in _upward(graph)]
    assert not fixed, f"fixed: remove these from KNOWN_CYCLES / KNOWN_UPWARD: {fixed}"


def test_the_checks_catch_a_circle_and_an_upward_import():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]
    assert _floor(f"{PACKAGE}.robot.kinematics.tables") < _floor(f"{PACKAGE}.robot.model") < _floor(
        f"{PACKAGE}.tasks.clearance")
    assert _floor(f"{PACKAGE}.kinematics") is None   # a new root module is no floor of the package's __init__
    up = {f"{PACKAGE}.robot.kinematics.torch_kinematics": {f"{PACKAGE}.tasks._clearance"}}
    assert _upward(up) == {(f"{PACKAGE}.robot.kinematics.torch_kinematics", f"{PACKAGE}.tasks._clearance")}
