"""Fixtures shared by the batch tests: a small simulated cohort."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.batch.helpers import make_cohort


@pytest.fixture(scope="module")
def cohort(tmp_path_factory) -> Path:
    return make_cohort(tmp_path_factory.mktemp("cohort"))
