"""Shared test fixtures: the real sequences of ../shared/data, skipped cleanly when absent;
the guard that module patches reach the code they mean to change."""

from __future__ import annotations

import os
import sys
import types
import unittest.mock
from functools import cache
from pathlib import Path
from pkgutil import resolve_name

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SPECTRAMESH_DATA", ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ../shared/data; the test is skipped when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real sequences not available ({SHARED_DATA} absent)")
    return SHARED_DATA


def shared_file(rel: str) -> Path:
    """Path of one file of ../shared/data, or skip the test when it is absent."""
    p = SHARED_DATA / rel
    if not p.exists():
        pytest.skip(f"{p} absent")
    return p


# --------------------------------------------------------------------------- patch guard
# A test that patches ``spectramesh.a.f`` (monkeypatch.setattr, unittest.mock.patch) changes
# only that binding: code in ``spectramesh.b`` that did ``from .a import f`` still calls
# the original, and the patch silently stops mattering when ``f``'s caller moves. After
# each passing test, the guard looks, for every original object a test replaced in a
# spectramesh module, for another global binding of the same object in a spectramesh
# module whose functions use that name (a global or attribute in their code), which the
# test left alone, and fails the test naming it (all of spectramesh is imported the first
# time a test patches it, so the answer does not depend on the tests run before). Scalars
# (numbers, strings, modules) count only under the same name. Re-exports that no code of
# their module uses (a package's ``__init__``) are fine. A test that means to patch one
# module's callers only says so with ``@pytest.mark.patch_local``.

_PACKAGE = "spectramesh"
_TESTS = str(Path(__file__).resolve().parent)
_MISSING = object()
_SCALARS = (int, float, complex, str, bytes, bool, type(None), tuple, frozenset,
            types.ModuleType)
#: During a test: [(module name, attribute, original, "test_x.py:12")]; None outside.
_patches: list[tuple[str, str, object, str]] | None = None
#: During a test: every (module name, attribute) of spectramesh it patched.
_patched: set[tuple[str, str]] = set()


def _ours(name: str) -> bool:
    return name == _PACKAGE or name.startswith(_PACKAGE + ".")


def _caller() -> str:
    """``tests/test_x.py:12``: the test line that patched (the first frame in a test file)."""
    f = sys._getframe(2)
    while f is not None:
        path = f.f_code.co_filename
        if path.startswith(_TESTS) and not path.endswith("conftest.py"):
            return f"{Path(path).relative_to(ROOT)}:{f.f_lineno}"
        f = f.f_back
    return "?"


def _remember(target, name, original=_MISSING) -> None:
    if _patches is None or not isinstance(target, types.ModuleType) or not isinstance(name, str):
        return
    module = target.__name__
    if not _ours(module):
        return
    _load_package()  # before the patch: a module imported under it would bind the fake
    _patched.add((module, name))
    if original is _MISSING:
        original = vars(target).get(name, _MISSING)
    if original is not _MISSING:
        _patches.append((module, name, original, _caller()))


@cache
def _names_used(path: str | None) -> frozenset[str]:
    """Names the functions of a module look up (globals and attributes), from its source."""
    try:
        code = compile(Path(path).read_bytes(), path, "exec")
    except (OSError, TypeError, SyntaxError, ValueError):
        return frozenset()
    names, todo = set(), [code]
    while todo:
        c = todo.pop()
        if c.co_flags & 0x1:  # CO_OPTIMIZED: a function's body, not module or class code
            names.update(c.co_names)
        todo.extend(k for k in c.co_consts if isinstance(k, types.CodeType))
    return frozenset(names)


@cache
def _load_package() -> None:
    """Import every module of spectramesh once (but ``__main__`` modules and the Blender
    add-on), so that what the guard finds does not depend on which tests ran before; the
    first time a test patches a spectramesh module, before the patch."""
    import importlib

    root = Path(importlib.import_module(_PACKAGE).__file__).parent
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__main__" or parts[:2] == ["blender", "addon"]:
            continue
        try:
            importlib.import_module(".".join([_PACKAGE, *parts[:-1 if parts[-1] == "__init__"
                                                           else None]]))
        except Exception:  # an optional dependency missing: its modules have no callers
            pass


def _unpatched_callers() -> list[str]:
    found = []
    for module, name, original, where in _patches or ():
        scalar = isinstance(original, _SCALARS)
        for other, mod in list(sys.modules.items()):
            if not _ours(other) or mod is None:
                continue
            for binding, value in list(vars(mod).items()):
                if (value is original and (binding == name or not scalar)
                        and (other, binding) not in _patched
                        and binding in _names_used(getattr(mod, "__file__", None))):
                    found.append(f"{where}: {module}.{name} is also bound as {other}.{binding}, "
                                 f"which calls it: patch there")
    return found


_real_setattr = pytest.MonkeyPatch.setattr
_real_enter = unittest.mock._patch.__enter__


def _guarded_setattr(self, target, name, value=_MISSING, raising=True):
    if value is _MISSING:  # setattr("spectramesh.a.f", value)
        if isinstance(target, str) and "." in target:
            owner, attr = target.rsplit(".", 1)
            try:
                _remember(resolve_name(owner), attr)
            except Exception:  # the real setattr says why
                pass
        return _real_setattr(self, target, name, raising=raising)
    _remember(target, name)
    return _real_setattr(self, target, name, value, raising=raising)


def _guarded_enter(self):
    if _patches is not None:
        try:
            target = self.getter()
        except Exception:  # the real patch says why
            target = None
        if isinstance(target, types.ModuleType) and _ours(target.__name__):
            _load_package()  # before the patch, as in _remember
    result = _real_enter(self)
    original = self.temp_original
    _remember(self.target, self.attribute,
              _MISSING if original is unittest.mock.DEFAULT else original)
    return result


pytest.MonkeyPatch.setattr = _guarded_setattr
unittest.mock._patch.__enter__ = _guarded_enter


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "patch_local: the test patches a spectramesh module's binding on purpose "
        "without its other bindings (the patch guard of conftest.py lets it be)")


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    global _patches
    _patches = []
    _patched.clear()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    result = yield  # a failing test fails as it is
    if item.get_closest_marker("patch_local") is None:
        found = _unpatched_callers()
        if found:
            pytest.fail("a patch does not reach every caller of what it replaces:\n  "
                        + "\n  ".join(dict.fromkeys(found)), pytrace=False)
    return result


def pytest_runtest_teardown(item):
    global _patches
    _patches = None
