"""Write outputs so that a failed, interrupted or killed run leaves nothing behind.

The output is written only once it is ready (after the encode or decode), to a file that
gets the target's name only when it is complete and on disk:

- **unnamed** (``unnamed=True``, Linux, file systems with ``O_TMPFILE``: ext4, XFS,
  Btrfs, tmpfs): the file has no name at all while it is written and is linked into
  place at the end, so even ``kill -9`` or a power cut leaves nothing in the folder;
- otherwise a hidden temporary name beside the target (``.NAME.xxxx.tmp.SUFFIX``),
  removed on every failure the process lives through (an exception, Ctrl-C, SIGTERM
  via the CLI); only a kill during the write itself can leave it.

Without ``force`` the final name is given with ``link(2)``, which fails if the name
exists: an output that appeared meanwhile is never clobbered. What the system refuses
(out of space, permission denied, read-only file system) becomes an
:class:`~spectramesh.errors.EnvironmentFault` naming the target, after the partial output
is removed; an existing output is then unchanged.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ..errors import EnvironmentFault, OutputExistsError, UsageError, fault_from_oserror

#: Where /proc exposes open files: an unnamed file is linked into place through it.
_PROC_FD = Path("/proc/self/fd")


def _fsync_fd(fd: int) -> None:
    os.fsync(fd)


def _fsync_dir(path: Path) -> None:
    """Make a rename durable (POSIX); a no-op where folders cannot be opened."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def check_output(path: str | os.PathLike, *, force: bool = False,
                 directory: bool = False) -> Path:
    """Refuse now, before minutes of work, an output that could not be written.

    Checks that the target does not exist (unless ``force``) and is not a folder (unless
    ``directory``: an OBJ sequence), that its folder exists, and that the folder is
    writable and not on a read-only file system. Creates nothing.

    Returns
    -------
    Path
        The folder the output goes to.

    Raises
    ------
    OutputExistsError, UsageError, EnvironmentFault
    """
    target = Path(path)
    if target.exists() and not force:
        raise OutputExistsError(f"{target} exists; use --force (force=True) to overwrite it")
    if target.is_dir() and not directory:
        raise UsageError(f"{target} is a folder")
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"output folder {parent} does not exist")
    try:
        ro = bool(os.statvfs(parent).f_flag & os.ST_RDONLY)
    except (OSError, AttributeError):  # not POSIX
        ro = False
    if ro:
        raise EnvironmentFault(target, OSError(errno.EROFS, os.strerror(errno.EROFS)))
    if hasattr(os, "geteuid") and not os.access(parent, os.W_OK | os.X_OK):
        raise EnvironmentFault(target, OSError(errno.EACCES, os.strerror(errno.EACCES)))
    return parent


def _open_unnamed(parent: Path) -> int | None:
    """An ``O_TMPFILE`` descriptor in ``parent``, or None where that is not supported."""
    flag = getattr(os, "O_TMPFILE", None)
    if flag is None or not _PROC_FD.is_dir():
        return None
    try:
        return os.open(parent, flag | os.O_RDWR | getattr(os, "O_CLOEXEC", 0),
                       0o666 & ~_umask())
    except OSError as exc:
        # Not supported by this kernel or file system (NFS, FAT, overlay, ...): fall back.
        if exc.errno in (errno.EOPNOTSUPP, errno.EISDIR, errno.EINVAL, errno.ENOENT,
                         errno.ENOTSUP, errno.ENOSYS):
            return None
        raise


def _link_fd(fd: int, name: Path) -> None:
    """``linkat(AT_FDCWD, "/proc/self/fd/N", AT_FDCWD, name, AT_SYMLINK_FOLLOW)``.

    (``os.link`` without a ``dir_fd`` calls ``link(2)``, which does not follow the
    magic link; a ``src_dir_fd`` makes it call ``linkat``.)
    """
    proc = os.open(_PROC_FD, os.O_RDONLY)
    try:
        os.link(str(fd), name, src_dir_fd=proc, follow_symlinks=True)
    finally:
        os.close(proc)


def _link_unnamed(fd: int, target: Path, force: bool) -> None:
    """Give the unnamed file ``fd`` the name ``target`` (never clobbering without force)."""
    if not force:
        try:
            _link_fd(fd, target)
        except FileExistsError:
            raise OutputExistsError(f"{target} appeared while it was being written; "
                                    "use --force (force=True) to overwrite it") from None
        return
    # link(2) cannot replace: link to a fresh hidden name, then rename over the target
    # (the name exists for the microseconds between the two calls).
    for _ in range(100):
        tmp = target.with_name(f".{target.name}.{os.urandom(6).hex()}.tmp")
        try:
            _link_fd(fd, tmp)
            break
        except FileExistsError:
            continue
    else:  # pragma: no cover - 100 collisions of 48 random bits
        raise OSError(errno.EEXIST, "no free temporary name", str(target))
    try:
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def _link_new(tmp: Path, target: Path) -> None:
    """Give ``tmp`` the name ``target`` only if that name is still free, then drop ``tmp``."""
    try:
        os.link(tmp, target)
    except FileExistsError:
        raise OutputExistsError(f"{target} appeared while it was being written; "
                                "use --force (force=True) to overwrite it") from None
    except OSError as exc:  # no hard links here (some network or FAT file systems)
        if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EIO):
            raise
        if target.exists():
            raise OutputExistsError(f"{target} exists; use --force (force=True) to "
                                    "overwrite it") from None
        os.replace(tmp, target)
        return
    tmp.unlink()


