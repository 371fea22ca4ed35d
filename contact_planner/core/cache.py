"""The files the package writes: one folder, one naming rule, whole files only (ROS-agnostic).

Every cache file (atlas, displacement tables, segment tables, gait library entries) is named
`<part>-<part>-...-<hash>.<suffix>` by `cache_file`: each part (a robot's name, a direction) reduced
to [A-Za-z0-9_] runs of at most NAME_CHARS characters, the hash to hex digits, so a name holding
`/`, `..`, NUL or a separator can never leave the folder (checked on the resolved path as well).
`key` hashes what a file depends on; `write_atomic` writes through a temporary file in the same
folder and renames it, so a reader never sees half a file, also with several writers.
`stored_array` is the one load-or-compute rule of the array caches (displacement and segment tables):
a stored array of the expected shape is returned, anything else is computed and stored, and a cache
that cannot be read or written only costs the recomputation.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

NAME_CHARS = 40
HASH_CHARS = 64


def cache_dir() -> Path:
    """The cache folder: $CONTACT_PLANNER_CACHE, else $XDG_CACHE_HOME/contact_planner."""
    env = os.environ.get("CONTACT_PLANNER_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "contact_planner"


def safe_name(name: object, limit: int = NAME_CHARS) -> str:
    """`name` reduced to letters, digits, '_' (and '-' inside), at most `limit` characters; never empty."""
    s = re.sub(r"[^A-Za-z0-9_-]+", "_", str(name))[:limit].strip("_-")
    return s or "x"


def key(payload: Any, chars: int = 20) -> str:
    """Hex digest (sha256, `chars` digits) of a JSON-able payload (sorted keys; other values by str)."""
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:chars]


def inside(folder: str | Path, filename: str) -> Path:
    """folder/filename, refused (ValueError) unless it resolves directly inside the resolved folder."""
    base = Path(folder).resolve()
    path = (base / filename).resolve()
    if path.parent != base or filename in ("", ".", ".."):
        raise ValueError(f"cache file name {filename[:80]!r} does not stay inside its folder")
    return path


def cache_file(folder: str | Path, parts: tuple[object, ...] | list[object], digest: str, suffix: str) -> Path:
    """The file `<safe part>-...-<digest><suffix>` directly inside `folder` (see the module doc)."""
    h = re.sub(r"[^0-9a-f]", "", str(digest).lower())[:HASH_CHARS]
    if not h:
        raise ValueError("a cache file needs a hex digest")
    if not re.fullmatch(r"(\.[A-Za-z0-9]+)+", suffix):
        raise ValueError(f"bad cache file suffix {suffix!r}")
    return inside(folder, "-".join([*(safe_name(p) for p in parts), h]) + suffix)


def write_atomic(path: str | Path, write: Callable[[IO[bytes]], object]) -> Path:
    """Write a whole file: `write(f)` into a temporary file beside `path`, then rename it over `path`.

    The folder is created; on any error the temporary file is removed and the error raised."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    return write_atomic(path, lambda f: f.write(text.encode()))


def stored_array(path: str | Path | None, shape: tuple[int, ...], compute: Callable[[], np.ndarray]) -> np.ndarray:
    """The array stored at `path` (.npy) when it has `shape` and finite values, else `compute()`, stored at
    `path` as a whole file (none: `path` None; an unreadable file is recomputed and overwritten; a
    read-only cache is not an error)."""
    if path is not None and Path(path).is_file():
        try:
            a = np.load(path, allow_pickle=False)
        except (OSError, ValueError):
            a = None
        if a is not None and a.shape == tuple(shape) and np.isfinite(a).all():
            return a
    a = compute()
    if path is not None:
        try:
            write_atomic(path, lambda f: np.save(f, a, allow_pickle=False))
        except OSError:
            pass  # a read-only cache only costs the recomputation
    return a
