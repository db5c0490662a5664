"""Fixtures shared by the store's tests: simulated scans and an empty store."""

from __future__ import annotations

import pytest

from bayesmuscle import store
from tests.store.helpers import _scan


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    """Nine simulated sessions of 3 relaxed + 3 tensed taps (index -> (relaxed, tensed))."""
    root = tmp_path_factory.mktemp("scans")
    return {i: _scan(root / f"s{i}", 3.0 + 0.1 * i, 100 + i) for i in range(9)}


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "cohort.sqlite"
    store.init_store(path)
    return path
