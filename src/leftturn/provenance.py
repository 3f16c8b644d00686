"""Which code made a result: the leftturn version (with a source hash when run from a
checkout), and hashes of specs. SUMO's version comes from ``sim/`` (it alone imports the
bindings), netconvert's from ``scenario.tools``."""

from __future__ import annotations

import hashlib
import json
from functools import cache
from pathlib import Path
from typing import Any

from leftturn import __version__

_PACKAGE = Path(__file__).resolve().parent


@cache
def source_hash() -> str:
    """SHA-256 (12 hex digits) over the package's Python files and bundled data, by path
    and content: any edit to the code that computes results changes it."""
    h = hashlib.sha256()
    for path in sorted(_PACKAGE.rglob("*")):
        if path.suffix in (".py", ".toml") and "__pycache__" not in path.parts:
            h.update(path.relative_to(_PACKAGE).as_posix().encode())
            h.update(b"\0")
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()[:12]


def _in_checkout() -> bool:
    """Run from a source checkout (an editable install), not from an installed wheel."""
    root = _PACKAGE.parent.parent
    return (root / "pyproject.toml").is_file() and (root / ".git").exists()


@cache
def leftturn_version() -> str:
    """``0.1.0`` from a wheel; ``0.1.0+src.<hash>`` from a checkout, where the number
    alone does not say which code ran."""
    return f"{__version__}+src.{source_hash()}" if _in_checkout() else __version__


def file_sha256(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes: the one content identity of networks, route files
    and cache entries."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def json_hash(data: Any, n: int = 16) -> str:
    """SHA-256 (``n`` hex digits) of a JSON-able value, independent of key order."""
    blob = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:n]


def scenario_hash(scenario_json: str) -> str:
    """The identity of a resolved scenario (opposing volume included)."""
    return json_hash(json.loads(scenario_json))


def study_hash(scenario_json: str) -> str:
    """The scenario without its opposing volume: the episodes of one study (volumes x
    seeds x strategies x followers over one scenario) share it."""
    data = json.loads(scenario_json)
    data.get("demand", {}).pop("opposing_volume_vphpl", None)
    return json_hash(data, 12)
