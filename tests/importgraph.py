"""The import graph of a package, read from its source, and the checks of docs/architecture.md.

Used by tests/test_architecture.py (and runnable by hand: ``python tests/importgraph.py``
prints every offender of every check). Everything is read with :mod:`ast`, nothing is
imported: every ``import`` counts, those inside functions and under ``if TYPE_CHECKING:``
included.

Vocabulary
----------
module
    A ``.py`` file, named as Python names it: ``spectramesh.codec.encoder``, and
    ``spectramesh.codec`` for ``codec/__init__.py``.
key
    The file's dotted path below the package folder: ``codec.encoder``, ``codec.__init__``,
    ``__init__`` (the package root), ``__main__``. Units of the layer table are matched
    against keys: a module belongs to the unit with the longest ``unit`` that is its key or
    a dotted prefix of it (``codec.ghost.encoder`` -> ``codec.ghost`` when listed, else
    ``codec``). A row ``codec.__init__`` would take the package's ``__init__`` alone.
edge
    ``import a.b`` -> module ``a.b``; ``from a import b`` -> ``a.b`` when that is a module,
    else ``a`` (its ``__init__``), importing the name ``b``.
"""

from __future__ import annotations

import ast
import re
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

#: The header row of a layer table in docs/architecture.md (whitespace and case aside).
LAYER_HEADER = ("layer", "unit", "what it is for", "imports (besides lower layers)")
#: Most modules directly in the package folder (``__init__`` and ``__main__`` included).
ROOT_LIMIT = 6
#: A function-level import is fine with a comment matching this on its line or just above.
DEFER_WORD = re.compile(r"\bdefer", re.IGNORECASE)
#: Whether function-level imports of the standard library need no comment. They do: the
#: rule is "everything else at the top", and the few deliberate ones (``resource``, Unix
#: only) then say so.
EXEMPT_STDLIB = False
#: The Blender add-on's folder (key prefix): it runs inside Blender as a package of its
#: own (the zip holds only this folder), so it imports nothing of the package outside it,
#: and its function-level imports (``bpy``'s operators, Blender's numpy) are its business.
ADDON = "blender.addon"


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


# --------------------------------------------------------------------------- the graph


@dataclass(frozen=True)
class Module:
    name: str  # spectramesh.codec.encoder; spectramesh.codec for codec/__init__.py
    key: str  # codec.encoder; codec.__init__; __init__
    path: Path
    is_package: bool


@dataclass(frozen=True)
class Import:
    importer: str  # module name
    line: int
    end_line: int
    in_function: bool
    target: str | None  # internal module imported (None: external or unresolved)
    name: str | None  # the name taken from ``target`` when it is not a submodule
    external: str | None  # the dotted name of a third-party / stdlib import
    unresolved: str | None = None  # an internal dotted name that is no module


@dataclass
class Graph:
    package: str
    root: Path  # the package folder
    modules: dict[str, Module]
    imports: list[Import]
    #: (importer, line, module, attribute): ``alias._x`` where alias is an imported module
    private_attributes: list[tuple[str, int, str, str]] = field(default_factory=list)
    _lines: dict[str, list[str]] = field(default_factory=dict)

    def where(self, module: str, line: int) -> str:
        """``src/spectramesh/codec/encoder.py:12`` (relative to the repository)."""
        p = self.modules[module].path
        base = self.root.parent.parent if self.root.parent.name == "src" else self.root.parent
        try:
            p = p.relative_to(base)
        except ValueError:
            pass
        return f"{p.as_posix()}:{line}"

    def edges(self) -> dict[str, dict[str, int]]:
        """``{importer: {target: first line}}`` between distinct internal modules."""
        out: dict[str, dict[str, int]] = defaultdict(dict)
        for imp in self.imports:
            if imp.target and imp.target != imp.importer:
                out[imp.importer].setdefault(imp.target, imp.line)
        return out

    def lines(self, module: str) -> list[str]:
        """The source lines of one module (read once, on demand)."""
        if module not in self._lines:
            text = self.modules[module].path.read_text(encoding="utf-8")
            self._lines[module] = text.splitlines()
        return self._lines[module]


def scan(root: str | Path) -> Graph:
    """Read every ``.py`` under the package folder ``root`` (its name is the package's)."""
    root = Path(root).resolve()
    package = root.name
    modules: dict[str, Module] = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        key = ".".join(parts)
        is_package = parts[-1] == "__init__"
        name = ".".join([package] + (parts[:-1] if is_package else parts))
        modules[name] = Module(name, key, path, is_package)
    graph = Graph(package, root, modules, [])
    for mod in modules.values():
        tree = ast.parse(mod.path.read_bytes(), filename=str(mod.path))
        _Reader(graph, mod).read(tree)
    graph.imports.sort(key=lambda i: (i.importer, i.line))
    graph.private_attributes.sort()
    return graph


