from __future__ import annotations

from pathlib import Path

import pytest

from linemark.paths import realdata_dir


@pytest.fixture(scope="session")
def realdata() -> Path:
    """``../shared/realdata``; tests using it skip, with the reason, when it is absent."""
    root = realdata_dir()
    if not root.is_dir():
        pytest.skip(f"real data folder not found ({root.name} beside the checkout); real-data tests skipped")
    return root


def realdata_set(root: Path, name: str) -> Path:
    d = root / name
    if not d.is_dir():
        pytest.skip(f"real data set '{name}' not present")
    return d
