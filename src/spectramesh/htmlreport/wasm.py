"""The in-page decoder: libsmsh built to WebAssembly (``make web``), inlined in the report.

``make web`` writes ``web/dist/smsh.mjs`` (emscripten's ES module) and ``smsh.wasm``, and
copies both into this package's ``assets/wasm/`` (git-ignored: package data of a wheel
built after ``make web``). :func:`find_decoder` looks there, then in the ``web/dist`` of
the source checkout this package runs from; where neither holds them, the report embeds
the Python-decoded positions instead, and says so.

The page cannot import an ES module from inline text without a URL to resolve it against,
so :func:`classic_script` turns emscripten's module into a classic script that defines
``createSmsh``: the page runs it in a Worker made from a Blob URL, or on the main thread.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

#: Where ``make web`` copies the decoder inside the package.
ASSET_DIR = Path(__file__).resolve().parent / "assets" / "wasm"
GLUE, BINARY = "smsh.mjs", "smsh.wasm"
#: What emscripten's module (MODULARIZE, EXPORT_ES6, EXPORT_NAME=createSmsh) ends with.
_EXPORT = "export default createSmsh;"
#: A base for the module's ``import.meta.url``: the page gives the binary itself
#: (``wasmBinary``) and a ``locateFile``, so nothing is ever fetched from it.
_BASE = '"file:///spectramesh-report/smsh.mjs"'


class DecoderShapeError(ValueError):
    """The emscripten module is not of the shape :func:`classic_script` knows."""


@dataclass(frozen=True)
class PageDecoder:
    """The decoder to inline: ``script`` defines ``createSmsh``; ``wasm`` is its binary."""

    script: str
    wasm: bytes
    source: Path  # the folder it was read from

    @property
    def nbytes(self) -> int:
        """Bytes of the script (UTF-8) and the binary together."""
        return len(self.script.encode("utf-8")) + len(self.wasm)


def decoder_dirs() -> list[Path]:
    """The folders searched for ``smsh.mjs`` and ``smsh.wasm``, in order."""
    dirs = [ASSET_DIR]
    root = Path(__file__).resolve().parents[3]  # src/spectramesh/htmlreport/wasm.py
    if (root / "native" / "include" / "smsh.h").is_file():  # a source checkout
        dirs.append(root / "web" / "dist")
    return dirs


def classic_script(module_text: str) -> str:
    """Return emscripten's ES module as a classic script defining ``createSmsh``.

    Raises
    ------
    DecoderShapeError
        When the text is not the module ``make web`` builds (no ``createSmsh``, not one
        default export).
    """
    if module_text.count(_EXPORT) != 1 or "var createSmsh" not in module_text:
        raise DecoderShapeError("not the ES module of `make web` (no `var createSmsh` and "
                                f"one `{_EXPORT}`)")
    text = module_text.replace(_EXPORT, "").replace("import.meta.url", _BASE)
    if "import.meta" in text or "\nimport " in text or "\nexport " in text:
        raise DecoderShapeError("the ES module of `make web` has other imports or exports")
    return text


def find_decoder() -> tuple[PageDecoder | None, str]:
    """Return ``(decoder, why)``: the first complete pair of :func:`decoder_dirs`, or
    ``None`` and the reason (for the warning and the page's note)."""
    reasons = []
    for d in decoder_dirs():
        glue, binary = d / GLUE, d / BINARY
        if not (glue.is_file() and binary.is_file()):
            reasons.append(f"{d} has no {GLUE} and {BINARY}")
            continue
        try:
            script = classic_script(glue.read_text(encoding="utf-8"))
            wasm = binary.read_bytes()
        except (OSError, UnicodeDecodeError, DecoderShapeError) as exc:
            reasons.append(f"{glue}: {exc}")
            continue
        if wasm[:4] != b"\0asm":
            reasons.append(f"{binary}: not a WebAssembly binary")
            continue
        return PageDecoder(script, wasm, d), ""
    return None, "; ".join(reasons)
