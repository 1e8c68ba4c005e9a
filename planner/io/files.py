"""Atomic file writes: the one writer every file of visplan goes through.

A file is written to a temporary file in its destination folder (a unique name from
:func:`tempfile.mkstemp`, so threads and processes writing the same path never share one),
given the mode a plain ``open`` would give, flushed and fsync'ed, then moved into place with :func:`os.replace`; the folder is fsync'ed
too, so the rename is durable. A crash or an error never leaves a partial file under the
destination's name; the temporary file is removed on error, and one left by a crash keeps
the :data:`TMP_PREFIX` prefix so that a sweep can find it.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

#: name prefix of the temporary files (``<TMP_PREFIX><name>.<random>``)
TMP_PREFIX = ".tmp-"

# mkstemp makes its file private (0600); the result gets the mode a plain open() would give.
# The umask can only be read by setting it, so it is read once, at import.
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, ``os.replace``),
    creating the parent folders."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=TMP_PREFIX + path.name + ".")
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename durable too
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # pragma: no cover - some file systems refuse directory fsync
        pass
