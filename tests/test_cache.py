"""The cache of networks and warm states keeps within its bound, least recently used out."""

from __future__ import annotations

import os
import time
from pathlib import Path

from leftturn.experiment import cache


def _entry(root: Path, name: str, size: int, age_s: float) -> Path:
    (root / "states").mkdir(exist_ok=True)
    p = root / "states" / name
    p.write_bytes(b"x" * size)
    t = time.time() - age_s
    os.utime(p, (t, t))
    return p


def test_the_least_recently_used_entries_go_first(tmp_path: Path) -> None:
    old = _entry(tmp_path, "state-a.xml", 400, 300)
    mid = _entry(tmp_path, "state-b.xml", 400, 200)
    new = _entry(tmp_path, "state-c.xml", 400, 100)
    net = tmp_path / "net-k"
    net.mkdir()
    (net / "net.net.xml").write_bytes(b"y" * 100)
    os.utime(net, (time.time() - 250, time.time() - 250))
    cache.touch(old)  # used just now: the newest
    assert cache.trim(tmp_path, limit=900) == 2
    assert old.exists() and new.exists() and not mid.exists() and not net.exists()
    assert cache.trim(tmp_path, limit=0, keep=new) == 1 and new.exists()
    assert cache.clear(tmp_path) == 1 and not new.exists()


def test_cache_info_and_clear_from_the_command_line(tmp_path: Path) -> None:
    import subprocess
    import sys

    env = {**os.environ, "TMPDIR": str(tmp_path), "LEFTTURN_CACHE_MB": "7"}
    root = tmp_path / f"leftturn-networks-{os.getuid()}"
    root.mkdir()
    _entry(root, "state-a.xml", 2_000_000, 10)

    def run(*args):
        cmd = [sys.executable, "-m", "leftturn.cli", "cache", *args]
        return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=60)

    info = run("info")
    assert info.returncode == 0, info.stderr
    assert "0 networks, 1 warm states, 2.0 MB of 7 MB" in info.stdout
    gone = run("clear")
    assert gone.returncode == 0 and "removed 1 entries" in gone.stdout
    assert not (root / "states" / "state-a.xml").exists()
