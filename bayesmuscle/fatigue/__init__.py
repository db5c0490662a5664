"""Muscle fatigue: a Hill-type muscle–tendon unit, fatigue laws and protocol files.

* :mod:`~bayesmuscle.fatigue.capacity` -- the fatigue capacity ``c(t)``: the three
  curves (:class:`FatigueCurves`), the incremental law (:func:`simulate_capacity`,
  exact and fast), endurance, the observation link :func:`probe_pi_t`, and the
  three-compartment model (Xia & Frey-Law 2008).
* :mod:`~bayesmuscle.fatigue.hill` -- the isometric Hill-type muscle–tendon unit
  whose maximal isometric force is scaled by ``c`` (:func:`simulate_isometric`).
* :mod:`~bayesmuscle.fatigue.series` -- SERIES.csv / ENDURANCE.csv readers and
  writers and the simulators of the benchmark protocol (a maximal hold, then rest).
* :mod:`~bayesmuscle.fatigue.prior` -- the priors of the fatigue-curve parameters
  (:class:`FatiguePrior`) and the sampled space.
* :mod:`~bayesmuscle.fatigue.probes` -- probes recorded as tap files: MANIFEST.csv,
  each probe's ``Pi_T`` posterior, the protocol simulator writing tap files.
* :mod:`~bayesmuscle.fatigue.posterior` -- the emcee posterior of the fatigue-curve
  parameters (:func:`fit_fatigue`), also end to end from tap recordings
  (:func:`fit_protocol_manifest`); re-exports the names of ``prior``, ``probes``
  and ``plot``.
* :mod:`~bayesmuscle.fatigue.plot` -- the posterior predictive figure
  (:func:`plot_fatigue_fit`) and the session trend (:func:`plot_trend`).
* :mod:`~bayesmuscle.fatigue.wls` -- the weighted least-squares reference
  (:func:`fit_wls`) and the residual Jacobian.
* :mod:`~bayesmuscle.fatigue.identify` -- whether a fit separates fatigue from
  recovery (:class:`IdentifiabilityWarning`).
* :mod:`~bayesmuscle.fatigue.protocols` -- protocol schedules (:class:`Protocol`)
  and a broad simulated family of them.
* :mod:`~bayesmuscle.fatigue.design` -- probe times by expected posterior sd
  (:func:`design_probes`).
* :mod:`~bayesmuscle.fatigue.trend_model`, :mod:`~bayesmuscle.fatigue.trend` --
  the state-space model over sessions (exact Kalman filter and smoother) and its
  fit with a recovery forecast (:func:`fit_trend`, :func:`read_load`).

See ``docs/physics.md`` section 6.
"""

from .capacity import (
    ENDURANCE_POWER_LAW,
    EXACT_LOAD_RANGE,
    REST_RECOVERY_MULTIPLIER,
    THREE_COMPARTMENT_FR,
    CapacityLaw,
    FatigueCurves,
    ThreeCompartmentParameters,
    ThreeCompartmentResult,
    capacity_law,
    capacity_rate,
    endurance_time_s,
    probe_pi_t,
    simulate_capacity,
    simulate_three_compartment,
)
from .design import DesignResult, design_probes
from .hill import (
    STEP_S,
    ActivationDynamics,
    ContractileElement,
    IsometricResult,
    MuscleTendonUnit,
    ParallelElasticElement,
    SeriesTendon,
    StepExcitation,
    simulate_isometric,
    step_excitation,
)
from .identify import IdentifiabilityWarning
from .io import load_fatigue_result, save_fatigue_result
from .plot import plot_trend
from .posterior import (
    FatiguePrior,
    FatigueResult,
    fit_fatigue,
    fit_protocol_manifest,
    plot_fatigue_fit,
)
from .probes import PROBE_MANIFEST_COLUMNS, read_probe_manifest
from .protocols import Protocol
from .series import (
    BENCHMARK_ENDURANCE_LOADS,
    ENDURANCE_HEADER,
    REST_PROBE_OFFSETS_S,
    SERIES_HEADER,
    EnduranceTrials,
    ProbeSeries,
    benchmark_protocol,
    read_endurance,
    read_series,
    simulate_endurance_trials,
    simulate_protocol,
    write_endurance,
    write_series,
)
from .trend import TrainingLoad, TrendResult, fit_trend, read_load
from .wls import WLSFit, fit_wls

__all__ = [
    "BENCHMARK_ENDURANCE_LOADS",
    "ENDURANCE_HEADER",
    "ENDURANCE_POWER_LAW",
    "EXACT_LOAD_RANGE",
    "PROBE_MANIFEST_COLUMNS",
    "REST_PROBE_OFFSETS_S",
    "REST_RECOVERY_MULTIPLIER",
    "SERIES_HEADER",
    "STEP_S",
    "THREE_COMPARTMENT_FR",
    "ActivationDynamics",
    "CapacityLaw",
    "ContractileElement",
    "DesignResult",
    "EnduranceTrials",
    "FatigueCurves",
    "FatiguePrior",
    "FatigueResult",
    "IdentifiabilityWarning",
    "IsometricResult",
    "MuscleTendonUnit",
    "ParallelElasticElement",
    "ProbeSeries",
    "Protocol",
    "SeriesTendon",
    "StepExcitation",
    "ThreeCompartmentParameters",
    "ThreeCompartmentResult",
    "TrainingLoad",
    "TrendResult",
    "WLSFit",
    "benchmark_protocol",
    "capacity_law",
    "capacity_rate",
    "design_probes",
    "endurance_time_s",
    "fit_fatigue",
    "fit_protocol_manifest",
    "fit_trend",
    "fit_wls",
    "load_fatigue_result",
    "plot_fatigue_fit",
    "plot_trend",
    "probe_pi_t",
    "read_endurance",
    "read_load",
    "read_probe_manifest",
    "read_series",
    "save_fatigue_result",
    "simulate_capacity",
    "simulate_endurance_trials",
    "simulate_isometric",
    "simulate_protocol",
    "simulate_three_compartment",
    "step_excitation",
    "write_endurance",
    "write_series",
]
