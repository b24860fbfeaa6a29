"""The architecture, held by one AST walk over ``tiltrotor_sitl/`` (docs/architecture.md).

* every module belongs to a layer (its folder); imports only point down the layers
  ``errors, argtypes < core < flight, analysis < service, sweep < mavlink < telemetry < cli``
  (flight and analysis are siblings, as are service and sweep: neither imports the other);
* no import circle between modules (function-level imports count; imports only under
  ``if TYPE_CHECKING:`` are annotations, not imports at run time);
* the pure layers (core, flight, the parameter table) open no sockets, read no clock, print
  nothing and do no I/O, except the core's config readers (``core/config.py``,
  ``core/safe_files.py``, ``core/presets.py``), which read files and nothing else, and the
  kernel's backend choice (``core/backend.py``), which reads its environment variable and
  nothing else;
* ``mission/`` scripts speak MAVLink only: from the package they may import the PX4 mode
  table (``tiltrotor_sitl.mavlink.px4``) and the argparse types (``tiltrotor_sitl.argtypes``,
  the standard library only), nothing else.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import tiltrotor_sitl

PACKAGE = Path(tiltrotor_sitl.__file__).parent
MISSION = PACKAGE.parent / "mission"
NAME = PACKAGE.name

#: bottom-up; equal ranks are siblings that must not import each other
RANK = {"errors": 0, "argtypes": 0, "core": 1, "flight": 2, "analysis": 2, "service": 3, "sweep": 3, "mavlink": 4,
        "telemetry": 5, "cli": 6}
#: modules that must stay pure (no I/O of any kind)
PURE_LAYERS = {"core", "flight"}
PURE_MODULES = {f"{NAME}.service.param_table"}
#: the only pure-layer modules that may read files (config and presets), and what they may use for it
CONFIG_READERS = {f"{NAME}.core.config", f"{NAME}.core.safe_files", f"{NAME}.core.presets"}
READER_MODULES = {"os", "stat", "tomllib", "importlib", "pathlib"}
#: pure-layer modules that read the process environment (os.environ), and nothing else
ENV_READERS = {f"{NAME}.core.backend"}
#: what a pure module may never import (top-level names)
FORBIDDEN_IMPORTS = {"socket", "time", "datetime", "pymavlink", "zenoh", "asyncio", "threading", "select",
                     "selectors", "logging", "subprocess", "signal", "sys", "os", "io", "shutil", "tempfile",
                     "multiprocessing", "urllib", "http", "queue", "pyarrow", "matplotlib", "orjson", "random"}
#: calls that do I/O (builtins, and methods of files and paths)
FORBIDDEN_CALLS = {"print", "open", "input"}
FILE_METHODS = {"open", "read_text", "read_bytes", "write_text", "write_bytes", "mkdir", "unlink"}
#: what mission scripts may import from the package
MISSION_ALLOWED = {f"{NAME}.mavlink.px4", f"{NAME}.argtypes"}


@dataclass(frozen=True)
class Import:
    module: str      # the importing module (dotted)
    target: str      # the imported module (dotted, resolved to a module where it names one)
    line: int
    annotation_only: bool


def _dotted(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def modules() -> dict[str, Path]:
    return {_dotted(p): p for p in sorted(PACKAGE.rglob("*.py"))}


@cache
def trees() -> dict[str, ast.Module]:
    return {name: ast.parse(path.read_text(encoding="utf-8"), str(path)) for name, path in modules().items()}


def _type_checking_nodes(tree: ast.Module) -> set[int]:
    inside: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            inside.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    return inside


def imports_of(name: str, tree: ast.Module, is_package: bool) -> list[Import]:
    known = modules()
    annotation = _type_checking_nodes(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                pkg = name.split(".") if is_package else name.split(".")[:-1]
                pkg = pkg[: len(pkg) - node.level + 1]
                base = ".".join(pkg + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        else:
            continue
        found += [Import(name, t, node.lineno, id(node) in annotation)
                  for t in dict.fromkeys(targets) if t == NAME or t.startswith(NAME + ".")]
    return found


@cache
def graph() -> tuple[Import, ...]:
    return tuple(i for name, tree in trees().items()
                 for i in imports_of(name, tree, modules()[name].name == "__init__.py"))


def layer_of(module: str) -> str:
    parts = module.split(".")
    return "errors" if len(parts) == 1 else parts[1]


def test_every_module_is_in_a_layer():
    unplaced = sorted(m for m in modules() if layer_of(m) not in RANK)
    assert not unplaced, f"modules outside the layers (put them in a layer folder): {unplaced}"


def test_imports_only_point_down_the_layers():
    bad = []
    for imp in graph():
        a, b = layer_of(imp.module), layer_of(imp.target)
        if a != b and RANK[b] >= RANK[a]:
            bad.append(f"{modules()[imp.module].relative_to(PACKAGE.parent)}:{imp.line}: {a} imports {imp.target} ({b})")
    assert not bad, "imports that point up (or across) the layers:\n" + "\n".join(bad)


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components of more than one module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_no_import_circle():
    known = modules()
    edges: dict[str, set[str]] = {m: set() for m in known}
    for imp in graph():
        if not imp.annotation_only and imp.target in known and imp.target != imp.module:
            edges[imp.module].add(imp.target)
    assert not _cycles(edges), f"import circles: {_cycles(edges)}"


def test_cycle_finder_finds_a_circle():
    """The check above is not vacuous: a planted circle is found, a chain is not."""
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def _io_violations(name: str, tree: ast.Module) -> list[str]:
    reader = name in CONFIG_READERS
    allowed = READER_MODULES if reader else ({"os"} if name in ENV_READERS else set())
    where = modules()[name].relative_to(PACKAGE.parent)
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods = {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            mods = {(node.module or "").split(".")[0]} if not node.level else set()
        elif isinstance(node, ast.Call):
            fn = node.func
            if isinstance(fn, ast.Name) and fn.id in FORBIDDEN_CALLS:
                bad.append(f"{where}:{node.lineno} calls {fn.id}()")
            elif isinstance(fn, ast.Attribute) and fn.attr in FILE_METHODS and not reader:
                bad.append(f"{where}:{node.lineno} calls .{fn.attr}()")
            continue
        else:
            continue
        for m in sorted((mods & FORBIDDEN_IMPORTS) - allowed):
            bad.append(f"{where}:{node.lineno} imports {m}")
    return bad


def test_pure_layers_do_no_io():
    pure = [m for m in modules() if layer_of(m) in PURE_LAYERS or m in PURE_MODULES]
    assert f"{NAME}.core.kernel" in pure and f"{NAME}.flight.logic" in pure  # the walk sees the core
    bad = [v for m in pure for v in _io_violations(m, trees()[m])]
    assert not bad, "I/O in the pure layers:\n" + "\n".join(bad)


def test_purity_check_catches_io():
    """A planted socket import, print() and file write are each reported."""
    planted = ast.parse("import socket\nprint('x')\nfrom pathlib import Path\nPath('f').write_text('x')\n")
    found = _io_violations(f"{NAME}.core.kernel", planted)
    assert len(found) == 3 and "socket" in found[0] and "print" in " ".join(found) and "write_text" in found[-1]


def test_mission_scripts_speak_mavlink_only():
    bad = []
    for path in sorted(MISSION.glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        for imp in imports_of(f"mission.{path.stem}", tree, False):
            if imp.target not in MISSION_ALLOWED:
                bad.append(f"mission/{path.name}:{imp.line} imports {imp.target}")
    assert not bad, "mission scripts import the simulator:\n" + "\n".join(bad)


def test_what_mission_scripts_import_pulls_in_no_simulator():
    """The PX4 table's own imports, followed to the end, stay out of the core and the service
    (no numba, no kernel): a mission script starts as fast as pymavlink does."""
    edges: dict[str, set[str]] = {}
    for imp in graph():
        if not imp.annotation_only:
            edges.setdefault(imp.module, set()).add(imp.target)
    seen, todo = set(), list(MISSION_ALLOWED)
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += sorted(edges.get(m, ()))
    heavy = sorted(m for m in seen if layer_of(m) in {"core", "service", "telemetry", "analysis", "cli"})
    assert not heavy, f"mission scripts would import {heavy}"
