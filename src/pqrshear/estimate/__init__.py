"""The BA14 shear estimate: per-galaxy P, Q, R, additive sums, the iteration, errors, m and c.

Typical use::

    gal = galaxy_pqr(BAPrior(0.3), g1_samples, g2_samples, expand=s0, correction="jackknife")
    sums = PQRSums.from_galaxies(gal, pair_ids)        # additive across tasks
    shear, cov = sums.shear()
    jk = jackknife_shear(gal, pair_ids)                 # errors for ring tests

Modules, in the order data flows: :mod:`.pergalaxy` (per-galaxy terms), :mod:`.points`
(the stored expansion points), :mod:`.sums` (the keep rule, :class:`PQRSums`,
:class:`BlockSums`), :mod:`.linalg` (the 2x2 solve), :mod:`.iterate` (Newton's method for
the expansion point, exact), :mod:`.stencil` (the same on stored stencil sums),
:mod:`.resample` (jackknife, bootstrap), :mod:`.ensemble` (estimates from sums),
:mod:`.bias` (m, c, the quadratic coefficient), :mod:`.naive` (naive estimators).
"""

from .bias import BiasResult, bias_linear, bias_single, m_and_c, quadratic_bias
from .ensemble import (
    METHODS,
    combine_estimates,
    estimate,
    estimate_at_point,
    estimate_iterate,
    shear_from_pqr,
)
from .iterate import IterationResult, iterate_shear
from .naive import NaiveEstimate, mean_ml_shape, mean_sample_means
from .pergalaxy import GalaxyPQR, galaxy_pqr, pqr_terms
from .points import CENTER_INDEX, N_POINTS, ZERO_INDEX, expansion_points
from .resample import (
    ResampleResult,
    bootstrap_shear,
    jackknife_cov,
    jackknife_shear,
    jackknife_sums,
    unit_sums,
)
from .stencil import stencil_fixed_point
from .sums import BlockSums, PQRSums, ensemble_sums, keep_mask

__all__ = [
    "GalaxyPQR", "galaxy_pqr", "pqr_terms",
    "ZERO_INDEX", "CENTER_INDEX", "N_POINTS", "expansion_points",
    "PQRSums", "BlockSums", "keep_mask", "ensemble_sums",
    "IterationResult", "iterate_shear", "stencil_fixed_point",
    "shear_from_pqr", "estimate", "estimate_at_point", "estimate_iterate",
    "combine_estimates", "METHODS",
    "ResampleResult", "jackknife_cov", "unit_sums", "jackknife_shear", "bootstrap_shear",
    "jackknife_sums",
    "BiasResult", "m_and_c", "bias_single", "bias_linear", "quadratic_bias",
    "NaiveEstimate", "mean_ml_shape", "mean_sample_means",
]
