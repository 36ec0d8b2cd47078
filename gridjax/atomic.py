"""Atomic file replacement: a reader sees the old file or the new one, never half.

One mechanism for every file gridjax writes (meshes in :mod:`gridjax.io`,
checkpoints in :mod:`gridjax.solvers.checkpoint`): the writer writes into a
fresh temporary folder next to the target, ``.gridjax-<pid>-<random>.tmp``
(short whatever the file name's length; the pid says whether its writer still
runs), under the target's own file name so that side files (XDMF's ``.h5``)
get their final names; the files are fsynced and moved with ``os.replace``,
the main file last.  A writer killed mid-write (SIGKILL) leaves its folder
behind; the next write into the same directory removes it.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from typing import Callable

from .errors import GridError

__all__ = ["atomic_write", "stale_temporaries", "TMP_PREFIX", "TMP_SUFFIX", "STALE_SECONDS"]

TMP_PREFIX, TMP_SUFFIX = ".gridjax-", ".tmp"
#: a leftover folder of a process on another host (same pid space unknown) is
#: removed once it is this old
STALE_SECONDS = 24 * 3600


def fsync(path, directory=False):
    """fsync a file (or a directory's entries); silently skipped where the
    platform cannot."""
    try:
        fd = os.open(path, os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0))
    except OSError:  # pragma: no cover - platform dependent
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def stale_temporaries(directory) -> list[str]:
    """Temporary folders of :func:`atomic_write` in ``directory`` whose writer is
    gone (killed mid-write): its pid no longer runs, or the folder is older than
    :data:`STALE_SECONDS`."""
    now = time.time()
    try:
        names = os.listdir(directory)
    except OSError:
        return []
    out = []
    for name in names:
        if not (name.startswith(TMP_PREFIX) and name.endswith(TMP_SUFFIX)):
            continue
        full = os.path.join(directory, name)
        pid = name[len(TMP_PREFIX):].split("-", 1)[0]
        try:
            old = now - os.lstat(full).st_mtime > STALE_SECONDS
        except OSError:
            continue
        alive = True
        if pid.isdigit() and int(pid) != os.getpid():
            try:
                os.kill(int(pid), 0)
            except ProcessLookupError:
                alive = False
            except OSError:          # exists, owned by someone else
                pass
        if old or not alive:
            out.append(full)
    return out


def atomic_write(path, write_into: Callable[[str], None], *,
                 missing_folder: Callable[[str], Exception],
                 cannot_create: Callable[[OSError, str], Exception],
                 cannot_write: Callable[[OSError], Exception],
                 follow_links: bool = True) -> None:
    """Call ``write_into(tmp)``, ``tmp`` a path with ``path``'s file name in a
    fresh temporary folder next to ``path``, then move what it wrote onto the
    targets (side files first, the file itself last) and remove the folder
    whatever happens.  The caller names its errors: ``missing_folder(folder)``,
    ``cannot_create(oserror, folder)`` for the temporary folder and
    ``cannot_write(oserror)`` for any other refusal of the file system (a
    :class:`~gridjax.errors.GridError` from ``write_into`` passes unchanged).
    ``follow_links``: replace the file a symbolic link points to, not the link.
    An existing target's permission bits are kept."""
    path = os.path.abspath(os.fspath(path))
    if follow_links:
        path = os.path.realpath(path)
    directory, base = os.path.split(path)
    if not os.path.isdir(directory):
        raise missing_folder(directory)
    for stale in stale_temporaries(directory):
        shutil.rmtree(stale, ignore_errors=True)
    try:
        tmpdir = tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{os.getpid()}-", suffix=TMP_SUFFIX,
                                  dir=directory)
    except OSError as e:
        raise cannot_create(e, directory) from e
    try:
        tmp = os.path.join(tmpdir, base)
        write_into(tmp)
        side = sorted(f for f in os.listdir(tmpdir) if f != base)
        if os.path.exists(path):
            with contextlib.suppress(OSError):
                shutil.copymode(path, tmp)
        for f in side + [base]:
            fsync(os.path.join(tmpdir, f))
        for f in side + [base]:            # the main file last
            os.replace(os.path.join(tmpdir, f), os.path.join(directory, f))
        fsync(directory, directory=True)
    except OSError as e:
        if isinstance(e, GridError):
            raise
        raise cannot_write(e) from e
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
