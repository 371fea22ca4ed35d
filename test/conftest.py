"""Shared fixtures: a private atlas cache so tests never read a stale user cache."""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


@pytest.fixture(scope="session", autouse=True)
def _atlas_cache(tmp_path_factory):
    os.environ["CONTACT_PLANNER_CACHE"] = str(tmp_path_factory.mktemp("atlas-cache"))
    os.environ.setdefault("MPLBACKEND", "Agg")
    yield
