"""Explicit random-number handling: one place that turns ``rng`` arguments into generators."""

from __future__ import annotations

import numbers

import numpy as np

__all__ = ["RNGLike", "as_generator", "base_seed", "labelled_seed", "seed_of", "spawn"]

RNGLike = np.random.Generator | int | None


def as_generator(rng: RNGLike) -> np.random.Generator:
    """Return a :class:`numpy.random.Generator` for an ``rng`` argument.

    Parameters
    ----------
    rng : numpy.random.Generator, int or None
        A generator (returned as is, so draws continue its stream), a seed
        (non-negative integer) or ``None`` (fresh OS entropy). The global NumPy
        random state is never used.

    Returns
    -------
    numpy.random.Generator

    Raises
    ------
    TypeError
        If ``rng`` is of another type (for example a legacy ``RandomState``).
    ValueError
        If ``rng`` is a negative integer.
    """
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None:
        return np.random.default_rng()
    if isinstance(rng, numbers.Integral) and not isinstance(rng, bool):
        if rng < 0:
            raise ValueError(f"rng seed must be a non-negative integer, got {rng}")
        return np.random.default_rng(int(rng))
    raise TypeError(
        "rng must be a numpy.random.Generator, a non-negative int seed or None, "
        f"got {type(rng).__name__}"
    )


def seed_of(rng: RNGLike) -> int | None:
    """The integer seed an ``rng`` argument was given as, or ``None`` (to record with results)."""
    if isinstance(rng, numbers.Integral) and not isinstance(rng, bool):
        return int(rng)
    return None


def base_seed(rng: RNGLike) -> int:
    """The base seed of :func:`labelled_seed` for an ``rng`` argument.

    An integer seed of any integer type (``0``, ``numpy.int64(0)``) is its own base
    seed, so both give the same numbers; a generator or ``None`` gives one draw in
    ``[0, 2**62)`` (continuing the generator's stream).

    Raises
    ------
    TypeError, ValueError
        As :func:`as_generator` for an ``rng`` of another type or a negative seed.
    """
    seed = seed_of(rng)
    gen = as_generator(rng)  # checks the argument
    return seed if seed is not None else int(gen.integers(2**62))


def spawn(rng: RNGLike, n: int) -> list[np.random.Generator]:
    """Return ``n`` independent child generators derived from ``rng``.

    Children are derived from the parent's bit generator (``Generator.spawn``), so
    the same seed gives the same children wherever they are used (for example in
    worker processes), independent of execution order.
    """
    return as_generator(rng).spawn(int(n))


def labelled_seed(base_seed: int, *labels: str) -> int:
    r"""A seed for one named piece of work, from a base seed and the work's names.

    :math:`\lfloor \mathrm{SeedSequence}([s_0, w_1..w_8]).\mathrm{generate\_state}(1,
    \mathrm{uint64})_0 / 2\rfloor` with :math:`w_i` the little-endian 32-bit words of
    ``sha256("\x1f".join(labels))``: the same names and base seed give the same seed
    whatever else is analysed, in whatever order, on whichever executor.

    Parameters
    ----------
    base_seed : int
        Non-negative base seed.
    *labels : str
        Names of the piece of work (subject, muscle, side, session, ...).

    Returns
    -------
    int
        A seed in ``[0, 2**63)``.
    """
    if isinstance(base_seed, bool) or not isinstance(base_seed, numbers.Integral) or base_seed < 0:
        raise ValueError(f"base_seed must be a non-negative integer, got {base_seed!r}")
    import hashlib  # here: the command line's start-up does not need it

    text = "\x1f".join(str(x) for x in labels).encode("utf-8")
    words = np.frombuffer(hashlib.sha256(text).digest(), dtype="<u4").tolist()
    state = np.random.SeedSequence([int(base_seed), *words]).generate_state(1, np.uint64)
    return int(state[0]) >> 1
