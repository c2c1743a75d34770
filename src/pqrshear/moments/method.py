"""The Fourier-moment measurement method (``name = "moments"``; not yet in the method
registry: it needs a template set, which no configuration section describes yet).

It measures a stamp's moments (:func:`~pqrshear.moments.measure_moments`) and turns them
into P, Q, R at the expansion points with a template set
(:class:`~pqrshear.moments.pqr.TemplateSampler`); it returns them directly as the
result's ``terms``.  The seam (``pqrshear.methods``) owns :class:`MethodResult`.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .. import flags as F
from ..errors import ObservationError, TemplateError
from ..io.columns import Column
from ..methods.base import MethodResult
from .moments import KSigmaWeight, measure_moments
from .pqr import TemplateSampler
from .selection import FluxSelection, dropped_terms
from .templates import MIN_TEMPLATES, TemplateSet

__all__ = ["MomentMethod"]

#: flags after which the moments cannot be used (no terms are computed)
_FATAL = F.BAD_INPUT | F.MOMENTS_PSF_SMALL | F.MOMENTS_MASKED | F.MOMENTS_NO_CENTRE


class MomentMethod:
    """BA14's Fourier moments with a template set.

    Parameters
    ----------
    templates : TemplateSet
        Built at the measurement's expansion points with the same weight.
    weight : KSigmaWeight, optional
        The targets' weight; default the templates'.  Its sigma and N must be theirs
        (``max_deconv`` and ``max_masked`` may differ).
    sigma_cut : float
        Templates farther than this many sigma from a target at every point are skipped.
    min_templates : int
        The set must have at least this many templates.
    min_used : int
        A target that sums fewer templates is flagged ``FEW_TEMPLATES`` (kept).
    correction : {"delta", None}
        Remove the first-order bias of the ratios Q/P and QQ^T/P^2 - R/P that a finite
        template set leaves (:func:`~pqrshear.moments.pqr.delta_corrected`).
    selection : FluxSelection, optional
        Keep targets whose flux moment passes this cut; the others get the P, Q, R of a
        dropped target (``1 - P_sel``, :mod:`pqrshear.moments.selection`) and the flag
        ``NOT_SELECTED``, and stay in the ensemble.
    """

    name: ClassVar[str] = "moments"

    def __init__(self, templates: TemplateSet, weight: KSigmaWeight | None = None,
                 sigma_cut: float = 6.0, min_templates: int = MIN_TEMPLATES,
                 min_used: int = 5, correction: str | None = "delta",
                 selection: FluxSelection | None = None):
        if not isinstance(templates, TemplateSet):
            raise TemplateError(f"templates must be a TemplateSet, got "
                                f"{type(templates).__name__}", templates)
        templates.require(min_templates)
        self.templates = templates
        self.weight = templates.weight if weight is None else weight
        templates.check_compatible(self.weight, templates.points)
        self.sigma_cut = float(sigma_cut)
        self.min_used = int(min_used)
        if correction not in (None, "delta"):
            raise TemplateError(f"correction must be None or 'delta', got {correction!r}",
                                correction)
        self.correction = correction
        if selection is not None and not isinstance(selection, FluxSelection):
            raise TemplateError(f"selection must be a FluxSelection, got "
                                f"{type(selection).__name__}", selection)
        self.selection = selection
        self._dropped: dict = {}
        self._sampler = None
        self._psf_cache: dict = {}

    @classmethod
    def from_config(cls, config) -> MomentMethod:
        """Build from a mapping: ``templates`` (a TemplateSet or the path of a file written by
        :meth:`TemplateSet.write`), and optionally ``sigma_cut``, ``min_templates``,
        ``min_used``, ``max_deconv``, ``max_masked`` (the weight's sigma and N are the
        templates')."""
        config = dict(config)
        known = {"templates", "sigma_cut", "min_templates", "min_used", "max_deconv",
                 "max_masked", "correction"}
        unknown = sorted(set(config) - known)
        if unknown:
            raise TemplateError(f"unknown moments setting(s) {unknown}; known: "
                                f"{sorted(known)}", unknown)
        if "templates" not in config:
            raise TemplateError("the moments method needs 'templates' (a template file)",
                                None)
        templates = config["templates"]
        if not isinstance(templates, TemplateSet):
            templates = TemplateSet.read(templates)
        tw = templates.weight
        weight = KSigmaWeight(sigma=tw.sigma, N=tw.N,
                              max_deconv=config.get("max_deconv", tw.max_deconv),
                              max_masked=config.get("max_masked", tw.max_masked))
        return cls(templates, weight, sigma_cut=config.get("sigma_cut", 6.0),
                   min_templates=config.get("min_templates", MIN_TEMPLATES),
                   min_used=config.get("min_used", 5),
                   correction=config.get("correction", "delta"))

    def columns(self) -> list[Column]:
        return [
            Column("moments", "f8", (6,), doc="Fourier moments M_F, M_R, M_+, M_x, M_X, M_Y "
                                              "at the centre (pqrshear.moments)"),
            Column("moments_cov", "f8", (4, 4), doc="noise covariance of M_F, M_R, M_+, M_x"),
            Column("moments_cov_odd", "f8", (2, 2), doc="noise covariance of M_X, M_Y"),
            Column("moments_shift", "f8", (2,), unit="sky",
                   doc="centre (u, v) where M_X = M_Y = 0, from the Jacobian's origin"),
            Column("n_templates", "i8", doc="templates summed for P, Q, R (within the sigma "
                                            "cut at some expansion point)"),
            Column("masked_fraction", "f8", doc="fraction of zero-weight pixels"),
        ]

    def header(self) -> dict:
        return {"MWSIGMA": (self.weight.sigma, "moments: k-sigma weight sigma (sky)"),
                "MWN": (self.weight.N, "moments: k-sigma weight power N"),
                "MSIGCUT": (self.sigma_cut, "moments: template sigma cut"),
                "MNTEMPL": (len(self.templates), "moments: templates in the set"),
                "MCORR": (str(self.correction), "moments: template ratio-bias correction"),
                **({} if self.selection is None else self.selection.header())}

    def _values(self, mom=None, n_used=0):
        nan = np.nan
        if mom is None:
            return {"moments": np.full(6, nan), "moments_cov": np.full((4, 4), nan),
                    "moments_cov_odd": np.full((2, 2), nan), "moments_shift": np.full(2, nan),
                    "n_templates": 0, "masked_fraction": nan}
        return {"moments": np.concatenate([mom.even, mom.odd]), "moments_cov": mom.cov_even,
                "moments_cov_odd": mom.cov_odd, "moments_shift": mom.shift,
                "n_templates": int(n_used), "masked_fraction": mom.masked_fraction}

    def measure(self, obs, points, rng=None) -> MethodResult:
        """Moments of ``obs`` and their P, Q, R at ``points`` (the templates' points).

        ``rng`` is not used (the method draws no random numbers).
        """
        self.templates.check_compatible(self.weight, points)
        if not hasattr(obs, "image"):   # an ObservationList
            if len(obs) != 1:
                return MethodResult(F.BAD_INPUT, "the moment method measures one exposure; "
                                    f"got {len(obs)}", self._values(), n_epochs=0)
            obs = obs[0]
        if not obs.has_psf:
            return MethodResult(F.NO_PSF, "the moment method needs the PSF image",
                                self._values())
        try:
            mom = measure_moments(obs, self.weight, psf_cache=self._psf_cache)
        except ObservationError as exc:   # the PSF cannot be used with this stamp
            return MethodResult(F.PSF_BAD_IMAGE, str(exc), self._values())
        if mom.flags & _FATAL:
            return MethodResult(mom.flags, mom.message, self._values(mom))
        if self.selection is not None and not self.selection.keeps(mom.even[0]):
            return self._not_selected(mom)
        if self._sampler is None:
            self._sampler = TemplateSampler(self.templates, mom.cov_even, self.sigma_cut)
        P, Q, R, n_used = self._sampler.pqr(mom.even, mom.cov_even,
                                            correction=self.correction)
        flags, msgs = mom.flags, [mom.message] if mom.message else []
        if n_used < self.min_used:
            flags |= F.FEW_TEMPLATES
            msgs.append(f"only {n_used} templates within {self.sigma_cut:g} sigma "
                        f"(fewer than {self.min_used})")
        if not np.all(P > 0):
            flags |= F.P_NONPOSITIVE
            msgs.append("P = 0 at some expansion point: no template near the target")
        return MethodResult(flags, "; ".join(msgs), self._values(mom, n_used),
                            terms=(P, Q, R))

    def _not_selected(self, mom) -> MethodResult:
        """A dropped target's result: the terms of ``1 - P_sel`` at its flux noise."""
        sigma_flux = float(np.sqrt(mom.cov_even[0, 0]))
        terms = self._dropped.get(sigma_flux)
        if terms is None:
            if len(self._dropped) > 256:
                self._dropped.clear()
            terms = self._dropped[sigma_flux] = dropped_terms(self.templates,
                                                              self.selection, sigma_flux)
        msg = (f"flux moment {mom.even[0]:.4g} outside the selection "
               f"[{self.selection.f_min:g}, {self.selection.f_max:g}]")
        return MethodResult(mom.flags | F.NOT_SELECTED, msg,
                            self._values(mom, len(self.templates)), terms=terms)
