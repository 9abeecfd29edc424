"""Writing files so that a crash or a full disk never leaves a partial one, and never through a
symbolic link planted inside an output directory.

The bottom of the package: agents use it for model files, experiments for run CSVs and
manifests. A file is written to a temporary file in the same folder, flushed to disk (fsync)
and moved over the target with ``os.replace``, which is atomic on POSIX and Windows: a reader
sees the old file or the new one, never a mix.

Inside an output directory (``inside=DIR``), no symbolic link is followed: every folder from
``DIR`` down is opened with ``O_NOFOLLOW`` relative to its parent's descriptor, and a target
that is a link is refused with :class:`LinkRefused`, so a link planted there can never send a
write elsewhere. ``DIR`` itself may be a link: it is the path the user gave.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

__all__ = [
    "LinkRefused",
    "atomic_stream",
    "atomic_write",
    "check_no_link",
    "is_own_temporary",
    "open_no_follow",
    "remove_orphaned_temporaries",
]

#: Temporary files are named ``.tmp-<target>.<8 random characters>.flfalcon-tmp``: a folder's
#: leftovers from a killed process can be told from anything else (a user's own ``.tmp-*``).
TMP_PREFIX = ".tmp-"
TMP_SUFFIX = ".flfalcon-tmp"
_TMP_CHARACTERS = "abcdefghijklmnopqrstuvwxyz0123456789_"
_OWN_TEMPORARY = re.compile(r"^\.tmp-.+\.[a-z0-9_]{8}\.flfalcon-tmp$")

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_DIRECTORY = getattr(os, "O_DIRECTORY", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
#: Folders opened by descriptor, relative to their parent's (POSIX); elsewhere, by path with
#: an ``lstat`` check of every part first.
_BY_DESCRIPTOR = os.open in os.supports_dir_fd and os.replace in os.supports_dir_fd


class LinkRefused(OSError):
    """A file or folder inside an output directory is a symbolic link, which is never followed.

    An ``OSError`` (``ELOOP``) naming the link, so the command line reports it as one line.
    """

    def __init__(self, path: str | Path) -> None:
        super().__init__(
            errno.ELOOP,
            "is a symbolic link, and flfalcon never writes through a link inside an output "
            "directory; remove it, or choose another --out",
            str(path),
        )


def is_own_temporary(name: str) -> bool:
    """Whether a file name is one of :func:`atomic_write`'s temporary files."""
    return _OWN_TEMPORARY.match(name) is not None


def _is_link(name: str | Path, dir_fd: int | None = None) -> bool:
    try:
        return stat.S_ISLNK(os.stat(name, dir_fd=dir_fd, follow_symlinks=False).st_mode)
    except FileNotFoundError:
        return False


def check_no_link(inside: str | Path, path: str | Path) -> None:
    """Raise :class:`LinkRefused` if ``path``, or any folder between ``inside`` and it, is a link.

    ``path`` need not exist; ``inside`` itself may be a link.
    """
    inside, path = Path(inside), Path(path)
    current = inside
    for part in path.relative_to(inside).parts:
        current = current / part
        if _is_link(current):
            raise LinkRefused(current)


def _open_folder(inside: Path, parts: tuple[str, ...], make: bool) -> int:
    """A descriptor of ``inside/parts...``, made if ``make``, following no link below ``inside``."""
    fd = os.open(inside, os.O_RDONLY | _DIRECTORY | _CLOEXEC)
    current = inside
    try:
        for part in parts:
            current = current / part
            if make:
                with contextlib.suppress(FileExistsError):
                    os.mkdir(part, dir_fd=fd)
            try:
                child = os.open(part, os.O_RDONLY | _DIRECTORY | _NOFOLLOW | _CLOEXEC, dir_fd=fd)
            except OSError as error:
                if _is_link(part, dir_fd=fd):
                    raise LinkRefused(current) from None
                raise OSError(error.errno, error.strerror, str(current)) from None
            os.close(fd)
            fd = child
    except BaseException:
        os.close(fd)
        raise
    return fd


def open_no_follow(inside: str | Path, path: str | Path, flags: int, mode: int = 0o666) -> int:
    """``os.open(path, flags | O_NOFOLLOW)``, following no link between ``inside`` and ``path``.

    Folders are made as needed when ``flags`` has ``O_CREAT``. A link is refused with
    :class:`LinkRefused`.
    """
    inside, path = Path(inside), Path(path)
    parts = path.relative_to(inside).parts
    if not _BY_DESCRIPTOR:  # pragma: no cover - Windows
        check_no_link(inside, path)
        if flags & os.O_CREAT:
            path.parent.mkdir(parents=True, exist_ok=True)
        return os.open(path, flags, mode)
    folder = _open_folder(inside, parts[:-1], make=bool(flags & os.O_CREAT))
    try:
        return os.open(parts[-1], flags | _NOFOLLOW | _CLOEXEC, mode, dir_fd=folder)
    except OSError as error:
        if _is_link(parts[-1], dir_fd=folder):
            raise LinkRefused(path) from None
        raise OSError(error.errno, error.strerror, str(path)) from None
    finally:
        os.close(folder)


