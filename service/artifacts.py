"""Artifact files (part sources, face lists, result JSON, GLB) in the data folder.

Files are written atomically by :func:`planner.io.files.write_bytes_atomic` (a temporary
file in the destination folder, flushed and fsync'ed, then moved into place with
:func:`os.replace`), so a crash never leaves a partial file under an artifact's name.
Their metadata (path, size, digest, media type) goes into the :class:`~service.store.JobStore`.

With ``in_database`` (hosts without a shared disk: ``VISPLAN_ARTIFACT_STORE=database``, the
default of the Celery executor) the bytes go into the store's database too, before the
record, and the data folder is only this host's cache: an artifact whose file is missing or
differs from its record is fetched from the database and written to the folder (atomically)
on first use, so a host with an empty data folder serves every artifact.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import time
from pathlib import Path

from planner.io.files import TMP_PREFIX, write_bytes_atomic
from service.store import ArtifactRecord, JobStore


class ArtifactStore:
    """Artifact files under ``<data_dir>/artifacts/<subject>/<name>``, indexed in a store."""

    def __init__(self, data_dir: Path, store: JobStore, *, in_database: bool = False) -> None:
        self.root = Path(data_dir) / "artifacts"
        self.data_dir = Path(data_dir)
        self.store = store
        self.in_database = in_database
        self.root.mkdir(parents=True, exist_ok=True)

    def path_for(self, subject: str, name: str) -> Path:
        """Where the artifact (subject, name) lives."""
        if "/" in subject or "/" in name or subject.startswith(".") or name.startswith("."):
            raise ValueError(f"bad artifact name {subject!r}/{name!r}")
        return self.root / subject / name

    def put(self, subject: str, name: str, data: bytes, media_type: str) -> ArtifactRecord:
        """Store ``data`` as artifact (subject, name) and record it."""
        path = self.path_for(subject, name)
        if self.in_database:
            self.store.put_blob(subject, name, data)
        write_bytes_atomic(path, data)
        rec = ArtifactRecord(subject=subject, name=name,
                             path=str(path.relative_to(self.data_dir)), media_type=media_type,
                             size=len(data), sha256=hashlib.sha256(data).hexdigest(),
                             created_at=time.time())
        self.store.put_artifact(rec)
        return rec

    def temporary_path(self, subject: str, name: str) -> Path:
        """A fresh temporary file name next to artifact (subject, name), for a writer in
        another process; :meth:`adopt` moves it into place. Swept after a crash."""
        final = self.path_for(subject, name)
        for _ in range(3):  # a failed writer of the same subject may rmdir it in between
            final.parent.mkdir(parents=True, exist_ok=True)
            try:
                fd, tmp = tempfile.mkstemp(dir=final.parent, prefix=TMP_PREFIX + name + ".")
            except FileNotFoundError:
                continue
            os.close(fd)
            return Path(tmp)
        raise RuntimeError(f"cannot create a temporary file in {final.parent}")

    def discard(self, *tmps: Path) -> None:
        """Remove temporary files (see :meth:`temporary_path`) that were not adopted, and
        their folder if that leaves it empty."""
        for tmp in tmps:
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass
        for folder in {t.parent for t in tmps}:
            try:
                folder.rmdir()
            except OSError:  # not empty (the subject has files) or already gone
                pass

    def adopt(self, subject: str, name: str, tmp: Path, media_type: str, size: int,
              sha256: str) -> ArtifactRecord:
        """Move the complete file ``tmp`` (see :meth:`temporary_path`) into place as artifact
        (subject, name) and record it."""
        path = self.path_for(subject, name)
        if self.in_database:
            self.store.put_blob(subject, name, tmp.read_bytes())
        os.replace(tmp, path)
        rec = ArtifactRecord(subject=subject, name=name,
                             path=str(path.relative_to(self.data_dir)), media_type=media_type,
                             size=size, sha256=sha256, created_at=time.time())
        self.store.put_artifact(rec)
        return rec

    def get(self, subject: str, name: str) -> tuple[ArtifactRecord, Path] | None:
        """The record and file of an artifact, or None if either is missing."""
        rec = self.store.get_artifact(subject, name)
        if rec is None:
            return None
        path = self.data_dir / rec.path
        if self.in_database:
            try:
                cached = path.stat().st_size == rec.size and path.stat().st_mtime >= rec.created_at - 1
            except FileNotFoundError:
                cached = False
            if not cached:
                # another host wrote it (or a newer version of it): fetch it into the cache
                data = self.store.get_blob(subject, name)
                if data is None or hashlib.sha256(data).hexdigest() != rec.sha256:
                    return None
                path = self.path_for(subject, name)
                write_bytes_atomic(path, data)
            return rec, path
        if not path.is_file():
            return None
        return rec, path

    def read(self, subject: str, name: str) -> bytes | None:
        """The bytes of an artifact, or None."""
        found = self.get(subject, name)
        return None if found is None else found[1].read_bytes()

    def remove_subject(self, subject: str) -> None:
        """Delete every file of a part or plan (its records are the store's to delete)."""
        folder = self.root / subject
        if "/" in subject or subject.startswith(".") or not subject:
            raise ValueError(f"bad artifact subject {subject!r}")
        shutil.rmtree(folder, ignore_errors=True)

    def sweep_orphans(self, older_than: float) -> int:
        """Delete artifact folders of no stored part or plan (left by a crash between a
        delete's records and its files, or an upload that never got recorded) whose last
        change is older than ``older_than`` seconds; returns how many."""
        cutoff = time.time() - older_than
        folders = [p for p in self.root.iterdir() if p.is_dir() and not p.name.startswith(".")]
        known = self.store.known_subjects([p.name for p in folders])
        n = 0
        for folder in folders:
            if folder.name in known:
                continue
            try:
                newest = max([folder.stat().st_mtime] +
                             [f.stat().st_mtime for f in folder.iterdir()])
            except FileNotFoundError:
                continue
            if newest <= cutoff:
                shutil.rmtree(folder, ignore_errors=True)
                n += 1
        return n

    def sweep_temporary(self, older_than: float = 0.0) -> int:
        """Delete temporary files left by a crash; returns how many were removed."""
        n = 0
        cutoff = time.time() - older_than
        for p in self.root.glob(f"*/{TMP_PREFIX}*"):
            try:
                if p.stat().st_mtime <= cutoff:
                    p.unlink()
                    n += 1
            except FileNotFoundError:
                pass
        return n
