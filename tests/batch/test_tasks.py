"""Batch tasks: the documented seed formula, grouping rows into picklable tasks."""

from __future__ import annotations

import hashlib
import pickle
from pathlib import Path

import numpy as np
import pytest

from bayesmuscle.batch import (
    analysis_seed,
    plan_batch,
    read_batch_manifest,
)
from tests.batch.helpers import FAST, SEED


def test_analysis_seed_is_the_documented_formula():
    names = ("S01", "gastrocnemius", "L", "2024-05-01")
    words = np.frombuffer(hashlib.sha256("\x1f".join(names).encode()).digest(), "<u4")
    expected = int(np.random.SeedSequence([7, *words.tolist()]).generate_state(1, np.uint64)[0])
    assert analysis_seed(7, *names) == expected >> 1
    assert 0 <= analysis_seed(7, *names) < 2**63
    seeds = {
        analysis_seed(7, *names),
        analysis_seed(8, *names),
        analysis_seed(7, "S02", *names[1:]),
        analysis_seed(7, *names[:2], "R", names[3]),
        analysis_seed(7, *names[:3], "2024-05-02"),
    }
    assert len(seeds) == 5
    with pytest.raises(ValueError, match="non-negative"):
        analysis_seed(-1, *names)


def test_plan_groups_rows_into_picklable_tasks(cohort, tmp_path):
    rows = read_batch_manifest(cohort)
    assert len(rows) == 16
    tasks = plan_batch(rows, tmp_path, model="shared", seed=SEED, config=FAST)
    assert [t.key for t in tasks] == [
        ("S0", "gastrocnemius", "L", "2024-05-01"),
        ("S0", "gastrocnemius", "R", "2024-05-02"),
        ("S1", "gastrocnemius", "", "2024-05-01"),
        ("S1", "gastrocnemius", "L", "2024-05-02"),
    ]
    for t in tasks:
        assert len(t.relaxed) == len(t.tensed) == 2
        assert all(Path(p).is_absolute() and Path(p).is_file() for p in (*t.relaxed, *t.tensed))
        assert t.model == "shared" and t.seed == analysis_seed(SEED, *t.key)
        assert t.config.progress is False
        assert pickle.loads(pickle.dumps(t)) == t
    assert len({t.stem for t in tasks}) == 4
    other = plan_batch(rows, tmp_path, model="shared", seed=SEED + 1, config=FAST)
    assert all(a.fingerprint != b.fingerprint for a, b in zip(tasks, other, strict=True))
