"""spectramesh: an animated-mesh codec by local spectral analysis and deformation transfer."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ._version import __version__
from .errors import FormatError, InputError, SpectrameshError

if TYPE_CHECKING:
    from .animation import Animation


def __getattr__(name: str):
    """``spectramesh.Animation`` on first use: ``import spectramesh`` (and so the command
    line's ``--version`` and ``--help``) loads no numpy."""
    if name == "Animation":
        from .animation import Animation  # defers numpy until an animation is made

        globals()["Animation"] = Animation
        return Animation
    raise AttributeError(f"module 'spectramesh' has no attribute {name!r}")


def encode(animation, **params) -> bytes:
    """Compress an :class:`Animation`; see :func:`spectramesh.codec.encode`."""
    # `import spectramesh` (and the command line's start-up) stays light:
    from .codec import encode as _encode  # defers the codec (numpy/scipy)

    return _encode(animation, **params)


def decode(data, **options) -> Animation:
    """Decompress a ``.smsh`` stream; see :func:`spectramesh.codec.decode`."""
    from .codec import decode as _decode  # defers the codec (numpy/scipy), as encode does

    return _decode(data, **options)


def report(original, stream, output, **options):
    """Write the HTML report of a stream; see :func:`spectramesh.htmlreport.report`."""
    from .htmlreport import report as _report  # defers the report (the codec, scipy)

    return _report(original, stream, output, **options)


__all__ = ["Animation", "FormatError", "InputError", "SpectrameshError", "__version__",
           "decode", "encode", "report"]
