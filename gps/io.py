"""Atomic file writes and strict reads for run outputs (no pickle anywhere).

A write either completes or leaves the target as it was: temporary files are hidden names
containing ``.tmp`` (or folders ending in ``.tmp``), removed when the write fails or is
interrupted, and :func:`remove_temporaries` clears those a killed process left behind. An OS
error names the file it was about (the target, never the temporary).
"""

from __future__ import annotations

import errno
import io
import json
import math
import os
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from gps.errors import UserError


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _naming(error: OSError, path: Path) -> OSError:
    """``error`` with ``path`` as its file name (OS calls on descriptors or temporaries name none or another)."""
    return OSError(error.errno, error.strerror or str(error), str(path))


def is_temporary(name: str) -> bool:
    """Whether a file or folder name is one of the temporaries of an atomic write."""
    return name.endswith(".tmp") or (name.startswith(".") and ".tmp" in name)


def remove_temporaries(folder: Path) -> None:
    """Delete the temporaries (see :func:`is_temporary`) anywhere under ``folder``, best effort."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    for path in sorted(folder.rglob("*"), key=lambda p: len(p.parts), reverse=True):
        if not is_temporary(path.name):
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            try:
                path.unlink()
            except OSError:
                pass


def check_writable(folder: Path, what: str = "folder") -> None:
    """Raise ``UserError`` unless a file can be created in ``folder`` (tried, then removed).

    Permissions alone do not tell (root ignores them; a read-only mount does not), so a
    temporary file is created.
    """
    folder = Path(folder)
    try:
        fd, name = tempfile.mkstemp(prefix=".gps-write-check.tmp-", dir=folder)
    except OSError as error:
        raise UserError(f"{what} {folder} is not writable ({error.strerror or error})") from None
    os.close(fd)
    os.unlink(name)


def check_can_create(path: Path, what: str) -> None:
    """Raise ``UserError`` now, before any work, if the file ``path`` could not be written later.

    Refused: an existing folder at ``path``, a path under a regular file, and a nearest existing
    folder that is read-only (tried with a temporary file). Missing folders in between are fine:
    the writers create them.
    """
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{what} {path} is a folder; give a file name")
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UserError(f"{what} {path}: {ancestor} is not a folder")
    check_writable(ancestor, f"{what} {path}: folder")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file, fsync and rename.

    Raises:
        OSError: naming ``path``; the temporary file is removed and ``path`` is unchanged.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_dir():
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
        with open(tmp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException as error:  # an interrupt too: never leave the temporary behind
        try:
            tmp.unlink()
        except OSError:
            pass
        if isinstance(error, OSError) and error.filename != str(path):
            raise _naming(error, path) from error
        raise
    _fsync_dir(path.parent)


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def atomic_save_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Save arrays as an uncompressed ``.npz`` atomically; refuses object arrays."""
    for key, value in arrays.items():
        if np.asarray(value).dtype == object:
            raise TypeError(f"refusing to save object array {key!r}: checkpoints hold no pickles")
    buffer = io.BytesIO()
    np.savez(buffer, **{k: np.asarray(v) for k, v in arrays.items()})
    atomic_write_bytes(path, buffer.getvalue())


def load_npz(path: Path) -> dict[str, np.ndarray]:
    """Load every array of an ``.npz`` with ``allow_pickle=False``.

    Raises:
        UserError: if the file is missing or not a readable archive of plain arrays.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"checkpoint file {path} is missing")
    try:
        with np.load(path, allow_pickle=False) as archive:
            return {key: archive[key] for key in archive.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as error:
        raise UserError(f"checkpoint file {path} is corrupt or unreadable ({type(error).__name__}: {error})") from None


def load_json(path: Path, what: str = "file") -> Any:
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{what} {path} is missing")
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise UserError(f"{what} {path} is corrupt ({error})") from None


def append_jsonl(path: Path, record: Mapping[str, Any]) -> None:
    """Append one JSON line with a single write and fsync, so no half line is left.

    Raises:
        ValueError: if ``record`` holds NaN or inf (not JSON); nothing is written.
        OSError: naming ``path``; a short or failed write (a full disk) is truncated away.
    """
    line = (json.dumps(record, sort_keys=False, allow_nan=False) + "\n").encode()
    path = Path(path)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    except OSError as error:
        raise _naming(error, path) from error
    try:
        size = os.fstat(fd).st_size
        try:
            if os.write(fd, line) != len(line):
                raise OSError(errno.ENOSPC, "short write (is the disk full?)")
            os.fsync(fd)
        except OSError as error:
            try:
                os.ftruncate(fd, size)
            except OSError:
                pass
            raise _naming(error, path) from error
    finally:
        os.close(fd)


def read_jsonl(path: Path) -> list[dict]:
    """Read a JSON-lines file; a malformed line is a UserError naming its number."""
    path = Path(path)
    if not path.is_file():
        return []
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise UserError(f"{path} is not a text file of JSON lines") from None
    records = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            raise UserError(f"{path} line {number} is not valid JSON") from None
    return records


def write_lines(path: Path, lines: Iterable[str]) -> None:
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode())


def non_finite_key(record: dict) -> str | None:
    """The first metric of ``record`` holding NaN or inf (which JSON cannot hold), or None."""
    for key, value in record.items():
        values = value if isinstance(value, (list, tuple)) else [value]
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            return key
    return None
