"""The golden manifest (tests/golden/manifest.json): the codec's streams, decodes and
stream_info, recomputed and compared for equality (bytes, not tolerances).

A failure names the case and the fields that changed. A refactor must keep every byte;
regenerate the manifest (``python tests/golden/record.py``) only with a deliberate change
of the format or behaviour.
"""

from __future__ import annotations

import pytest

from golden import cases

MANIFEST = cases.load_manifest()


def _check(kind: str, name: str, got: dict) -> None:
    expected = MANIFEST[kind].get(name)
    assert expected is not None, f"{kind} {name!r} is not in the manifest: rerun record.py?"
    if cases.dumps(got) != cases.dumps(expected):
        lines = cases.diff(expected, got)
        env = cases.environment()
        note = "" if env == MANIFEST["environment"] else (
            f"\n(recorded with {MANIFEST['environment']}, running with {env})")
        pytest.fail(f"{kind} {name!r} differs from the golden manifest:\n  "
                    + "\n  ".join(lines or ["(formatting only)"]) + note, pytrace=False)


def test_manifest_lists_every_case():
    assert sorted(MANIFEST["encode"]) == sorted(cases.CASE_NAMES)
    assert sorted(MANIFEST["fixtures"]) == sorted(cases.FIXTURE_NAMES)
    assert sorted(MANIFEST["inputs"]) == sorted(cases.ANIMATIONS)


@pytest.mark.parametrize("name", sorted(cases.ANIMATIONS))
def test_input(name):
    """The input animations themselves (synthetic / datasets.refine): when one changes,
    every case on it changes, and the cause is not the codec."""
    _check("inputs", name, cases.compute_input(name))


@pytest.mark.parametrize("name", cases.CASE_NAMES)
def test_encode(name):
    case = cases.CASE_BY_NAME[name]
    _check("inputs", case.anim, cases.compute_input(case.anim))
    _check("encode", name, cases.compute_case(case))


@pytest.mark.parametrize("name", cases.FIXTURE_NAMES)
def test_fixture(name):
    _check("fixtures", name, cases.compute_fixture(name))
