"""Write tests/golden/manifest.json: the golden manifest of the codec's behaviour.

    python tests/golden/record.py            # rewrite the manifest
    python tests/golden/record.py --check    # compare only, write nothing (exit 1 if it differs)

The manifest holds, for each case of ``cases.py``, the sha256 of the stream ``encode()``
writes, the digests of what ``decode()`` (and random access) gives back and the canonical
JSON of ``stream_info()``, and the same for the frozen streams of tests/fixtures.
``tests/test_golden.py`` recomputes all of it and asks for equality, not closeness.

When to rerun: ONLY on a deliberate change of the format or of the codec's behaviour
(a new default, a better rate control, a different coder), in the commit that makes the
change and says why. Never to make test_golden pass after a refactor: a refactor (moving
modules, renaming, splitting files) must keep every byte, so a difference after one is a
bug to find, not a manifest to refresh. If only imports moved, update the import lines
at the top of ``cases.py`` instead. Run it twice: the two manifests must be identical.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/, as pytest has it

from golden import cases  # noqa: E402


def main(argv: list[str]) -> int:
    check = "--check" in argv
    t0 = time.perf_counter()
    text = cases.manifest_text(cases.record())
    took = time.perf_counter() - t0
    if check:
        old = cases.MANIFEST.read_text() if cases.MANIFEST.exists() else ""
        same = old == text
        print(f"{cases.MANIFEST}: {'identical' if same else 'DIFFERS'} ({took:.1f} s)")
        return 0 if same else 1
    cases.MANIFEST.write_text(text)
    print(f"wrote {cases.MANIFEST} ({len(cases.CASES)} encode cases, "
          f"{len(cases.FIXTURE_NAMES)} frozen streams, {took:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