def _replace_folder(tmp: Path, target: Path, parent: Path, force: bool) -> None:
    if target.exists():
        if not force:  # it appeared while we were writing: never clobber it
            raise OutputExistsError(f"{target} appeared while it was being written; "
                                    "use --force (force=True) to overwrite it")
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=parent))
        old.rmdir()
        target.rename(old)
        tmp.rename(target)
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(target)


@contextlib.contextmanager
def atomic_path(
    path: str | os.PathLike, *, force: bool = False, directory: bool = False,
    unnamed: bool = False,
) -> Iterator[Path]:
    """Yield a temporary path for the output; give it the name ``path`` when the block
    succeeds, remove it when the block fails.

    Enter this only when the output is ready to be written (the temporary file is
    created on entry).

    Parameters
    ----------
    path : path-like
        The final output path.
    force : bool
        Replace an existing output.
    directory : bool
        The output is a folder (an OBJ sequence); the temporary path is an empty folder.
    unnamed : bool
        The writer opens the yielded path and writes bytes, whatever its name (it does
        not choose an encoding by the suffix nor create files beside it): then an
        ``O_TMPFILE`` file is used where supported, reached as ``/proc/self/fd/N``.

    Raises
    ------
    OutputExistsError, UsageError
        As :func:`check_output`, or when the target appeared meanwhile.
    EnvironmentFault
        The system refused (out of space, permission denied, ...); nothing is left.
    """
    target = Path(path)
    parent = check_output(target, force=force, directory=directory)
    fd = None
    tmp = None
    try:
        if unnamed and not directory:
            fd = _open_unnamed(parent)
        if fd is not None:
            tmp = _PROC_FD / str(fd)
        elif directory:
            tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent))
        else:
            tmp = _named_temp(target, parent)
        yield tmp
        if fd is not None:
            _fsync_fd(fd)  # the bytes reach the disk before the name does
            try:
                _link_unnamed(fd, target, force)
            except OSError as exc:
                if exc.errno not in _NO_LINK:
                    raise
                # This system cannot link an unnamed file (no /proc magic links, ...):
                # copy it to a temporary name and go on as without O_TMPFILE.
                tmp = _named_temp(target, parent)
                _copy_fd(fd, tmp)
                os.close(fd)
                fd = None
                _finish_named(tmp, target, parent, force, directory)
        else:
            _finish_named(tmp, target, parent, force, directory)
        tmp = None
        _fsync_dir(parent)
    except OSError as exc:
        _discard(tmp, fd)
        fd = None
        raise fault_from_oserror(target, exc, "write") from exc
    except BaseException:
        # Any failure, KeyboardInterrupt included: drop the partial output.
        _discard(tmp, fd)
        fd = None
        raise
    finally:
        if fd is not None:
            os.close(fd)


#: errno values of a link through /proc that this system or file system does not allow
#: (a /proc mounted with hidepid, a sandbox): the copy that follows reports a real refusal
_NO_LINK = {errno.EXDEV, errno.EPERM, errno.EACCES, errno.ENOENT, errno.EOPNOTSUPP,
            errno.ENOSYS, errno.EINVAL, errno.EMLINK}


def _named_temp(target: Path, parent: Path) -> Path:
    # Keep the target's suffixes: some writers (USD, glTF) choose the encoding by them.
    suffix = ".tmp" + "".join(target.suffixes[-2:])
    tfd, name = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=suffix, dir=parent)
    os.close(tfd)
    return Path(name)


def _copy_fd(fd: int, dest: Path) -> None:
    with open(dest, "wb") as out:
        pos = 0
        while chunk := os.pread(fd, 1 << 20, pos):
            out.write(chunk)
            pos += len(chunk)


def _finish_named(tmp: Path, target: Path, parent: Path, force: bool, directory: bool) -> None:
    """Give the complete temporary file or folder ``tmp`` the name ``target``."""
    # mkstemp/mkdtemp create private files; give the output the usual permissions.
    os.chmod(tmp, (0o777 if directory else 0o666) & ~_umask())
    if directory:
        _replace_folder(tmp, target, parent, force)
        return
    if target.is_dir():
        raise UsageError(f"{target} is a folder")
    with open(tmp, "rb+") as fh:
        _fsync_fd(fh.fileno())  # the bytes reach the disk before the name does
    if force:
        os.replace(tmp, target)
    else:
        _link_new(tmp, target)


def _discard(tmp: Path | None, fd: int | None) -> None:
    """Remove a partial output (an unnamed one vanishes when its descriptor closes)."""
    if fd is not None:
        with contextlib.suppress(OSError):
            os.close(fd)
    if tmp is None or tmp.parent == _PROC_FD:
        return
    if tmp.is_dir():
        shutil.rmtree(tmp, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            tmp.unlink()


def write_bytes(path: str | os.PathLike, data: bytes, *, force: bool = False) -> None:
    """Write ``data`` to ``path`` atomically (see the module notes): an unnamed file
    linked into place where supported, else a temporary name renamed."""
    with atomic_path(path, force=force, unnamed=True) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