_FUNCTIONS = (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)


class _Reader:
    def __init__(self, graph: Graph, mod: Module):
        self.g, self.mod, self.in_function = graph, mod, False
        self.aliases: dict[str, str] = {}  # local name -> internal module it is bound to

    def read(self, tree: ast.Module) -> None:
        attributes = []  # ``x._name``: checked once every import of the file is known
        stack = [(tree, False)]
        while stack:  # an explicit walk: twice as fast as ast.NodeVisitor
            node, in_function = stack.pop()
            kind = type(node)
            if kind is ast.Import or kind is ast.ImportFrom:
                self.in_function = in_function
                (self.visit_Import if kind is ast.Import else self.visit_ImportFrom)(node)
                continue
            if kind is ast.Attribute and _private(node.attr):
                attributes.append(node)
            inner = in_function or isinstance(node, _FUNCTIONS)
            stack.extend((child, inner) for child in ast.iter_child_nodes(node))
        for att in attributes:
            owner = self._module_of(att.value)
            if owner and f"{owner}.{att.attr}" not in self.g.modules:
                self.g.private_attributes.append((self.mod.name, att.lineno, owner, att.attr))

    def _module_of(self, node) -> str | None:
        if isinstance(node, ast.Name):
            return self.aliases.get(node.id)
        if isinstance(node, ast.Attribute):
            owner = self._module_of(node.value)
            if owner and f"{owner}.{node.attr}" in self.g.modules:
                return f"{owner}.{node.attr}"
        return None

    # imports
    def _add(self, node, **kw):
        self.g.imports.append(Import(self.mod.name, node.lineno, node.end_lineno or node.lineno,
                                     self.in_function, **kw))

    def _internal(self, dotted: str) -> bool:
        return dotted == self.g.package or dotted.startswith(self.g.package + ".")

    def visit_Import(self, node):
        for a in node.names:
            if not self._internal(a.name):
                self._add(node, target=None, name=None, external=a.name)
            elif a.name in self.g.modules:
                self._add(node, target=a.name, name=None, external=None)
                if a.asname:
                    self.aliases[a.asname] = a.name
                else:
                    self.aliases[self.g.package] = self.g.package
            else:
                self._add(node, target=None, name=None, external=None, unresolved=a.name)

    def visit_ImportFrom(self, node):
        if node.level:
            base = self.mod.name.split(".")
            if not self.mod.is_package:
                base = base[:-1]
            up = node.level - 1
            if up >= len(base):
                self._add(node, target=None, name=None, external=None,
                          unresolved="." * node.level + (node.module or ""))
                return
            base = base[:len(base) - up] + (node.module.split(".") if node.module else [])
            source = ".".join(base)
        else:
            source = node.module or ""
        if not self._internal(source):
            self._add(node, target=None, name=None, external=source)
            return
        if source not in self.g.modules:
            self._add(node, target=None, name=None, external=None, unresolved=source)
            return
        for a in node.names:
            sub = f"{source}.{a.name}"
            if sub in self.g.modules:
                self._add(node, target=sub, name=None, external=None)
                self.aliases[a.asname or a.name] = sub
            else:
                self._add(node, target=source, name=a.name, external=None)


# --------------------------------------------------------------------------- the layer table


@dataclass(frozen=True)
class Unit:
    name: str  # a key prefix: codec, codec.ghost, __init__, _version
    layer: float
    extras: frozenset[str]  # units of the same or a higher layer it may import all the same
    line: int  # in the markdown file


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def read_layers(text: str) -> dict[str, Unit]:
    """The units of every layer table of ``text`` (docs/architecture.md).

    Raises ValueError (with the line) on a row it cannot read, a repeated unit, or no table.
    """
    units: dict[str, Unit] = {}
    lines = text.splitlines()
    i, tables = 0, 0
    while i < len(lines):
        cells = _cells(lines[i]) if lines[i].lstrip().startswith("|") else []
        if tuple(re.sub(r"\s+", " ", c.lower()) for c in cells) != LAYER_HEADER:
            i += 1
            continue
        tables += 1
        i += 2  # the header and the |---| row
        while i < len(lines) and lines[i].lstrip().startswith("|"):
            cells = _cells(lines[i])
            if len(cells) < 4:
                raise ValueError(f"architecture.md:{i + 1}: a layer row has {len(cells)} cells")
            layer, unit, imports = cells[0], cells[1], cells[-1]
            m = re.fullmatch(r"`([A-Za-z0-9_.]+)`", unit)
            if not m:
                raise ValueError(f"architecture.md:{i + 1}: unit {unit!r} is not one `dotted.name`")
            try:
                number = float(layer)
            except ValueError:
                raise ValueError(f"architecture.md:{i + 1}: layer {layer!r} is no number") from None
            name = m.group(1)
            if name in units:
                raise ValueError(f"architecture.md:{i + 1}: unit `{name}` is listed twice "
                                 f"(first on line {units[name].line})")
            units[name] = Unit(name, number, frozenset(re.findall(r"`([^`]+)`", imports)), i + 1)
            i += 1
    if not tables:
        raise ValueError("architecture.md has no layer table (header: | "
                         + " | ".join(LAYER_HEADER) + " |)")
    return units


