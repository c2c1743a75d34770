"""Whether the T prior is in the data's units, checked before a measurement runs.

The built-in priors (:data:`~pqrshear.config.measure.MEASURE_PROFILE`) are the paper's for
unit pixels (``prior.T_mean`` 4, ``prior.T_sd`` 1.2).  The priors are in the Jacobian's
units, so on a sky WCS (0.263 arcsec pixels) the default T prior is about 15 times the PSF's
T and the galaxies': the summed curvature is then not positive definite and ``shear`` reports
a number it marks invalid (measured: docs/tutorials/priors.md).  :func:`prior_units_problem`
looks at the first objects of the input, before anything is fitted, and says so while the
T prior is the built-in one and the data are not in unit pixels: a median pixel scale
``sqrt|det J|`` more than :data:`MAX_SCALE_RATIO` from 1, or a median PSF T (the second
moments of the PSF image's positive pixels, in the Jacobian's units) more than
:data:`MAX_PSF_T_RATIO` from ``prior.T_mean``.  A T prior set to anything else, or turned
off (``prior.T_mean: null``, the deep measurement that ``fit-prior`` reads), is the user's.
"""

from __future__ import annotations

import math

import numpy as np

from ..config.measure import MeasureConfig
from ..fitting.psf import image_moments

__all__ = ["prior_units_problem", "data_scales", "uses_default_T_prior", "MAX_SCALE_RATIO",
           "MAX_PSF_T_RATIO", "N_CHECKED"]

#: a median pixel scale further than this factor from 1 is not unit pixels
MAX_SCALE_RATIO = 2.0
#: a median PSF T further than this factor from prior.T_mean is in other units
MAX_PSF_T_RATIO = 10.0
#: objects read to measure the data's scales (the first readable ones)
N_CHECKED = 20


def uses_default_T_prior(cfg: MeasureConfig) -> bool:
    """True when ``prior.T_mean`` and ``prior.T_sd`` are the built-in unit-pixel values."""
    return cfg.builtin_T_prior


def data_scales(source, read_opts: dict | None = None, n: int = N_CHECKED):
    """Median pixel scale and median PSF T of the first ``n`` readable objects.

    Returns ``(scale, psf_T, n_read)``; NaN when no object could be read.  An object read
    as several exposures contributes its first.
    """
    scales, psf_T = [], []
    for i in range(source.n_objects):
        if len(scales) >= n:
            break
        rec = source.read(i, **(read_opts or {}))
        if rec.obs is None:
            continue
        obs = rec.obs[0] if hasattr(rec.obs, "__getitem__") else rec.obs
        scales.append(obs.jacobian.scale)
        try:
            psf = obs.psf
            T = image_moments(psf.pixels, psf.jacobian.area)[3]
        except Exception:  # noqa: BLE001 - a PSF the fit will flag; not this check's job
            continue
        if math.isfinite(T) and T > 0:
            psf_T.append(T)
    return _median(scales), _median(psf_T), len(scales)


def _median(x) -> float:
    return float(np.median(x)) if x else math.nan


def prior_units_problem(cfg: MeasureConfig, source, read_opts: dict | None = None):
    """A one-line message when the built-in unit-pixel T prior meets data in other units,
    else None (module notes; a method other than the model fit uses no T prior)."""
    if cfg.method != "fit" or cfg.prior.T_mean is None or not uses_default_T_prior(cfg):
        return None
    scale, psf_T, n = data_scales(source, read_opts)
    if n == 0:
        return None
    T_mean = float(cfg.prior.T_mean)
    off_scale = not (1.0 / MAX_SCALE_RATIO <= scale <= MAX_SCALE_RATIO)
    off_psf = math.isfinite(psf_T) and not (
        1.0 / MAX_PSF_T_RATIO <= T_mean / psf_T <= MAX_PSF_T_RATIO)
    if not (off_scale or off_psf):
        return None
    return (f"the default priors are for unit pixels (prior.T_mean {T_mean:g}), but the "
            f"first {n} objects have pixels of {scale:.3g} and a PSF T of {psf_T:.3g} in the "
            "Jacobian's units: the shear would not be valid; measure a deep field with "
            "--set prior.T_mean=null --set prior.flux_mean=null, run pqrshear fit-prior on "
            "it, and measure with --config prior.yaml (docs: Priors from a deep field)")
