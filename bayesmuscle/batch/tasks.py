r"""The analyses of a batch: one picklable task per muscle state, with its seed.

Why a module of its own: :func:`plan_batch` turns manifest rows into
:class:`AnalysisTask` objects, each everything one analysis needs (files, model,
seed, sampler settings, where to write), so that the same task runs unchanged in
a local process or on a Dask worker.

Seeds
    Analysis ``(subject, muscle, side, session)`` gets the integer seed

    .. math:: s = \lfloor \mathrm{SeedSequence}([s_0, w_1, \dots, w_8])
              .\mathrm{generate\_state}(1, \mathrm{uint64}) / 2 \rfloor

    where :math:`s_0` is the batch seed and :math:`w_1..w_8` the eight
    little-endian 32-bit words of the SHA-256 of ``subject``, ``muscle``, ``side``,
    ``session`` joined by ``\x1f`` (:func:`analysis_seed`). It depends on nothing
    else, so the same batch seed gives the same numbers whichever executor ran the
    analysis, on how many workers, in whatever order, and whether it ran in the
    first pass or after a resume. ``analyze_state(..., rng=s)`` on the same taps
    reproduces an analysis on its own.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .._random import labelled_seed
from .._validate import check_model, check_seed
from ..errors import InputError
from ..inference import state as _state
from ..inference.sampling import SamplerConfig
from ..recording import DEFAULT_TAP_DURATION_S
from .manifest import ManifestRow

__all__ = ["AnalysisTask", "analysis_seed", "plan_batch"]

_KEY = ("subject", "muscle", "side", "session")
_ANALYSES = "analyses"


def analysis_seed(base_seed: int, subject: str, muscle: str, side: str, session: str) -> int:
    r"""The seed of one analysis, from the batch seed and the analysis' names.

    :math:`\lfloor \mathrm{SeedSequence}([s_0, w_1..w_8]).\mathrm{generate\_state}(1,
    \mathrm{uint64})_0 / 2\rfloor` with :math:`w_i` the little-endian 32-bit words of
    ``sha256("\x1f".join((subject, muscle, side, session)))`` (module docstring).

    Parameters
    ----------
    base_seed : int
        The batch seed (non-negative).
    subject, muscle, side, session : str
        The analysis' names as in the manifest (stripped).

    Returns
    -------
    int
        A seed in ``[0, 2**63)``, for ``analyze_state(..., rng=seed)``.
    """
    return labelled_seed(base_seed, subject, muscle, side, session)


@dataclasses.dataclass(frozen=True)
class AnalysisTask:
    """Everything one analysis needs, picklable (for process pools and Dask).

    Attributes
    ----------
    subject, muscle, side, session : str
    relaxed, tensed : tuple of str
        Absolute paths of the tap files.
    labels : tuple of (str, str)
        ``(absolute path, file as named in the manifest)`` of every tap (for
        messages and the table).
    lines : tuple of int
        Manifest lines of the taps.
    model : str
        ``"joint"``, ``"shared"`` or ``"decrement"``.
    seed : int
        The analysis' seed (:func:`analysis_seed`).
    base_seed : int
        The batch seed it was derived from.
    config : SamplerConfig
        emcee settings (progress bars off).
    tap_duration_s : float
        Duration of the tap force [s] for reading the files.
    out_dir : str
        The results folder (absolute).
    stem : str
        File name stem of the analysis' netCDF and JSON record.
    fingerprint : str
        SHA-256 of the request (files as named, model, seeds, settings); a record
        with another fingerprint is recomputed.
    """

    subject: str
    muscle: str
    side: str
    session: str
    relaxed: tuple[str, ...]
    tensed: tuple[str, ...]
    labels: tuple[tuple[str, str], ...]
    lines: tuple[int, ...]
    model: str
    seed: int
    base_seed: int
    config: SamplerConfig
    tap_duration_s: float
    out_dir: str
    stem: str
    fingerprint: str

    def __post_init__(self) -> None:
        if self.model not in _state.MODELS:
            raise ValueError(f"model must be one of {', '.join(_state.MODELS)}")
        if not (0 <= self.seed < 2**63 and self.base_seed >= 0):
            raise ValueError("seeds must be non-negative (the analysis seed below 2**63)")
        if not (self.tap_duration_s > 0 and self.stem and Path(self.out_dir).is_absolute()):
            raise ValueError("need a positive tap duration, a stem and an absolute out_dir")
        if dict(self.labels).keys() != {*self.relaxed, *self.tensed}:
            raise ValueError("labels must name exactly the relaxed and tensed files")

    @property
    def key(self) -> tuple[str, str, str, str]:
        """``(subject, muscle, side, session)``."""
        return (self.subject, self.muscle, self.side, self.session)

    @property
    def name(self) -> str:
        """A readable name: ``subject muscle side session``."""
        return " ".join(x for x in self.key if x)

    @property
    def netcdf_path(self) -> Path:
        """Where the posterior is written."""
        return Path(self.out_dir) / _ANALYSES / f"{self.stem}.nc"

    @property
    def record_path(self) -> Path:
        """Where the JSON record is written."""
        return Path(self.out_dir) / _ANALYSES / f"{self.stem}.json"

    def label(self, path: str) -> str:
        """The file as named in the manifest (the path itself if unknown)."""
        return dict(self.labels).get(path, path)


def _safe(text: str, limit: int = 40) -> str:
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", text).strip("-.")[:limit] or "x"


def _stem(key: Sequence[str], model: str) -> str:
    digest = hashlib.sha256("\x1f".join(key).encode("utf-8")).hexdigest()[:10]
    return "_".join([*(_safe(k) for k in key if k), model, digest])


def _check_model(model: str) -> None:
    check_model(model)


def _check_seed(seed: Any) -> int:
    return check_seed(seed, what="--seed")


def plan_batch(
    rows: Sequence[ManifestRow],
    out_dir: str | os.PathLike[str],
    *,
    model: str = "joint",
    seed: int = 0,
    config: SamplerConfig | None = None,
    tap_duration_s: float = DEFAULT_TAP_DURATION_S,
) -> list[AnalysisTask]:
    """Group manifest rows into analyses, one per ``(subject, muscle, side, session)``.

    Parameters
    ----------
    rows : sequence of ManifestRow
        From :func:`read_batch_manifest`.
    out_dir : str or path-like
        The results folder.
    model : {"joint", "shared", "decrement"}, default "joint"
    seed : int, default 0
        The batch seed; each analysis gets :func:`analysis_seed` of it.
    config : SamplerConfig, optional
        emcee settings (default
        :data:`~bayesmuscle.inference.state.STATE_SAMPLER_CONFIG`); progress bars are
        turned off.
    tap_duration_s : float, default 0.015
        Duration of the tap force [s].

    Returns
    -------
    list of AnalysisTask
        In order of each analysis' first row; taps in manifest order.
    """
    _check_model(model)
    seed = _check_seed(seed)
    if not (tap_duration_s > 0 and math.isfinite(tap_duration_s)):
        raise InputError(
            "tap duration",
            f"{tap_duration_s!r} is not a positive duration",
            "give the tap duration in seconds, e.g. 0.015",
        )
    cfg = config if config is not None else _state.STATE_SAMPLER_CONFIG
    cfg = dataclasses.replace(cfg, progress=False)
    cfg_dict = dataclasses.asdict(cfg)
    out = str(Path(out_dir).resolve())
    groups: dict[tuple[str, ...], list[ManifestRow]] = {}
    for r in rows:
        groups.setdefault((r.subject, r.muscle, r.side, r.session), []).append(r)
    tasks = []
    for key, members in groups.items():
        subject, muscle, side, session = key
        request = {
            "key": list(key),
            "model": model,
            "base_seed": seed,
            "relaxed": [r.file for r in members if r.state == "relaxed"],
            "tensed": [r.file for r in members if r.state == "tensed"],
            "config": cfg_dict,
            "tap_duration_s": float(tap_duration_s),
        }
        fingerprint = hashlib.sha256(json.dumps(request, sort_keys=True).encode()).hexdigest()
        tasks.append(
            AnalysisTask(
                subject,
                muscle,
                side,
                session,
                relaxed=tuple(str(r.path) for r in members if r.state == "relaxed"),
                tensed=tuple(str(r.path) for r in members if r.state == "tensed"),
                labels=tuple((str(r.path), r.file) for r in members),
                lines=tuple(r.line for r in members),
                model=model,
                seed=analysis_seed(seed, *key),
                base_seed=seed,
                config=cfg,
                tap_duration_s=float(tap_duration_s),
                out_dir=out,
                stem=_stem(key, model),
                fingerprint=fingerprint,
            )
        )
    return tasks
