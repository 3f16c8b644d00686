"""The cache of built networks and warm states that episodes share, with a size bound:
least recently used entries go first (``leftturn cache info|clear``)."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

DEFAULT_LIMIT_MB = 1024.0
"""The cache's size bound unless ``LEFTTURN_CACHE_MB`` says otherwise, MB."""


def cache_dir() -> Path:
    """Where this user's sweeps keep built networks and warm states."""
    d = Path(tempfile.gettempdir()) / f"leftturn-networks-{os.getuid()}"
    d.mkdir(exist_ok=True)
    return d


def limit_bytes() -> int:
    try:
        mb = float(os.environ.get("LEFTTURN_CACHE_MB", DEFAULT_LIMIT_MB))
    except ValueError:
        mb = DEFAULT_LIMIT_MB
    return int(max(mb, 0.0) * 1e6)


@dataclass(frozen=True)
class Entry:
    path: Path
    size_bytes: int
    used_s: float
    """When it was last used (its modification time, touched on every use)."""


def entries(root: Path) -> list[Entry]:
    """The cache's entries: each network folder and each warm state, least recently used
    first (entries being written, dot-named, are not counted)."""
    out = []
    for p in [*root.glob("net-*"), *(root / "states").glob("state-*.xml")]:
        try:
            if p.is_dir():
                size = sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
            else:
                size = p.stat().st_size
            out.append(Entry(p, size, p.stat().st_mtime))
        except OSError:
            continue  # removed meanwhile by another process
    return sorted(out, key=lambda e: e.used_s)


def touch(path: Path) -> None:
    """Mark an entry used now."""
    with contextlib.suppress(OSError):
        os.utime(path)


def trim(root: Path, limit: int | None = None, keep: Path | None = None) -> int:
    """Remove least recently used entries until the cache is within ``limit`` bytes (the
    entry ``keep``, just made or used, stays); returns how many went."""
    limit = limit_bytes() if limit is None else limit
    found = entries(root)
    total = sum(e.size_bytes for e in found)
    removed = 0
    for e in found:
        if total <= limit:
            break
        if keep is not None and e.path == keep:
            continue
        if e.path.is_dir():
            shutil.rmtree(e.path, ignore_errors=True)
        else:
            e.path.unlink(missing_ok=True)
        total -= e.size_bytes
        removed += 1
    return removed


def clear(root: Path) -> int:
    """Remove every entry; returns how many."""
    return trim(root, limit=-1)
