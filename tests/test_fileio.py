"""linemark.fileio: atomic writes and the inter-process lock."""
from __future__ import annotations

import os
import subprocess
import sys
import time

from linemark.fileio import atomic_write_bytes, atomic_write_text, file_lock


def test_atomic_write_replaces_keeps_mode_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "sub" / "a.json"
    atomic_write_text(p, "one")
    os.chmod(p, 0o640)
    atomic_write_bytes(p, b"two")
    assert p.read_bytes() == b"two"
    assert p.stat().st_mode & 0o777 == 0o640
    assert sorted(x.name for x in p.parent.iterdir()) == ["a.json"]


_WAITER = """
import sys, time
from linemark.fileio import file_lock
print("started", flush=True)
with file_lock(sys.argv[1]):
    print(time.time(), flush=True)
"""


def test_file_lock_blocks_another_process_until_released(tmp_path):
    lock = tmp_path / "x" / ".lock"
    with file_lock(lock):
        p = subprocess.Popen([sys.executable, "-c", _WAITER, str(lock)], stdout=subprocess.PIPE, text=True)
        assert p.stdout.readline().strip() == "started"
        time.sleep(0.8)                     # the other process waits for the lock meanwhile
        released = time.time()
    got = float(p.stdout.readline())
    assert p.wait(timeout=30) == 0
    assert got >= released
    with file_lock(lock):                   # reusable, and the file stays
        assert lock.exists()
