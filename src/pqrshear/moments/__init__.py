"""Fourier moments with templates: BA14's second way to a galaxy's P, Q, R ("BFD").

A stamp is compressed to PSF-corrected moments in Fourier space (:mod:`.moments`); a deep
set of noiseless templates, with their moments' shear derivatives (:mod:`.templates`),
turns a target's moments into P, Q, R at the expansion points (:mod:`.pqr`), and a cut
on the flux moment enters the likelihood exactly (:mod:`.selection`);
:class:`~pqrshear.moments.method.MomentMethod` is the measurement method.  Conventions and
derivations: ``docs/moments.md`` and the docstring of :mod:`.moments`.
"""

from .method import MomentMethod
from .moments import (
                      EVEN_NAMES,
                      MOMENT_NAMES,
                      ODD_NAMES,
                      KData,
                      KSigmaWeight,
                      Moments,
                      centre_shift,
                      deconvolved_transform,
                      measure_moments,
                      moment_covariance,
                      moments_of,
)
from .pqr import TemplateSampler
from .selection import FluxSelection, dropped_terms, selection_probability
from .templates import (
    MIN_TEMPLATES,
    Orientation,
    TemplateSet,
    orient_template,
    orientations,
    sheared_filters,
    template_moments,
)

__all__ = ["EVEN_NAMES", "MOMENT_NAMES", "ODD_NAMES", "KData", "KSigmaWeight", "Moments",
           "centre_shift", "deconvolved_transform", "measure_moments", "moment_covariance",
           "moments_of", "MIN_TEMPLATES", "TemplateSet", "sheared_filters",
           "template_moments", "TemplateSampler", "MomentMethod", "Orientation",
           "orientations", "orient_template", "FluxSelection", "selection_probability",
           "dropped_terms"]