def _temporary_in(folder_fd: int | None, folder: Path, name: str) -> tuple[int, str]:
    """A new, empty temporary file for ``name`` in ``folder`` (``O_EXCL``: never a link)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC | getattr(os, "O_BINARY", 0)
    for _ in range(100):
        random = "".join(secrets.choice(_TMP_CHARACTERS) for _ in range(8))
        tmp = f"{TMP_PREFIX}{name}.{random}{TMP_SUFFIX}"
        try:
            if folder_fd is None:
                return os.open(folder / tmp, flags, 0o666), tmp
            return os.open(tmp, flags, 0o666, dir_fd=folder_fd), tmp
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free temporary file name", str(folder / name))


@contextlib.contextmanager
def _replacing(path: Path, make_parents: bool, inside: Path | None) -> Iterator[BinaryIO]:
    """A temporary file beside ``path``, fsynced and moved over it when the block ends.

    If the block (or the move) raises, the temporary file is removed and the error goes on.
    The file gets the usual permissions (``0o666`` less the umask).
    """
    folder_fd = None
    if inside is not None:
        parts = path.relative_to(inside).parts
        if _BY_DESCRIPTOR:
            folder_fd = _open_folder(inside, parts[:-1], make=True)
        else:  # pragma: no cover - Windows
            check_no_link(inside, path)
            path.parent.mkdir(parents=True, exist_ok=True)
    elif make_parents:
        path.parent.mkdir(parents=True, exist_ok=True)
    try:
        if inside is not None and _is_link(path.name if folder_fd is not None else path, folder_fd):
            raise LinkRefused(path)
        try:
            fd, tmp = _temporary_in(folder_fd, path.parent, path.name)
        except OSError as error:
            raise OSError(error.errno, error.strerror or str(error), str(path)) from error
        where = {} if folder_fd is None else {"src_dir_fd": folder_fd, "dst_dir_fd": folder_fd}
        source = tmp if folder_fd is not None else str(path.parent / tmp)
        target = path.name if folder_fd is not None else str(path)
        try:
            with os.fdopen(fd, "wb") as handle:
                yield handle
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(source, target, **where)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(source, dir_fd=folder_fd)
            raise
        _fsync_dir(path.parent, folder_fd)
    finally:
        if folder_fd is not None:
            os.close(folder_fd)


def _fsync_dir(folder: Path, folder_fd: int | None) -> None:
    # Makes the rename itself durable; not possible (nor needed) on every platform.
    with contextlib.suppress(OSError):
        if folder_fd is not None:
            os.fsync(folder_fd)
            return
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write(
    path: str | Path,
    data: bytes | str,
    *,
    make_parents: bool = True,
    inside: str | Path | None = None,
) -> None:
    """Write ``data`` to ``path`` atomically: temp file in the same folder, fsync, os.replace.

    An ``OSError`` (a full disk, a missing folder when ``make_parents`` is false) is raised again
    naming ``path``, and the temporary file is removed: an older ``path`` is kept as it was.
    With ``inside`` (an output directory holding ``path``), folders are made as needed and no
    link below ``inside`` is followed: a link is refused with :class:`LinkRefused`.
    """
    path = Path(path)
    if isinstance(data, str):
        data = data.encode("utf-8")
    try:
        with _replacing(path, make_parents, None if inside is None else Path(inside)) as handle:
            handle.write(data)
    except LinkRefused:
        raise
    except OSError as error:  # e.g. a full disk: say which file it was
        raise OSError(error.errno, error.strerror or str(error), str(path)) from error


@contextlib.contextmanager
def atomic_stream(path: str | Path) -> Iterator[BinaryIO]:
    """A binary file that becomes ``path`` when the block ends, atomically as :func:`atomic_write`.

    For output written piece by piece because it is too large to hold in memory (``flfalcon
    play``'s GIF). If the block raises, the temporary file is removed and ``path`` is left as
    it was; an ``OSError`` that names no file is raised again naming ``path``. While the block
    runs, the temporary file holds an exclusive ``flock`` (POSIX), so that
    :func:`remove_orphaned_temporaries` can tell it from one a killed process left.
    """
    path = Path(path)
    try:
        with _replacing(path, make_parents=True, inside=None) as handle:
            _lock(handle.fileno())
            yield handle
    except OSError as error:
        if error.filename is None:
            raise OSError(error.errno, error.strerror or str(error), str(path)) from error
        raise


def _lock(fd: int, blocking: bool = True) -> bool:
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
    except OSError:
        return False
    return True


def remove_orphaned_temporaries(path: str | Path) -> list[Path]:
    """Delete the temporary files of :func:`atomic_stream` for ``path`` that no process holds.

    A process killed while it streamed (SIGKILL, a crash) leaves its temporary file beside
    ``path``; one still being written is locked by its writer and kept. Only names of
    ``path``'s own temporaries are touched. Returns the files removed. (Without ``flock``, on
    Windows, nothing is removed.)
    """
    path = Path(path)
    folder = path.parent
    pattern = re.compile(
        rf"^{re.escape(TMP_PREFIX + path.name)}\.[a-z0-9_]{{8}}{re.escape(TMP_SUFFIX)}$"
    )
    removed = []
    try:
        import fcntl  # noqa: F401 - only where a holder can be told apart
    except ImportError:  # pragma: no cover - Windows
        return removed
    try:
        names = [n for n in os.listdir(folder if str(folder) else ".") if pattern.match(n)]
    except OSError:
        return removed
    for name in names:
        candidate = folder / name
        try:
            fd = os.open(candidate, os.O_RDONLY | _NOFOLLOW | _CLOEXEC)
        except OSError:
            continue
        try:
            if stat.S_ISREG(os.fstat(fd).st_mode) and _lock(fd, blocking=False):
                os.unlink(candidate)
                removed.append(candidate)
        except OSError:
            pass
        finally:
            os.close(fd)
    return removed
