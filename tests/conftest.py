"""Shared fixtures: ``data_root`` skips a test when the real data folder is missing."""

from pathlib import Path

import pytest

from probrul.data.readers import resolve_data_path


@pytest.fixture(scope="session")
def data_root() -> Path:
    """$PROBRUL_DATA or ../shared/data beside the repository; skip if it has no femto/ folder."""
    root = resolve_data_path(None)
    if not (root / "femto").is_dir():
        pytest.skip(f"no real data at {root} (set PROBRUL_DATA)")
    return root
