"""The layout rules of docs/CONTRIBUTING-helpers.md, checked on the code itself.

* every module under ``shared/`` and ``services/`` imports cleanly;
* the import graph (module-level and function-level imports, read from the AST; ``from pkg import
  name`` counts as an import of ``pkg.name`` when that is a module) has no cycle;
* ``shared/`` never imports ``services/``;
* the blocks of the paper are layered: a module of a block never imports a module of a higher
  block (:data:`BLOCKS`);
* no module imports a private name (``_x``) of another module;
* no module in ``shared/`` is longer than :data:`MAX_LINES` lines unless its docstring says it is
  one algorithm (the words "one algorithm").

Edges from a package ``__init__`` to its own submodules and from a module to a package that
contains it are not edges of the graph (``from services.cli import CLIError`` in an area module,
the area imports in ``services/cli/__init__.py``).
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import pkgutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

import services
import shared

ROOTS = (shared, services)
#: the blocks of shared/, lowest first (services/ sits above all of them).
BLOCKS = (
    "shared.common",
    "shared.settings",
    "shared.bus",
    "shared.maps",
    "shared.planning",
    "shared.behaviour",
    "shared.bmap",
    "shared.guidance",
    "shared.sim",
)
MAX_LINES = 500
ONE_ALGORITHM = "one algorithm"


# ---------------------------------------------------------------------- the modules and their imports
@dataclass(frozen=True)
class Module:
    name: str
    path: Path
    is_package: bool


@dataclass(frozen=True)
class Import:
    source: str
    target: str  # the imported module (a module of MODULES)
    line: int
    private: str | None = None  # the private name imported (``from m import _x``, ``m._x``), if any


def _walk() -> tuple[dict[str, Module], list[str]]:
    """Every module under the roots (pkgutil.walk_packages), and the packages that failed to import while walking."""
    errors: list[str] = []
    mods: dict[str, Module] = {}
    for root in ROOTS:
        mods[root.__name__] = Module(root.__name__, Path(root.__file__), True)
        for info in pkgutil.walk_packages(root.__path__, root.__name__ + ".", onerror=errors.append):
            spec = importlib.util.find_spec(info.name)
            assert spec is not None and spec.origin, info.name
            mods[info.name] = Module(info.name, Path(spec.origin), info.ispkg)
    return mods, errors


MODULES, WALK_ERRORS = _walk()


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _known(name: str) -> str | None:
    """The longest prefix of a dotted name that is one of MODULES (None: not ours)."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _resolve_relative(mod: Module, level: int, name: str | None) -> str:
    base = mod.name if mod.is_package else mod.name.rpartition(".")[0]
    for _ in range(level - 1):
        base = base.rpartition(".")[0]
    return f"{base}.{name}" if name else base


def imports_of(mod: Module) -> Iterator[Import]:
    """Every import in the module's source (any depth: functions, methods, conditionals), resolved to our modules."""
    tree = ast.parse(mod.path.read_text(encoding="utf-8"), filename=str(mod.path))
    aliases: dict[str, str] = {}  # local name → module it is bound to (for ``alias._private``)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                target = _known(a.name)
                if target is None:
                    continue
                private = next((p for p in a.name.split(".") if _is_private(p)), None)
                yield Import(mod.name, target, node.lineno, private)
                if a.asname:
                    aliases[a.asname] = target
        elif isinstance(node, ast.ImportFrom):
            base = _resolve_relative(mod, node.level, node.module) if node.level else (node.module or "")
            if _known(base) is None:
                continue
            for a in node.names:
                sub = f"{base}.{a.name}"
                if sub in MODULES:
                    target, private = sub, (a.name if _is_private(a.name) else None)
                    aliases[a.asname or a.name] = sub
                else:
                    target, private = _known(base) or base, (a.name if _is_private(a.name) else None)
                if private is None:
                    private = next((p for p in base.split(".") if _is_private(p)), None)
                yield Import(mod.name, target, node.lineno, private)
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            target = _known(node.args[0].value)
            if target is not None:
                yield Import(mod.name, target, node.lineno)
    for node in ast.walk(tree):  # private members used through a module bound by an import
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in aliases
            and _is_private(node.attr)
        ):
            yield Import(mod.name, aliases[node.value.id], node.lineno, node.attr)


