"""``linemark-studio`` as a user starts it: binds 127.0.0.1, prints the URL, serves the client."""
from __future__ import annotations

import os
import subprocess
import sys
import time
import urllib.request


def test_cli_starts_binds_localhost_and_prints_url(tiny_sequence, tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "linemark_studio.app", str(tiny_sequence), "--port", "0",
                          "--annotations", str(tmp_path / "labels")], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, env=env)
    try:
        url = None
        deadline = time.monotonic() + 60
        lines = []
        while time.monotonic() < deadline and url is None:
            line = p.stdout.readline()
            if not line:
                break
            lines.append(line)
            if line.startswith("LineMark Studio on tiny"):
                url = line.strip().rsplit(" ", 1)[-1]
        assert url, "".join(lines)
        assert url.startswith("http://127.0.0.1:")
        html = urllib.request.urlopen(url, timeout=10).read().decode()
        assert "<html" in html.lower()
    finally:
        p.terminate()
        p.wait(timeout=20)


def test_cli_help_and_bad_sequence(tmp_path):
    out = subprocess.run([sys.executable, "-m", "linemark_studio.app", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "--annotations" in out.stdout and "127.0.0.1" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "linemark_studio.app", str(tmp_path / "nope"), "--port", "0"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.strip().splitlines()[-1].startswith("error: ")
