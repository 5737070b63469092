"""The resumable store of a study folder: one lock, atomic records with checksums, stale temps.

A study (sweep, dataset) writes every finished task at once, atomically, so an interrupted
run resumes by skipping what is on disk. The pieces every study shares live here:

* :func:`folder_lock`: one run per folder at a time (two would compute the same tasks twice
  and race on the same files). The lock is ``flock`` on the folder itself, so it leaves no
  file behind and is released when the process ends however it ends (SIGKILL included).
* :class:`RecordStore`: JSON task records under a folder, each with the SHA-256 of its body;
  a record whose checksum does not match (edited, truncated) or whose configuration differs
  is not reused.
* :func:`clean_stale_temps`: the hidden ``.NAME.*.tmp`` files an atomic write leaves when
  its process is killed (SIGKILL cannot be caught), removed by the next run under the lock.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

from harness.data.atomic import write_text
from harness.errors import HarnessError


class FolderBusy(HarnessError):
    """Another run holds the folder's lock."""


@contextlib.contextmanager
def folder_lock(out: str | os.PathLike, what: str = "run") -> Iterator[Path]:
    """Hold an exclusive ``flock`` on the folder ``out`` (created) for the ``with`` block.

    Parameters
    ----------
    out : the study folder.
    what : the study's name for the error message ("sweep", "dataset").

    Raises
    ------
    FolderBusy
        When another process holds the lock on the same folder.
    """
    import fcntl

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderBusy(f"another {what} is running in {out}: wait for it to finish, or "
                             "choose another output folder") from None
        try:
            yield out
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def clean_stale_temps(folder: str | os.PathLike) -> tuple[Path, ...]:
    """Remove the temporary files of interrupted atomic writes in ``folder`` (not recursive).

    Call it only under :func:`folder_lock`: a concurrent writer's live temporary file would
    otherwise be removed under it.

    Returns
    -------
    The paths removed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return ()
    gone = []
    for p in folder.glob(".*.tmp"):
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
            gone.append(p)
    return tuple(gone)


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _body_digest(body: Mapping) -> str:
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class RecordStore:
    """JSON task records in ``folder``: ``save`` writes one atomically, ``load`` reads back
    those of this ``kind`` and ``config``.

    A record is the task's JSON-ready dict plus ``format`` (= ``kind``), ``config`` and
    ``sha256`` (of everything else, canonical JSON). Records written before checksums were
    added (no ``sha256``) are accepted: their content is still checked by ``config``.
    """

    folder: Path
    kind: str
    config: Mapping

    def save(self, name: str, record: Mapping) -> Path:
        """Write ``folder/name.json`` atomically."""
        rec = {**record, "format": self.kind, "config": dict(self.config)}
        rec.pop("sha256", None)
        rec["sha256"] = _body_digest(rec)
        return write_text(self.folder / f"{name}.json", json.dumps(rec) + "\n")

    def load(self, label: str, advice: str) -> Iterator[tuple[Path, dict]]:
        """``(path, record)`` for every stored record of this kind, sorted by name.

        Unreadable files and records whose checksum fails are skipped with a warning on
        stderr (their tasks simply run again); files of another kind are ignored.

        Raises
        ------
        HarnessError
            When a record of this kind has another configuration (mixing them would average
            different experiments): "FOLDER holds ``label`` (...): ``advice``".
        """
        if not self.folder.is_dir():
            return
        clean_stale_temps(self.folder)
        for path in sorted(self.folder.glob("*.json")):
            try:
                rec = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                print(f"ignoring unreadable {path}: {exc}", file=sys.stderr)
                continue
            if not isinstance(rec, dict) or rec.get("format") != self.kind:
                continue
            if rec.get("config") != dict(self.config):
                raise HarnessError(f"{self.folder.parent} holds {label} ({path.name}: "
                                   f"{rec.get('config')}; this one: {dict(self.config)}"
                                   f"{advice}")
            # after the configuration: a record of another sweep is an error, not damage
            digest = rec.pop("sha256", None)
            if digest is not None and digest != _body_digest(rec):
                print(f"ignoring {path}: its checksum does not match its content (modified "
                      "or truncated); its tasks run again", file=sys.stderr)
                continue
            yield path, rec


__all__ = ["FolderBusy", "RecordStore", "clean_stale_temps", "folder_lock", "sha256_file"]