def _ignored(imp: Import) -> bool:
    src, dst = imp.source, imp.target
    if src == dst:
        return True
    if MODULES[src].is_package and dst.startswith(src + "."):  # a package __init__ → its own submodules
        return True
    return src.startswith(dst + ".")  # a module → a package that contains it


IMPORTS: list[Import] = [imp for m in MODULES.values() for imp in imports_of(m)]
EDGES: dict[str, dict[str, int]] = {name: {} for name in MODULES}  # source → target → first line
for _imp in IMPORTS:
    if not _ignored(_imp):
        EDGES[_imp.source].setdefault(_imp.target, _imp.line)


def _rel(name: str) -> Path:
    return MODULES[name].path.relative_to(Path(shared.__file__).parents[1])


def _where(src: str, dst: str) -> str:
    return f"{_rel(src)}:{EDGES[src][dst]}"


# ---------------------------------------------------------------------- every module imports
@pytest.mark.parametrize("name", sorted(n for n in MODULES if not n.endswith(".__main__")))
def test_module_imports_cleanly(name: str) -> None:
    importlib.import_module(name)


def test_walk_found_the_tree() -> None:
    assert not WALK_ERRORS, f"packages failed to import while walking: {WALK_ERRORS}"
    for must in ("shared.bus.messages", "shared.planning.prm", "services.cli.core", "services.api.app"):
        assert must in MODULES
    files = {p.resolve() for r in ROOTS for p in Path(r.__file__).parent.rglob("*.py")}
    assert files == {m.path.resolve() for m in MODULES.values()}, "every .py file is a module of the walk"


# ---------------------------------------------------------------------- the graph
def cycles_of(edges: dict[str, dict[str, int]]) -> list[list[str]]:
    """One concrete cycle (first node repeated at the end) per strongly connected component of more than
    one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    sccs: list[list[str]] = []
    counter = 0

    def strong(v: str) -> None:
        nonlocal counter
        work = [(v, iter(sorted(edges[v])))]
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on.add(v)
        while work:
            node, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                    break
                if w in on:
                    low[node] = min(low[node], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == node:
                            break
                    sccs.append(comp)

    for v in sorted(edges):
        if v not in index:
            strong(v)
    out = []
    for comp in sccs:
        members = set(comp)
        if len(comp) == 1:
            continue
        start = min(comp)
        # shortest path back to start inside the component (BFS) gives a readable cycle
        prev: dict[str, str] = {}
        frontier = [start]
        found = None
        while frontier and found is None:
            nxt = []
            for u in frontier:
                for w in sorted(edges[u]):
                    if w == start:
                        found = u
                        break
                    if w in members and w not in prev and w != start:
                        prev[w] = u
                        nxt.append(w)
                if found is not None:
                    break
            frontier = nxt
        assert found is not None
        path = [found]
        while path[-1] != start:
            path.append(prev[path[-1]])
        out.append([*reversed(path), start])
    return out


def test_cycle_finder_on_a_small_graph() -> None:
    g = {"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1, "d": 1}, "d": {}, "e": {"f": 1}, "f": {"e": 1}}
    assert sorted(cycles_of(g)) == [["a", "b", "c", "a"], ["e", "f", "e"]]
    assert cycles_of({"a": {"b": 1}, "b": {}}) == []


def test_no_import_cycle() -> None:
    cycles = cycles_of(EDGES)
    lines = [" → ".join(c) + "   (" + ", ".join(_where(a, b) for a, b in zip(c, c[1:], strict=False)) + ")" for c in cycles]
    assert not cycles, "import cycles:\n" + "\n".join(lines)


def test_shared_never_imports_services() -> None:
    bad = [f"{s} → {d} ({_where(s, d)})" for s in EDGES if s.split(".")[0] == "shared"
           for d in EDGES[s] if d.split(".")[0] == "services"]  # fmt: skip
    assert not bad, "shared/ imports services/:\n" + "\n".join(bad)


def block_of(name: str) -> int | None:
    """Rank of the module's block (services/ above every block); None for the bare ``shared`` package."""
    if name.split(".")[0] == "services":
        return len(BLOCKS)
    for rank, b in enumerate(BLOCKS):
        if name == b or name.startswith(b + "."):
            return rank
    return None


