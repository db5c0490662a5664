"""End to end with the real analysis: stored, loaded back and two sessions compared.

One module fixture runs the real :func:`~bayesmuscle.inference.state.analyze_state`
(3 + 3 simulated taps, a short sampler run)."""

from __future__ import annotations

import dataclasses
import warnings

import pytest

from bayesmuscle import store
from bayesmuscle.errors import InputError
from bayesmuscle.inference.sampling import summarize
from bayesmuscle.inference.state import (
    STATE_SAMPLER_CONFIG,
)

#: A short stage-2 run: enough draws for summaries and comparisons, not converged.
SMALL_CONFIG = dataclasses.replace(
    STATE_SAMPLER_CONFIG,
    n_warmup=20,
    n_steps=50,
    max_steps=50,
    n_keep=800,
    min_draws_per_chain=10,
    progress=False,
)


@pytest.fixture(scope="module")
def real_db(tmp_path_factory, scans):
    """Two sessions of one muscle analysed by the real analyze_state (Pi_T 3.0 -> 3.5)."""
    path = tmp_path_factory.mktemp("real") / "real.sqlite"
    store.init_store(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the short run is not converged
        added = [
            store.add_session(
                path,
                "S01",
                "gastrocnemius",
                session,
                side="L",
                relaxed=scans[i][0],
                tensed=scans[i][1],
                config=SMALL_CONFIG,
                seed=i,
            )
            for i, session in ((0, "2024-05-01"), (5, "2024-05-08"))
        ]
    return path, added


def test_real_analysis_is_stored_and_loaded(real_db):
    path, added = real_db
    assert [a.status for a in added] == ["analysed", "analysed"]
    first = added[0]
    result = store.load_analysis(path, first.analysis_id)
    assert result.model == "joint" and len(result.relaxed) == len(result.tensed) == 3
    assert result.summaries["Pi_T"].to_dict() == first.summaries["Pi_T"]
    draws = store.load_draws(path, first.analysis_id, "Pi_T")
    assert draws.ndim == 2 and summarize(draws).mean == pytest.approx(
        first.summaries["Pi_T"]["mean"]
    )
    assert first.summaries["tensed"]["n_taps"] == 3
    assert abs(first.summaries["Pi_T"]["mean"] - 3.0) < 4 * first.summaries["Pi_T"]["sd"]
    with pytest.raises(InputError, match="no posterior variable 'Pi_x'"):
        store.load_draws(path, first.analysis_id, "Pi_x")
    with pytest.raises(InputError, match="analysis 99"):
        store.load_draws(path, 99, "Pi_T")


def test_real_sessions_compared(real_db):
    path, added = real_db
    cmp_ = store.compare_sessions(
        path,
        "S01",
        "gastrocnemius",
        "2024-05-01",
        "2024-05-08",
        threshold=0.05,
        calibrate=False,
        rng=4,
    )
    assert (cmp_.from_analysis, cmp_.to_analysis) == tuple(a.analysis_id for a in added)
    c = cmp_.changes["Pi_T"]
    # the same numbers as the pure function on the stored draws
    a = store.load_draws(path, added[0].analysis_id, "Pi_T")
    b = store.load_draws(path, added[1].analysis_id, "Pi_T")
    assert c.p_change == store.change_probability(a, b, 0.05).p_change
    assert c.p_increase > c.p_decrease and 0 <= c.p_change <= 1
    assert c.ratio.mean == pytest.approx(b.mean() / a.mean(), rel=0.05)
    d = cmp_.to_dict()
    assert set(d["quantities"]) == {"Pi_d", "Pi_T"}
    assert d["from"]["session"] == "2024-05-01T00:00:00"
    # a missing posterior file is a clear error, and check_store reports it
    post = added[1].posterior_path
    moved = post.with_suffix(".moved")
    post.rename(moved)
    try:
        with pytest.raises(InputError, match=r"posterior file .* is missing"):
            store.compare_sessions(path, "S01", "gastrocnemius", "2024-05-01", "2024-05-08")
        check = store.check_store(path)
        assert not check.ok and check.missing_posteriors == (
            f"{store.posteriors_dir(path).name}/{post.name}",
        )
    finally:
        moved.rename(post)
