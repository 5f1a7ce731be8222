"""One disk cache for what eelenv computes once and reuses: keyed, hashed, atomic.

Every artefact that is expensive to build and fixed by a few fields (a base posture,
a linear propagator, a run's reference scores, the quasi-static expert's table, the
Switch rung's transition plan) goes through the same four steps here:

1. **key**: :func:`key_of` hashes a JSON payload of the fields that define the
   artefact (SHA-256, 24 hex digits; the same formula for every artefact, so a key
   names one definition);
2. **file**: ``<kind>-<key>.npz`` (arrays) or ``.json`` (a JSON body) in
   :func:`cache_dir`, written atomically (:func:`eelenv.io.atomic_write_bytes`) with
   the key inside and the SHA-256 of the content;
3. **read**: :func:`read_cached` checks the hash, then that the key stored in the
   file is the key asked for (a file copied or renamed from another definition is
   refused even under the right name), then the artefact's own checks (``decode``:
   shapes, finiteness);
4. **refuse or recompute**: :func:`cached` tries shipped files, then the cache; a
   file that fails any check is reported with a :class:`RuntimeWarning` naming it and
   the reason, and the artefact is built again (never used silently). A read-only
   cache is not an error: the artefact is just not reused.

Layout of an ``.npz`` artefact: its arrays and ``key`` (a 0-d string array), with the
hash in the archive comment (:func:`eelenv.io.npz_bytes`). Of a ``.json`` artefact:
``{"body": {..., "key": key}, "sha256": <hash of body>}``.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from .validation import check_choice

__all__ = ["body_digest", "cache_dir", "cache_file", "cached", "code_fingerprint", "key_of",
           "read_cached", "write_cached"]

T = TypeVar("T")


def cache_dir() -> Path:
    """``$EELENV_CACHE``, else ``eelenv`` in ``$XDG_CACHE_HOME`` (the XDG base-directory
    convention), else ``~/.cache/eelenv``. A relative ``$XDG_CACHE_HOME`` is ignored, as
    the convention says."""
    env = os.environ.get("EELENV_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "eelenv"


def key_of(payload: Mapping[str, Any]) -> str:
    """The key of an artefact defined by ``payload`` (JSON-serialisable; keys sorted):
    the first 24 hex digits of its SHA-256."""
    blob = json.dumps(dict(payload), sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def code_fingerprint(roots: Iterable[str | os.PathLike[str]]) -> str:
    """SHA-256 of the code of every ``.py`` file under ``roots`` (path and syntax tree,
    docstrings and comments left out, so editing prose does not invalidate a cache
    that follows the code)."""
    import ast

    h = hashlib.sha256()
    for root in map(Path, roots):
        for p in sorted(root.rglob("*.py")):
            tree = ast.parse(p.read_bytes())
            for node in ast.walk(tree):
                body = getattr(node, "body", None)
                if (isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef,
                                      ast.AsyncFunctionDef)) and body
                        and isinstance(body[0], ast.Expr)
                        and isinstance(body[0].value, ast.Constant)
                        and isinstance(body[0].value.value, str)):
                    node.body = body[1:] or [ast.Pass()]
            h.update(str(p.relative_to(root)).encode() + b"\0")
            h.update(ast.dump(tree).encode() + b"\0")
    return h.hexdigest()


def body_digest(body: Mapping[str, Any]) -> str:
    """SHA-256 of a JSON body (keys sorted, numpy scalars as floats)."""
    return hashlib.sha256(json.dumps(dict(body), sort_keys=True, default=float).encode()
                          ).hexdigest()


def cache_file(kind: str, key: str, suffix: str = ".npz") -> Path:
    """``<cache_dir>/<kind>-<key><suffix>``."""
    check_choice(suffix, "suffix", (".npz", ".json"))
    return cache_dir() / f"{kind}-{key}{suffix}"


def read_cached(path: str | os.PathLike[str], key: str,
                decode: Callable[[Any], T] | None = None) -> T:
    """The artefact stored at ``path`` under ``key``, decoded.

    ``.npz``: ``decode`` gets the dict of arrays (``key`` included); ``.json``: the
    body. Without ``decode`` the arrays or body are returned as they are.

    Raises
    ------
    ValueError
        Naming the file: unreadable, no or a wrong hash, stored under another key (or
        none), or refused by ``decode`` (which raises ``ValueError``, ``KeyError`` or
        ``TypeError`` for content it cannot use).
    """
    from .io import read_npz

    path = Path(path)
    if path.suffix == ".npz":
        content: Any = read_npz(path)
        stored = str(content["key"]) if "key" in content else None
    else:
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            content, digest = doc["body"], doc["sha256"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{path}: not a readable cache file ({e})") from None
        if not isinstance(content, dict) or digest != body_digest(content):
            raise ValueError(f"{path}: its SHA-256 does not match its content")
        stored = content.get("key")
    if stored is None:
        raise ValueError(f"{path}: stores no key (written before keyed caches, or not by "
                         f"eelenv)")
    if stored != key:
        raise ValueError(f"{path}: stored under another key ({stored!r}; this one is "
                         f"{key!r}): made for another scene or definition")
    if decode is None:
        return content  # type: ignore[no-any-return]
    try:
        return decode(content)
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: {e}") from None


def write_cached(path: str | os.PathLike[str], key: str, content: Mapping[str, Any]) -> None:
    """Write ``content`` (arrays for ``.npz``, a JSON body for ``.json``) under ``key``,
    atomically and with its hash (``OSError`` when the folder cannot be written)."""
    from .io import atomic_write_bytes, atomic_write_json, npz_bytes

    path = Path(path)
    if path.suffix == ".npz":
        atomic_write_bytes(path, npz_bytes({**content, "key": np.array(key)}))
    elif path.suffix == ".json":
        body = {**content, "key": key}
        atomic_write_json(path, {"body": body, "sha256": body_digest(body)})
    else:
        raise ValueError(f"{path}: a cache file is .npz or .json")


def cached(kind: str, key: str, build: Callable[[], T], *,
           encode: Callable[[T], Mapping[str, Any]], decode: Callable[[Any], T],
           shipped: Iterable[str | os.PathLike[str]] = (), use_cache: bool = True,
           keep: Callable[[T], bool] | None = None, suffix: str = ".npz",
           what: str | None = None, stacklevel: int = 2) -> T:
    """The artefact ``kind`` of ``key``: from the first readable ``shipped`` file, else
    from the cache, else ``build()`` (then cached, unless ``keep`` says not to).

    A file that exists but fails :func:`read_cached` is reported with a
    :class:`RuntimeWarning` naming it (and ``what`` it holds, default ``kind``) and why,
    and not used. ``use_cache=False`` reads and writes nothing (shipped files included).
    """
    path = cache_file(kind, key, suffix)
    if use_cache:
        for file in (*(Path(p) for p in shipped), path):
            if not file.exists():
                continue
            try:
                return read_cached(file, key, decode)
            except ValueError as e:
                warnings.warn(f"cached {what or kind} not used, building it again: {e}",
                              RuntimeWarning, stacklevel=stacklevel + 1)
    value = build()
    if use_cache and (keep is None or keep(value)):
        try:
            write_cached(path, key, encode(value))
        except OSError:
            pass  # a read-only cache is not an error; the artefact is just not reused
    return value
