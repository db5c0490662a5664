"""Batch manifests: every problem a clear error."""

from __future__ import annotations

import pytest

from bayesmuscle.batch import (
    read_batch_manifest,
    run_batch,
)
from bayesmuscle.errors import InputError
from tests.batch.helpers import HEADER, _manifest


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty"),
        (f"{HEADER}\n", "no taps"),
        ("subject,muscle,side,session,file\nS,m,L,1,a.csv\n", "missing column.*state"),
        (
            "subjct,muscle,side,session,state,file\nS,m,L,1,relaxed,a.csv\n",
            "did you mean 'subject'",
        ),
        (
            f"{HEADER}\nS,m,L,1,relax,a.csv\nS,m,L,1,tensed,b.csv\n",
            "line 2: 'relax' \\(did you mean 'relaxed'\\?\\)",
        ),
        (
            f"{HEADER}\nS,m,L,1,relaxed,a.csv\nS,m,L,1,tensed,nope1.csv\nS,m,L,1,tensed,nope2.csv\n",
            "2 tap file\\(s\\) not found: line 3: nope1.csv; line 4: nope2.csv",
        ),
        (f"{HEADER}\nS,m,L,1,relaxed,a.csv\nS,m,L,1,tensed,a.csv\n", "already listed on line 2"),
        (f"{HEADER}\n,m,L,1,relaxed,a.csv\n", "line 2.*subject is empty"),
        (f"{HEADER}\nS,m,L,1,relaxed\n", "line 2.*expected 6"),
    ],
)
def test_manifest_errors(tmp_path, text, match):
    with pytest.raises(InputError, match=match):
        read_batch_manifest(_manifest(tmp_path, text))


def test_manifest_missing_and_options(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_batch_manifest(tmp_path / "MANIFEST.csv")
    p = _manifest(
        tmp_path,
        "# cohort\nFile,State,Session,Side,Muscle,Subject,notes\n\n"
        "a.csv,Relaxed,1,,m,S,first\nb.csv,tensed,1,,m,S,\n",
    )
    rows = read_batch_manifest(p)
    assert [(r.line, r.state, r.side, r.path) for r in rows] == [
        (4, "relaxed", "", tmp_path / "a.csv"),
        (5, "tensed", "", tmp_path / "b.csv"),
    ]
    with pytest.raises(InputError, match="not a model"):
        run_batch(p, tmp_path / "out", model="nope")
    with pytest.raises(InputError, match="cannot be combined"):
        run_batch(p, tmp_path / "out", workers=2, scheduler="tcp://127.0.0.1:1")
    with pytest.raises(InputError, match="not a positive integer"):
        run_batch(p, tmp_path / "out", workers=0)
    with pytest.raises(InputError, match="non-negative"):
        run_batch(p, tmp_path / "out", seed=-2)
