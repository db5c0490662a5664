"""Studies: population effects, left-right asymmetry, covariates, figures and reports.

From each subject's posterior up to a cohort's answer, with the within-subject
uncertainty carried up:

* :mod:`~bayesmuscle.population.hierarchical` -- the hierarchical model over subjects
  (population mean, between-subject sd, shrunken subjects, covariates; normal or
  Student-t tails) and the classical paired analysis next to it;
* :mod:`~bayesmuscle.population.cohort` -- population effects of a reference -> loaded
  condition per site pair and quantity, from an export's condition posteriors;
* :mod:`~bayesmuscle.population.asymmetry` -- the symmetry index Left against Right;
* :mod:`~bayesmuscle.population.figures` -- forest plots, densities, cohort overview;
* :mod:`~bayesmuscle.population.report` -- the one-page HTML report of a subject;
* :mod:`~bayesmuscle.population.pairing` -- how to pair when not told, and the error
  naming the closest State or Pattern when nothing pairs;
* :mod:`~bayesmuscle.population.stored` -- the same from a store: its conditions and
  pairs as tables, a subject's report;
* :mod:`~bayesmuscle.population.simulate` -- simulated cohorts written as a device
  export, with a known population effect and asymmetry.

On the command line: ``bayesmuscle myoton EXPORT --reference R --loaded L
--population``, ``--pair-by side``, ``bayesmuscle db population`` and ``bayesmuscle
report``.
"""

from .cohort import (
    PopulationEffects,
    PopulationRow,
    condition_summaries,
    population_effects,
    subject_info,
)
from .hierarchical import (
    ClassicalResult,
    PopulationFit,
    classical_one_sample,
    estimate_from_draws,
    fit_population,
)
from .quantities import QUANTITIES, Quantity, axis_label

__all__ = [
    "QUANTITIES",
    "ClassicalResult",
    "PopulationEffects",
    "PopulationFit",
    "PopulationRow",
    "Quantity",
    "axis_label",
    "classical_one_sample",
    "condition_summaries",
    "estimate_from_draws",
    "fit_population",
    "population_effects",
    "subject_info",
]