def test_every_shared_module_is_in_a_block() -> None:
    loose = [n for n in MODULES if n.split(".")[0] == "shared" and n != "shared" and block_of(n) is None]
    assert not loose, f"modules of shared/ outside the blocks {BLOCKS}: {loose}"


def test_blocks_import_only_lower_blocks() -> None:
    bad = []
    for s, targets in EDGES.items():
        rs = block_of(s)
        for d in targets:
            rd = block_of(d)
            if rs is not None and rd is not None and rd > rs:
                bad.append(f"{s} → {d} ({_where(s, d)}): {BLOCKS[rs]} is below "
                           f"{BLOCKS[rd] if rd < len(BLOCKS) else 'services'}")  # fmt: skip
    assert not bad, "imports from a higher block:\n" + "\n".join(sorted(bad))


def test_no_private_names_from_other_modules() -> None:
    bad = sorted({f"{i.source} uses {i.target}.{i.private} ({_rel(i.source)}:{i.line})"
                  for i in IMPORTS if i.private and i.source != i.target})  # fmt: skip
    assert not bad, "private names of another module:\n" + "\n".join(bad)


# ---------------------------------------------------------------------- module size
#: one home by design (the design card): every message model in one module, every parameter in one module
ONE_HOME = ("shared.bus.messages", "shared.settings")


def test_shared_modules_are_a_few_hundred_lines() -> None:
    long = []
    for m in MODULES.values():
        if m.name.split(".")[0] != "shared" or m.name in ONE_HOME:
            continue
        text = m.path.read_text(encoding="utf-8")
        n = text.count("\n")
        doc = ast.get_docstring(ast.parse(text)) or ""
        if n > MAX_LINES and ONE_ALGORITHM not in " ".join(doc.lower().split()):
            long.append(f"{_rel(m.name)}: {n} lines")
    assert not long, (f"modules of shared/ over {MAX_LINES} lines whose docstring does not say they are "
                      f"{ONE_ALGORITHM!r}:\n" + "\n".join(sorted(long)))


# ---------------------------------------------------------------------- the checker itself
SAMPLE = """
import importlib
import shared.planning.prm as prm_mod
from services.cli import CLIError
from shared.maps.model import _rings_needing_full_check

def handler():
    from shared.maps import loading as map_io
    from . import core
    prm_mod._CHECKERS.clear()
    return importlib.import_module("shared.bus.keys")
"""


def test_the_checker_reads_function_level_submodule_and_private_imports(tmp_path: Path) -> None:
    f = tmp_path / "fake_area.py"
    f.write_text(SAMPLE, encoding="utf-8")
    found = {(i.target, i.private) for i in imports_of(Module("services.cli.fake_area", f, False))}
    assert found == {
        ("shared.planning.prm", None), ("services.cli", None), ("shared.maps.model", "_rings_needing_full_check"),
        ("shared.maps.loading", None), ("services.cli.core", None), ("shared.planning.prm", "_CHECKERS"),
        ("shared.bus.keys", None),
    }  # fmt: skip
    assert _ignored(Import("services.cli.core", "services.cli", 1))  # a module → its package
    assert _ignored(Import("services.cli", "services.cli.core", 1))  # a package → its own submodule
    assert not _ignored(Import("services.cli.core", "services.registry", 1))
