"""The package keeps the layering that docs/architecture.md states (issue 19).

The import graph is read from the source with ``ast`` (tests/importgraph.py): every
``import``, those inside functions and under ``if TYPE_CHECKING:`` included; nothing is
imported. The layer table is every table of docs/architecture.md whose header is
``| layer | unit | what it is for | imports (besides lower layers) |``. Each test fails
with one line per offender, ``file:line: what``; ``python tests/importgraph.py`` prints
them all at once.
"""

from __future__ import annotations

import textwrap
from functools import cache
from pathlib import Path

import pytest

import importgraph as ig

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "src" / "spectramesh"
ARCHITECTURE = REPO / "docs" / "architecture.md"


@cache
def graph() -> ig.Graph:
    return ig.scan(PACKAGE)


@cache
def units() -> dict[str, ig.Unit]:
    return ig.read_layers(ARCHITECTURE.read_text(encoding="utf-8"))


def _clean(offenders: list[str], what: str, fix: str) -> None:
    if offenders:
        pytest.fail(f"{len(offenders)} {what}:\n  " + "\n  ".join(offenders) + f"\n{fix}",
                    pytrace=False)


def test_no_import_cycle():
    _clean(ig.cycles(graph()), "import cycles between modules",
           "Cut one import of each cycle (move the shared code down to the lower module).")


def test_no_private_name_of_another_module():
    _clean(ig.private_imports(graph()), "private names or modules taken from another module",
           "Make the name public (no leading _) where it is defined, or move the code that "
           "needs it into its module.")


def test_units_import_lower_layers_only():
    _clean(ig.layer_violations(graph(), units()),
           "imports of a unit of the same or a higher layer",
           f"{ARCHITECTURE.name}: a unit imports only units of lower layers (or those its row "
           "names in 'imports (besides lower layers)').")


def test_every_module_is_in_the_layer_table():
    _clean(ig.uncovered_modules(graph(), units()), "modules outside the layer table",
           f"Add a row for the module's package to the layer table of {ARCHITECTURE.name}.")


def test_the_layer_table_names_existing_units():
    _clean(ig.unknown_units(graph(), units()), "rows of the layer table that name nothing",
           f"Remove or rename the row in {ARCHITECTURE.name}.")


def test_at_most_six_modules_at_the_package_root():
    _clean(ig.root_modules(graph()), "too many root modules",
           "Move root modules into the package they belong to.")


def test_function_level_imports_say_what_they_defer():
    _clean(ig.undeferred_function_imports(graph()), "function-level imports without a reason",
           "Import at the top of the module, or say which heavy or optional dependency the "
           "import defers in a comment on its line or just above (\"# defers matplotlib\").")


def test_the_blender_addon_imports_nothing_of_the_package():
    _clean(ig.addon_imports(graph()), "imports of spectramesh by the Blender add-on",
           "The add-on runs inside Blender, which has only the add-on's own folder.")


# --------------------------------------------------------------------------- the checker


def _package(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        p = root / "pkg" / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))
    return root / "pkg"


TABLE = """\
# Architecture

| layer | unit | what it is for | imports (besides lower layers) |
|---|---|---|---|
| 0 | `low` | the bottom | |
| 1 | `high` | above it | |
| 1 | `peer` | beside high | `high` |
| 2 | `sub` | a package | |
| 2.5 | `sub.top` | a sub-unit above the rest of sub | |
| 3 | `__init__` | the root | |
| 4 | `ghost` | a unit without module | `nowhere` |
"""


