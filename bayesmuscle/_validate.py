"""Checks of the arguments every analysis takes: the model's name and the seed.

One place for them, used by the store, the batch runner and the command line, so that
the same argument gets the same message everywhere.
"""

from __future__ import annotations

from typing import Any, Literal, overload

import numpy as np

from .errors import InputError

__all__ = ["MAX_SEED", "check_model", "check_seed"]

#: Seeds are stored as SQLite integers (signed 64-bit): a seed lies in ``[0, 2^63)``.
MAX_SEED = 2**63 - 1


def check_model(model: str | None, *, allow_none: bool = False) -> None:
    """Refuse a muscle-state model name that :mod:`bayesmuscle.inference.state` lacks.

    Parameters
    ----------
    model : str or None
        The name given.
    allow_none : bool, default False
        Whether ``None`` (no filter on the model) is allowed.

    Raises
    ------
    InputError
        Naming the valid models.
    """
    # imported here: opening a store or building a parser needs no analysis code
    from .inference.state import MODELS

    if not (model is None and allow_none) and model not in MODELS:
        raise InputError("model", f"{model!r} is not a model", f"give one of {', '.join(MODELS)}")


@overload
def check_seed(seed: Any, *, allow_none: Literal[False] = False, what: str = "seed") -> int: ...
@overload
def check_seed(seed: Any, *, allow_none: bool, what: str = "seed") -> int | None: ...
def check_seed(seed: Any, *, allow_none: bool = False, what: str = "seed") -> int | None:
    """A seed as a Python ``int`` in ``[0, 2^63)``.

    Parameters
    ----------
    seed : int, numpy integer or None
        The seed given (``None`` means unseeded, where allowed).
    allow_none : bool, default False
        Whether ``None`` passes (returned as ``None``).
    what : str, default "seed"
        How the seed is named in messages (e.g. ``"--seed"``).

    Returns
    -------
    int or None

    Raises
    ------
    InputError
        For a negative, non-integer or too large seed.
    """
    if seed is None and allow_none:
        return None
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(what, f"{seed!r} is not a non-negative integer", f"give e.g. {what} 0")
    if seed > MAX_SEED:
        raise InputError(what, f"{seed} does not fit 64-bit integers", f"give {what} below 2^63")
    return int(seed)
