"""One exception hierarchy for spectramesh, with the CLI exit code of each branch.

Exit codes (fixed; scripts depend on them):

=====  ==========================================================
code   meaning
=====  ==========================================================
0      success
1      internal error (a bug: please report it)
2      usage error (bad arguments, output exists without --force)
3      bad input (unreadable or invalid mesh / animation)
4      corrupt or unsupported stream (``.smsh``)
5      environment: out of space, permission denied, read-only file
       system, an input that vanished or cannot be read (I/O error)
6      stream refused by a decoder limit (``--max-memory``,
       ``--max-vertices``; see :mod:`spectramesh.codec.limits`)
=====  ==========================================================
"""

from __future__ import annotations

import errno
import os


class SpectrameshError(Exception):
    """Base class of every error spectramesh raises on purpose."""

    exit_code = 1


class UsageError(SpectrameshError):
    """The caller asked for something that cannot be done as asked."""

    exit_code = 2


class OutputExistsError(UsageError):
    """The output path exists and overwriting was not allowed (``--force``)."""


# --------------------------------------------------------------------------- input


class InputError(SpectrameshError, ValueError):
    """An input mesh or animation is unreadable or invalid."""

    exit_code = 3


class UnreadableFileError(InputError):
    """A file is missing, unreadable, or not of the format its name says."""


class UnsupportedFormatError(InputError):
    """No reader or writer handles this file name."""


class EmptyAnimationError(InputError):
    """The animation has no frames, no vertices or no faces."""


class InconsistentFramesError(InputError):
    """Frames differ in vertex count or face list."""


class FaceIndexError(InputError):
    """A face refers to a vertex index that does not exist."""


class NonFiniteError(InputError):
    """Vertex positions contain NaN or Inf."""


# --------------------------------------------------------------------------- stream


class FormatError(SpectrameshError, ValueError):
    """A ``.smsh`` stream is corrupt, truncated or of an unsupported version.

    Parameters
    ----------
    message : str
        What is wrong.
    section : str, optional
        The section being read when the problem was found.
    offset : int, optional
        The byte offset in the stream where it was found.
    """

    exit_code = 4

    def __init__(self, message: str, *, section: str | None = None, offset: int | None = None):
        where = []
        if section is not None:
            where.append(f"section {section}")
        if offset is not None:
            where.append(f"offset {offset}")
        full = f"{message} ({', '.join(where)})" if where else message
        super().__init__(full)
        self.section = section
        self.offset = offset


class TruncatedStreamError(FormatError):
    """The stream ends before a declared field or section does."""


class BadMagicError(FormatError):
    """The stream does not start with the spectramesh magic bytes."""


class UnsupportedVersionError(FormatError):
    """The stream's format version is not one this decoder reads."""


class ChecksumError(FormatError):
    """A section's CRC-32 does not match its bytes."""


class CorruptStreamError(FormatError):
    """A field holds a value that no valid encoder writes."""


class TrailingBytesError(FormatError):
    """Bytes follow the last section of the stream."""


class DecodeLimitError(FormatError):
    """A stream asks for more than the decoder's limits allow (a decompression bomb, or
    a large animation the caller has to allow explicitly).

    Not a sign of damage: the same stream decodes with raised limits
    (:class:`~spectramesh.codec.limits.DecodeLimits`, ``--max-memory``).
    """

    exit_code = 6


# --------------------------------------------------------------------------- environment


class EnvironmentFault(SpectrameshError, OSError):
    """The system refused an input or output: out of space, permission denied, read-only
    file system, an input that vanished while it was read, an I/O error.

    Not a bug of spectramesh and not bad input: the same command succeeds once the
    environment is fixed. Also an :class:`OSError`, with ``errno``, ``strerror`` and
    ``filename`` set, so callers that handle OSError keep working.

    Parameters
    ----------
    path : path-like
        The file concerned.
    cause : OSError
        What the system said.
    action : str
        ``"read"`` or ``"write"``.
    """

    exit_code = 5

    def __init__(self, path, cause: OSError, action: str = "write"):
        code = cause.errno
        name = errno.errorcode.get(code, "") if code is not None else ""
        why = cause.strerror or str(cause) or type(cause).__name__
        if code == errno.ENOENT and action == "read":
            why = "it vanished while it was being read"
        tail = "; nothing was written" if action == "write" else ""
        OSError.__init__(self, code, why, os.fspath(path))
        self.message = (f"{os.fspath(path)}: cannot {action}: {why[:1].lower()}{why[1:]}"
                        f"{f' ({name})' if name else ''}{tail}")
        self.action = action

    def __str__(self) -> str:
        return self.message

    def __reduce__(self):  # picklable across worker processes, like OSError
        return (_rebuild_fault, (self.filename, self.errno, self.strerror, self.action))


def _rebuild_fault(path, code, why, action):
    return EnvironmentFault(path, OSError(code, why), action)


#: errno values that say the system, not the file's content, stopped a read.
ENVIRONMENT_ERRNOS = frozenset(getattr(errno, name) for name in (
    "EACCES", "EPERM", "ENOENT", "EIO", "ENOSPC", "EDQUOT", "EROFS", "ESTALE", "ENXIO",
    "ENODEV", "EMFILE", "ENFILE", "ETIMEDOUT", "ENOTDIR", "ELOOP", "ENAMETOOLONG", "EBUSY",
    "ETXTBSY", "EFBIG", "ENOMEM", "ECONNRESET", "EHOSTDOWN", "ENOLINK", "EREMOTEIO",
    "ENOTCONN", "EAGAIN", "EINTR") if hasattr(errno, name))


def fault_from_oserror(path, exc: OSError, action: str) -> SpectrameshError:
    """Return the spectramesh error for ``exc``, met reading or writing ``path``.

    A folder where a file is expected is a usage (write) or input (read) error. Writing,
    everything else the system refuses is an :class:`EnvironmentFault`; reading, only
    the errno values of :data:`ENVIRONMENT_ERRNOS` are (permission denied, an I/O error,
    a file that vanished, ...): others (a seek to a damaged offset: EINVAL) come from the
    file's content and are an :class:`UnreadableFileError`.
    """
    if isinstance(exc, SpectrameshError):
        return exc
    if exc.errno == errno.EISDIR:
        return (UnreadableFileError if action == "read" else UsageError)(
            f"{os.fspath(path)}: is a folder, not a file")
    if action == "read" and exc.errno not in ENVIRONMENT_ERRNOS:
        why = exc.strerror or str(exc) or type(exc).__name__
        return UnreadableFileError(f"{os.fspath(path)}: damaged or not readable ({why})")
    return EnvironmentFault(path, exc, action)