def test_the_checker_finds_every_kind_of_fault(tmp_path):
    pkg = _package(tmp_path, {
        "__init__.py": "from . import high\n",
        "low.py": """\
            import os

            def f():
                from .high import thing
                return thing
            """,
        "high.py": """\
            from .low import _secret
            from . import low as lowmod
            thing = lowmod._hidden
            """,
        "peer.py": "from .high import thing\n",  # same layer, but listed: fine
        "sub/__init__.py": "",
        "sub/_private.py": "",
        "sub/inner.py": """\
            from . import _private  # its own package: fine

            def g():
                import json  # defers json, for the test
                # a reason on the line above:
                # it defers numpy
                import numpy
                from ..sub import top
                return json, numpy, top
            """,
        "sub/top.py": "from .. import low\n",
        "stray.py": "from .sub._private import x\nimport pkg.missing\n",
        "a.py": "", "b.py": "", "c.py": "",
    })
    g = ig.scan(pkg)
    table = ig.read_layers(TABLE)

    cycles = ig.cycles(g)
    assert len(cycles) == 1 and "{high, low}" in cycles[0], cycles
    assert "pkg/low.py:4: low -> high" in cycles[0] and "pkg/high.py:1: high -> low" in cycles[0]

    private = "\n".join(ig.private_imports(g))
    assert "pkg/high.py:1: high takes low._secret" in private
    assert "pkg/high.py:3: high uses low._hidden" in private
    assert "pkg/stray.py:1: stray imports the private module sub._private" in private
    assert "inner" not in private

    layers = ig.layer_violations(g, table)
    assert len(layers) == 2, layers
    assert "pkg/low.py:4: low (unit low, layer 0) imports high (unit high, layer 1)" in layers[0]
    assert "pkg/sub/inner.py:8: sub.inner (unit sub, layer 2) imports sub.top " \
           "(unit sub.top, layer 2.5)" in layers[1]

    uncovered = "\n".join(ig.uncovered_modules(g, table))
    for name in ("pkg.stray", "pkg.a", "pkg.b", "pkg.c", "pkg.missing is no module"):
        assert name in uncovered
    assert "pkg.low " not in uncovered and "pkg.sub " not in uncovered

    unknown = "\n".join(ig.unknown_units(g, table))
    assert "unit `ghost` is no module" in unknown and "`nowhere`" in unknown
    assert "`low`" not in unknown

    assert ig.root_modules(g, limit=7) and not ig.root_modules(g, limit=8)

    deferred = "\n".join(ig.undeferred_function_imports(g))
    assert "pkg/low.py:4: low imports high.thing inside a function" in deferred
    assert "sub/inner.py:8: sub.inner imports sub.top" in deferred
    assert "json" not in deferred and "numpy" not in deferred


# --------------------------------------------------------------------------- the patch guard


def _probe(tmp_path, monkeypatch, name: str, source: str):
    """A module ``spectramesh._probe_<name>`` run from a file (the guard reads its source)."""
    import sys
    import types

    import spectramesh

    full = f"spectramesh._probe_{name}"
    path = tmp_path / f"_probe_{name}.py"
    path.write_text(textwrap.dedent(source))
    mod = types.ModuleType(full)
    mod.__file__ = str(path)
    monkeypatch.setitem(sys.modules, full, mod)
    monkeypatch.setattr(spectramesh, f"_probe_{name}", mod, raising=False)
    exec(compile(path.read_text(), str(path), "exec"), vars(mod))
    return mod


def test_the_patch_guard_finds_a_binding_the_patch_misses(tmp_path, monkeypatch):
    import conftest

    a = _probe(tmp_path, monkeypatch, "a", "def f():\n    return 1\nLIMIT = 7\n")
    b = _probe(tmp_path, monkeypatch, "b", """\
        f = None  # set below, as ``from .a import f`` would
        LIMIT = None

        def caller():
            return f() + LIMIT
        """)
    b.f, b.LIMIT = a.f, a.LIMIT
    c = _probe(tmp_path, monkeypatch, "c", """\
        f = None  # a re-export that nothing here calls
        SEVEN = 7  # the same int object as LIMIT, under another name

        def seven():
            return SEVEN
        """)
    c.f = a.f

    monkeypatch.setattr(a, "f", lambda: 2)
    monkeypatch.setattr("spectramesh._probe_a.LIMIT", 8)
    found = conftest._unpatched_callers()
    assert len(found) == 2, found
    assert found[0].startswith("tests/test_architecture.py:")
    assert ("spectramesh._probe_a.f is also bound as spectramesh._probe_b.f, which calls it: "
            "patch there") in found[0]
    assert "spectramesh._probe_b.LIMIT" in found[1]

    monkeypatch.setattr(b, "f", lambda: 2)  # patched where it is called too: clean
    monkeypatch.setattr(b, "LIMIT", 8)
    assert conftest._unpatched_callers() == []
