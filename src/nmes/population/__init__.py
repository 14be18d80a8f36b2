"""Virtual subjects (two legs each) and their trial-to-trial variation."""

from nmes.population.subjects import (
    DISTRIBUTIONS,
    SPASTICITY_MEDIAN_NM,
    Cohort,
    TrialVariation,
    generate,
    subject_seed,
    trial_seed,
    trial_variation,
)

__all__ = ["DISTRIBUTIONS", "SPASTICITY_MEDIAN_NM", "Cohort", "TrialVariation", "generate",
           "subject_seed", "trial_seed", "trial_variation"]
