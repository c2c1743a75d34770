"""The settings of a galaxy fit as one typed object, shared by the API and the commands.

:class:`FitOptions` holds everything :func:`~pqrshear.fitting.fit_galaxy` needs besides
the galaxy, its model, its priors and the random numbers: the PSF fit, the pixel
response, the sampler and its settings, the model merge.  The configuration builds it
(:meth:`pqrshear.config.FitSection.options`), so that ``FitOptions()`` is what
``pqrshear measure`` fits with by default (``tests/test_fit_options.py`` checks the two
stay one), and :meth:`FitOptions.paper` is the set-up of Sheldon (2014): one Gaussian fitted
to the PSF image by EM, models at pixel centres, the model's own mixture, importance
sampling of the likelihood.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ..errors import PqrshearValueError, check_name
from ..gmix.pixel import PIXEL_INTEGRATIONS
from .psf import MAX_PSF_NGAUSS, PSF_METHODS
from .samplers import TARGETS, check_target

__all__ = ["FitOptions", "SAMPLERS", "NO_SAMPLER"]

#: LM only: no samples (the likelihood is not explored; nothing for P, Q, R)
NO_SAMPLER = "none"
#: the likelihood samplers, by name (the registry ``fit.sampler`` is checked against)
SAMPLERS = ("isample", "emcee", "ensemble", NO_SAMPLER)

#: the importance sampler's settings that ``pqrshear measure`` uses by default
_ISAMPLE_DEFAULTS = {"n_samples": 1000, "df": 4.0, "scale": 1.2, "defensive": 0.1,
                     "shuffle": True, "boundary_width": 0.3, "target": "posterior"}


@dataclass(frozen=True)
class FitOptions:
    """How a galaxy is fitted (everything but the galaxy, model, priors and ``rng``).

    The defaults are those of ``pqrshear measure``; :meth:`paper` gives the paper's.

    Attributes
    ----------
    sampler : {"isample", "emcee", "ensemble", "none"}
        The likelihood sampler (:func:`~pqrshear.fitting.fit_galaxy`).
    sampler_kw : dict
        Its settings (``isample``: :func:`~pqrshear.fitting.sample_importance`; with
        ``target="posterior"`` the fit needs a prior with a shape prior).
    psf_ngauss : int
        Gaussians fitted to each PSF image, 1 to 5.
    psf_method : {"em", "lm", "lm_free"}
        The PSF fit (:func:`~pqrshear.fitting.fit_psf`).
    psf_maxiter, psf_tol : int or None, float or None
        Limits of the PSF fit (None: its defaults).
    pixel_integration : {0, 2, 3, "box"}
        The pixel's response (:mod:`pqrshear.gmix.pixel`).
    merge_tol : float or None
        The sampler's model with its narrowest Gaussians merged (None: the model's own).
    lm_kw : dict
        Extra arguments of :func:`~pqrshear.fitting.fit_lm`.

    Raises
    ------
    UnknownChoiceError
        An unknown sampler, PSF fit, pixel integration or proposal target.
    PqrshearValueError
        Another bad value.
    """

    sampler: str = "isample"
    sampler_kw: dict = field(default_factory=lambda: dict(_ISAMPLE_DEFAULTS))
    psf_ngauss: int = 3
    psf_method: str = "lm"
    psf_maxiter: int | None = None
    psf_tol: float | None = None
    pixel_integration: int | str = "box"
    merge_tol: float | None = 1e-4
    lm_kw: dict = field(default_factory=dict)

    def __post_init__(self):
        check_name("sampler", self.sampler, SAMPLERS)
        check_name("PSF fit", self.psf_method, PSF_METHODS)
        check_name("pixel_integration", self.pixel_integration, PIXEL_INTEGRATIONS)
        if not isinstance(self.sampler_kw, dict) or not isinstance(self.lm_kw, dict):
            raise PqrshearValueError("sampler_kw and lm_kw must be dicts",
                                     value=(self.sampler_kw, self.lm_kw))
        if "prior" in self.sampler_kw:
            raise PqrshearValueError("sampler_kw must not hold 'prior': the samplers get "
                                     "the fit's prior", value=sorted(self.sampler_kw))
        target = self.sampler_kw.get("target")
        if self.sampler == "isample" and target is not None and target not in TARGETS:
            check_target(target, None)  # UnknownChoiceError
        n = self.psf_ngauss
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_PSF_NGAUSS:
            raise PqrshearValueError(f"psf_ngauss must be an integer 1 to {MAX_PSF_NGAUSS}, "
                                     f"got {n!r}", value=n)

    @classmethod
    def paper(cls) -> FitOptions:
        """The paper's fit (Sheldon 2014): one EM Gaussian for the PSF, models at pixel
        centres, the model's own mixture, the importance sampler at its own defaults
        (the likelihood as its target)."""
        return cls(sampler="isample", sampler_kw={}, psf_ngauss=1, psf_method="em",
                   pixel_integration=0, merge_tol=None)

    def replace(self, **changes) -> FitOptions:
        """A copy with ``changes`` (validated)."""
        return dataclasses.replace(self, **changes)

    @property
    def psf_kw(self) -> dict:
        """Keyword arguments of :func:`~pqrshear.fitting.fit_psf` (``box`` aside)."""
        return {"ngauss": self.psf_ngauss, "method": self.psf_method,
                "maxiter": self.psf_maxiter, "tol": self.psf_tol}
