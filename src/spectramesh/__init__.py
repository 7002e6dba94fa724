"""spectramesh: an animated-mesh codec by local spectral analysis and deformation transfer."""

from __future__ import annotations

from ._version import __version__
from .animation import Animation
from .errors import FormatError, InputError, SpectrameshError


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