def unit_of(key: str, units: dict[str, Unit]) -> Unit | None:
    """The unit of a module key: the longest unit that is the key or a dotted prefix of it."""
    best = None
    for u in units.values():
        if (key == u.name or key.startswith(u.name + ".")) and (
                best is None or len(u.name) > len(best.name)):
            best = u
    return best


# --------------------------------------------------------------------------- the checks
# Each returns a list of offenders, one line each ("file:line: what"); empty is clean.


def cycles(g: Graph) -> list[str]:
    """Import cycles between modules: one entry per strongly connected component."""
    edges = g.edges()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    sccs: list[list[str]] = []
    for start in sorted(g.modules):
        if start in index:
            continue
        work = [(start, iter(sorted(edges.get(start, ()))))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    scc = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        scc.append(w)
                        if w == v:
                            break
                    if len(scc) > 1:
                        sccs.append(sorted(scc))
    out = []
    for scc in sorted(sccs):
        members = set(scc)
        # one shortest cycle through the first member, to show the imports that make it
        first = scc[0]
        prev: dict[str, str] = {}
        queue = [first]
        found = None
        while queue and found is None:
            nxt = []
            for v in queue:
                for w in sorted(edges.get(v, ())):
                    if w == first:
                        found = v
                        break
                    if w in members and w not in prev:
                        prev[w] = v
                        nxt.append(w)
                if found:
                    break
            queue = nxt
        path = [found]
        while path[-1] != first:
            path.append(prev[path[-1]])
        path.reverse()
        path.append(first)
        loop = " -> ".join(_short(g, m) for m in path)
        inside = "".join(f"\n      {g.where(a, line)}: {_short(g, a)} -> {_short(g, b)}"
                         for a in scc for b, line in sorted(edges.get(a, {}).items())
                         if b in members)
        out.append(f"cycle of {len(scc)} modules {{{', '.join(_short(g, m) for m in scc)}}}, "
                   f"e.g. {loop}; the imports inside it (first of each):{inside}")
    return out


def _short(g: Graph, module: str) -> str:
    return module[len(g.package) + 1:] if module != g.package else module


def private_imports(g: Graph) -> list[str]:
    """Private names (``_x``) taken from another module; private modules taken from outside
    their package (``io._usd_child`` by anything outside ``io``)."""
    out = []
    for imp in g.imports:
        if not imp.target:
            continue
        if imp.name and _private(imp.name) and imp.target != imp.importer:
            out.append(f"{g.where(imp.importer, imp.line)}: {_short(g, imp.importer)} takes "
                       f"{_short(g, imp.target)}.{imp.name} (a private name)")
        parent, _, last = imp.target.rpartition(".")
        if _private(last) and not (imp.importer == parent
                                   or imp.importer.startswith(parent + ".")):
            out.append(f"{g.where(imp.importer, imp.line)}: {_short(g, imp.importer)} imports "
                       f"the private module {_short(g, imp.target)} from outside "
                       f"{_short(g, parent) if parent else 'its package'}")
    for importer, line, owner, attr in g.private_attributes:
        if owner != importer:
            out.append(f"{g.where(importer, line)}: {_short(g, importer)} uses "
                       f"{_short(g, owner)}.{attr} (a private name)")
    return out


def layer_violations(g: Graph, units: dict[str, Unit]) -> list[str]:
    """A unit importing a unit of its own or a higher layer (not its extras)."""
    out = []
    seen = set()
    for imp in g.imports:
        if not imp.target:
            continue
        a = unit_of(g.modules[imp.importer].key, units)
        b = unit_of(g.modules[imp.target].key, units)
        if a is None or b is None or a is b or b.layer < a.layer or b.name in a.extras:
            continue
        what = (imp.importer, imp.line, imp.target)
        if what in seen:
            continue
        seen.add(what)
        out.append(f"{g.where(imp.importer, imp.line)}: {_short(g, imp.importer)} "
                   f"(unit {a.name}, layer {a.layer:g}) imports {_short(g, imp.target)} "
                   f"(unit {b.name}, layer {b.layer:g})")
    return out


def uncovered_modules(g: Graph, units: dict[str, Unit]) -> list[str]:
    """Modules no row of the table covers, and imports of internal names that are no module."""
    out = [f"{g.where(m.name, 1)}: {m.name} belongs to no unit of the layer table"
           for m in g.modules.values() if unit_of(m.key, units) is None]
    out += [f"{g.where(i.importer, i.line)}: {i.unresolved} is no module of the package"
            for i in g.imports if i.unresolved]
    return out


def unknown_units(g: Graph, units: dict[str, Unit]) -> list[str]:
    """Rows of the table that name no module or folder (and extras that name no unit)."""
    keys = [m.key for m in g.modules.values()]
    out = []
    for u in units.values():
        if not any(k == u.name or k.startswith(u.name + ".") for k in keys):
            out.append(f"architecture.md:{u.line}: unit `{u.name}` is no module or package")
        for x in sorted(u.extras - units.keys()):
            out.append(f"architecture.md:{u.line}: unit `{u.name}` may import `{x}`, "
                       "which is no unit of the table")
    return out


def root_modules(g: Graph, limit: int = ROOT_LIMIT) -> list[str]:
    """The modules directly in the package folder, when there are more than ``limit``."""
    root = sorted(m.key + ".py" for m in g.modules.values() if "." not in m.key)
    if len(root) <= limit:
        return []
    return [f"{len(root)} modules at the package root (at most {limit}): {', '.join(root)}"]


def undeferred_function_imports(g: Graph, exempt_stdlib: bool = EXEMPT_STDLIB) -> list[str]:
    """Imports inside functions without a comment saying what they defer.

    The comment (containing ``defer``: "defers dask", "deferred: matplotlib") is on one of
    the statement's lines or on the comment lines just above it.
    """
    out = []
    stdlib = sys.stdlib_module_names | {"__future__"}
    for imp in g.imports:
        if not imp.in_function:
            continue
        key = g.modules[imp.importer].key
        if key == ADDON or key.startswith(ADDON + "."):
            continue
        if exempt_stdlib and imp.external and imp.external.split(".")[0] in stdlib:
            continue
        lines = g.lines(imp.importer)
        # an import statement holds no string: its comment starts at its first #
        text = [line.partition("#")[2] for line in lines[imp.line - 1:imp.end_line]]
        n = imp.line - 2
        while n >= 0 and lines[n].lstrip().startswith("#"):
            text.append(lines[n])
            n -= 1
        if any(DEFER_WORD.search(t) for t in text):
            continue
        if imp.target:
            what = _short(g, imp.target) + (f".{imp.name}" if imp.name else "")
        elif imp.external:
            top = imp.external.split(".")[0]
            what = f"{imp.external} ({'stdlib' if top in stdlib else 'third-party'})"
        else:
            what = imp.unresolved
        out.append(f"{g.where(imp.importer, imp.line)}: {_short(g, imp.importer)} imports "
                   f"{what} inside a function without a comment saying what it defers")
    return out


def addon_imports(g: Graph) -> list[str]:
    """Imports of the package from the Blender add-on outside its own folder."""
    out = []
    prefix = f"{g.package}.{ADDON}"
    for imp in g.imports:
        key = g.modules[imp.importer].key
        if not (key == ADDON or key.startswith(ADDON + ".")):
            continue
        target = imp.target or imp.unresolved
        if target and not (target == prefix or target.startswith(prefix + ".")):
            out.append(f"{g.where(imp.importer, imp.line)}: the Blender add-on imports "
                       f"{target}, which Blender does not have")
    return out


def report(g: Graph, units: dict[str, Unit]) -> dict[str, list[str]]:
    """Every check's offenders, by check."""
    return {
        "cycles": cycles(g),
        "private imports": private_imports(g),
        "layers": layer_violations(g, units),
        "modules outside the table": uncovered_modules(g, units),
        "units that do not exist": unknown_units(g, units),
        "root modules": root_modules(g),
        "function-level imports": undeferred_function_imports(g),
        "Blender add-on": addon_imports(g),
    }


if __name__ == "__main__":
    repo = Path(__file__).resolve().parents[1]
    graph = scan(sys.argv[1] if len(sys.argv) > 1 else repo / "src" / "spectramesh")
    table = read_layers((repo / "docs" / "architecture.md").read_text(encoding="utf-8"))
    for check, offenders in report(graph, table).items():
        print(f"== {check}: {len(offenders)}")
        for o in offenders:
            print("  ", o)
