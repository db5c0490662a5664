"""Reliability of repeated measurements: session values, variance components, ICC/SEM/MDC.

:mod:`~bayesmuscle.reliability.session`
    One condition's value of a device quantity (F, S, D, R, C) with its posterior.
:mod:`~bayesmuscle.reliability.variance`
    The Bayesian variance components of repeated sessions (subjects, occasions,
    between-session variation, each session's own uncertainty) and ICC(2,1),
    ICC(3,1), SEM and MDC95 from them.
:mod:`~bayesmuscle.reliability.design`
    Reliability studies from a device export or a store (``--by date``,
    ``multiscan`` or ``rater``); imported on its own (it sits above the export
    path): ``from bayesmuscle.reliability.design import reliability_table``.
"""

from .session import DEFAULT_RESOLUTION, DEVICE_QUANTITIES, SessionValue, session_value

__all__ = [
    "DEFAULT_RESOLUTION",
    "DEVICE_QUANTITIES",
    "SessionValue",
    "session_value",
]
