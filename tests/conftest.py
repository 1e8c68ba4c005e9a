"""Shared fixtures for the geometry tests (kept small)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

TESTS_DIR = Path(__file__).resolve().parent
MESH_DIR = TESTS_DIR / "data" / "meshes"

# tests/oracle.py and tests/random_scenes.py are imported as plain modules
if str(TESTS_DIR) not in sys.path:
    sys.path.insert(0, str(TESTS_DIR))


@pytest.fixture(scope="session")
def mesh_dir() -> Path:
    """Directory of the real part meshes shipped with the tests."""
    return MESH_DIR
