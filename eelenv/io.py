"""Files that survive kills and say when they are damaged.

* :func:`atomic_write_bytes` / :func:`atomic_write_json`: a crash or a kill never
  leaves a half-written file (temporary file in the same folder, ``fsync``, rename).
* :func:`npz_bytes` / :func:`atomic_write_npz` / :func:`read_npz`: named arrays in
  NumPy's ``.npz`` format (read with ``allow_pickle=False``: loading never runs
  code) with a SHA-256 of the whole file in the zip archive's comment. The file is
  still a plain ``.npz`` (``np.load`` reads it), and :func:`read_npz` refuses one
  whose bytes changed — truncated, empty, random, bits flipped or an array edited —
  with a ``ValueError`` naming the file.
* :func:`open_locked`: an exclusive, non-blocking lock held while a writer works
  (sweep journals, training run folders); a second writer is refused.

The checked layout: ``data = npz[:-71]`` and ``npz[-71:] = b"sha256=" + hex(sha256(data))``,
the archive comment (71 bytes) being the last bytes of a zip file.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Busy", "atomic_write_bytes", "atomic_write_json", "atomic_write_npz", "npz_bytes",
           "open_locked", "read_json_object", "read_npz", "sha256_hex", "source_root"]

_TAG = b"sha256="
_TRAILER = len(_TAG) + 64
_HEX = re.compile(rb"[0-9a-f]{64}")


def sha256_hex(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def atomic_write_bytes(path: str | os.PathLike[str], payload: bytes) -> None:
    """Write ``payload`` to ``path`` via a temporary file in the same folder + rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """JSON (non-finite floats as JSON's Infinity/NaN, numpy scalars as floats)."""
    atomic_write_bytes(path, json.dumps(obj, indent=1, default=float).encode())


def read_json_object(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The JSON object in the file ``path`` (a record from elsewhere, read as data);
    ``ValueError`` naming the file when it cannot be read, is not JSON or is not an
    object."""
    try:
        obj = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not JSON ({type(e).__name__}: {e})") from None
    if not isinstance(obj, dict):
        raise ValueError(f"{path}: not a JSON object")
    return obj


# -- checked .npz -----------------------------------------------------------------------
def npz_bytes(arrays: Mapping[str, Any]) -> bytes:
    """``np.savez`` of ``arrays`` with the file's SHA-256 as the archive comment.

    Object arrays are refused (they would need pickle to read back).
    """
    buf = io.BytesIO()
    clean = {}
    for k, v in arrays.items():
        a = np.asarray(v)
        if a.dtype.hasobject:
            raise ValueError(f"array {k!r} has dtype object, which only pickle could store")
        clean[k] = a
    np.savez(buf, **clean)
    with zipfile.ZipFile(buf, "a") as z:  # rewrites the end record with the comment length
        z.comment = _TAG + b"0" * 64
    data = buf.getvalue()
    head = data[:-_TRAILER]
    return head + _TAG + sha256_hex(head).encode()


def atomic_write_npz(path: str | os.PathLike[str], arrays: Mapping[str, Any]) -> None:
    """:func:`npz_bytes` written atomically."""
    atomic_write_bytes(path, npz_bytes(arrays))


def read_npz(path: str | os.PathLike[str], *, data: bytes | None = None,
             require_hash: bool = True) -> dict[str, np.ndarray]:
    """The arrays of a checked ``.npz``, after checking its SHA-256.

    Parameters
    ----------
    path : path
        The file (named in every error).
    data : bytes, optional
        Its content, if already read.
    require_hash : bool
        If False, a file without the hash trailer (written by plain ``np.savez``,
        e.g. a file shipped with the package before hashes) is read unchecked; a
        file *with* a trailer is always checked.

    Raises
    ------
    ValueError
        Naming the file: unreadable, empty, no hash, hash mismatch (any changed
        byte), or not an ``.npz`` of plain arrays.
    """
    if data is None:
        try:
            data = Path(path).read_bytes()
        except OSError as e:
            raise ValueError(f"{path}: cannot read ({e})") from None
    if not data:
        raise ValueError(f"{path}: empty file")
    tail = data[-_TRAILER:]
    if len(data) > _TRAILER and tail.startswith(_TAG) and _HEX.fullmatch(tail[len(_TAG):]):
        if sha256_hex(data[:-_TRAILER]) != tail[len(_TAG):].decode():
            raise ValueError(f"{path}: corrupt (its SHA-256 does not match the one it was "
                             f"written with: truncated, edited or damaged)")
    elif require_hash:
        raise ValueError(f"{path}: no content hash (truncated, damaged or not written by "
                         f"eelenv)")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 - any unreadable content is "corrupt"
        raise ValueError(f"{path}: not a readable .npz of plain arrays "
                         f"({type(e).__name__}: {e})") from None


# -- locks ------------------------------------------------------------------------------
class Busy(ValueError):
    """Another process holds the lock of a file (:func:`open_locked`)."""


def open_locked(path: str | os.PathLike[str], busy: str, *, append: bool = False) -> int:
    """Open (creating) ``path`` and take an exclusive non-blocking ``flock`` on it.

    Returns the file descriptor; closing it releases the lock (so does the death of
    the process). Raises :class:`Busy` (a ``ValueError``) with the message ``busy``
    when another open file holds the lock.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    flags = os.O_RDWR | os.O_CREAT | (os.O_APPEND if append else 0)
    fd = os.open(path, flags, 0o644)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - non-POSIX: no lock
        return fd
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise Busy(busy) from None
    return fd


def source_root() -> Path:
    """The source checkout this package runs from (where ``tests/`` and ``tools/`` are).

    Raises
    ------
    ValueError
        The package is installed without its repository (the tests are not shipped).
    """
    root = Path(__file__).resolve().parent.parent
    if not ((root / "tests").is_dir() and (root / "pyproject.toml").is_file()):
        raise ValueError(f"needs a source checkout (no tests/ next to {Path(__file__).parent}): "
                         "clone the repository and run ./eel there")
    return root
