"""The BA14 shear estimate: per-galaxy P, Q, R, ensemble sums, resampling errors, m and c.

Typical use::

    gal = galaxy_pqr(BAPrior(0.3), g1_samples, g2_samples, expand=s0, correction="jackknife")
    sums = PQRSums.from_galaxies(gal, pair_ids)        # additive across tasks
    shear, cov = sums.shear()
    jk = jackknife_shear(gal, pair_ids)                 # errors for ring tests
"""

from .bias import BiasResult, bias_linear, bias_single
from .comparison import NaiveEstimate, mean_ml_shape, mean_sample_means
from .ensemble import (
    IterationResult,
    PQRSums,
    ensemble_sums,
    iterate_shear,
    keep_mask,
    shear_from_pqr,
)
from .pergalaxy import GalaxyPQR, galaxy_pqr, pqr_terms
from .resample import (
    ResampleResult,
    bootstrap_shear,
    jackknife_shear,
    jackknife_sums,
    unit_sums,
)

__all__ = [
    "GalaxyPQR",
    "galaxy_pqr",
    "pqr_terms",
    "PQRSums",
    "IterationResult",
    "keep_mask",
    "ensemble_sums",
    "shear_from_pqr",
    "iterate_shear",
    "ResampleResult",
    "unit_sums",
    "jackknife_shear",
    "bootstrap_shear",
    "jackknife_sums",
    "BiasResult",
    "bias_single",
    "bias_linear",
    "NaiveEstimate",
    "mean_ml_shape",
    "mean_sample_means",
]
