"""The ``moments`` section: the Fourier-moment method's settings (``method: moments``).

One section for campaigns and measurements (:class:`MomentsSection`); campaigns build
their template set themselves by default (:class:`CampaignMoments`, ``templates: auto``),
measurements read one written by ``pqrshear templates``.  The limits and choices are those
of their owners: :class:`~pqrshear.moments.KSigmaWeight` (N, ``max_deconv``,
``max_masked``), :data:`~pqrshear.moments.MIN_TEMPLATES` and
:data:`~pqrshear.moments.method.CORRECTIONS`.  With ``method: fit`` the section changes no
catalog row and is left out of the science hash.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..moments.method import CORRECTIONS, DEFAULT_MIN_USED, DEFAULT_SIGMA_CUT
from ..moments.moments import KSigmaWeight
from ..moments.templates import MIN_TEMPLATES
from .schema import check_bool, check_choice, check_float, check_int, config_field, fail

__all__ = ["MomentsSection", "CampaignMoments", "AUTO", "MOMENTS_METHOD"]

#: ``moments.templates`` of a campaign that builds its own set into its directory
AUTO = "auto"
#: the registry name of the method the section configures
MOMENTS_METHOD = "moments"

_WEIGHT = KSigmaWeight()


def _templates(allow_auto: bool):
    def check(key, v):
        if v is None:
            return None
        if not (isinstance(v, str) and v.strip()):
            fail(key, "must be the path of a template file (pqrshear templates)"
                 + (", auto" if allow_auto else "") + " or null", v)
        if v == AUTO and not allow_auto:
            fail(key, "auto (a set built from the simulated population) exists in "
                 "campaigns only; give the path of a file written by pqrshear templates", v)
        return v
    return check


def _opt_int(minimum, maximum=None):
    return lambda k, v: None if v is None else check_int(k, v, minimum, maximum)


def _deconv(key, v):
    x = check_float(key, v)
    if not x > 1.0:
        fail(key, "must be > 1", v)
    return x


def _masked(key, v):
    x = check_float(key, v, minimum=0.0)
    if not x < 1.0:
        fail(key, "must be < 1", v)
    return x


@dataclass(frozen=True)
class MomentsSection:
    """``moments``: Fourier moments with templates (``method: moments``; docs/moments.md).

    ``sigma`` is in the sky units of the stamps' Jacobians (arcsec for a sky WCS); in
    campaigns those are the simulation's pixels.
    """

    templates: str | None = config_field(
        None, "the template set: a FITS file written by pqrshear templates (campaigns: "
        "auto, a set drawn from the simulated population and built into the campaign "
        "directory); null: none (measure refuses method moments without it)",
        _templates(allow_auto=False))
    sigma: float | None = config_field(
        None, "sigma of the k-sigma weight W(k) = (1 - k^2 sigma^2 / 2N)^N, in the sky "
        "units of the Jacobians (campaigns: pixels); null: the template file's (building "
        "templates needs a number)", lambda k, v: check_float(k, v, positive=True,
                                                             optional=True))
    N: int = config_field(
        _WEIGHT.N, "power N of the k-sigma weight (N = 4 aliases the weight's edge into "
        "1.8e-3 of the shear derivatives on 48-pixel stamps, N = 8 into 5e-7: "
        "docs/moments.md); must be the template file's", lambda k, v: check_int(k, v, 3, 64))
    sigma_cut: float = config_field(
        DEFAULT_SIGMA_CUT, "templates farther than this many sigma of the target's noise "
        "at every expansion point are not summed", lambda k, v: check_float(k, v,
                                                                         positive=True))
    min_templates: int = config_field(
        MIN_TEMPLATES, "a template set with fewer templates is refused",
        lambda k, v: check_int(k, v, 1))
    min_used: int = config_field(
        DEFAULT_MIN_USED, "a target summing fewer templates is flagged FEW_TEMPLATES (kept)",
        lambda k, v: check_int(k, v, 0))
    max_deconv: float = config_field(
        _WEIGHT.max_deconv, "a stamp is flagged MOMENTS_PSF_SMALL where W(k) T(0) / |T(k)| "
        "of its PSF transform T exceeds this inside the weight's support", _deconv)
    max_masked: float = config_field(
        _WEIGHT.max_masked, "a stamp with a larger fraction of zero-weight pixels is "
        "flagged MOMENTS_MASKED", _masked)
    correction: str | None = config_field(
        "delta", "finite-template ratio-bias correction of Q/P and QQ^T/P^2 - R/P: delta "
        "(the delta method on the template sums) or null (plain)",
        lambda k, v: check_choice(k, v, CORRECTIONS))
    template_blocks: int = config_field(
        1, "sum each target over one of this many consecutive blocks of the set (BFD's "
        "subsampling: the cost of a set this many times smaller, the template-sample error "
        "of the whole set; docs/moments.md); each block must hold min_templates",
        lambda k, v: check_int(k, v, 1, 10**6))
    flux_min: float | None = config_field(
        None, "keep targets whose flux moment M_F is at least this (the moments' sky flux "
        "units); the others get the P, Q, R of a dropped target (1 - P_sel) and the flag "
        "NOT_SELECTED and stay in the sums (pqrshear.moments.selection); null: no lower cut",
        lambda k, v: check_float(k, v, optional=True))
    flux_max: float | None = config_field(
        None, "keep targets whose flux moment M_F is at most this; null: no upper cut",
        lambda k, v: check_float(k, v, optional=True))
    n_templates: int | None = config_field(
        None, "building: galaxies (stamps) made into templates, each giving rotations x "
        "(1 + parity) templates; null: every usable stamp of the deep file",
        _opt_int(1, 10**7))
    rotations: int = config_field(
        1, "building: copies of each template turned by 180/rotations degrees, computed "
        "exactly from its transform (isotropises the set: docs/moments.md)",
        lambda k, v: check_int(k, v, 1, 64))
    parity: bool = config_field(
        False, "building: also each template's mirror image (v -> -v)", check_bool)

    def weight(self, sigma: float | None = None) -> KSigmaWeight:
        """The targets' :class:`~pqrshear.moments.KSigmaWeight` (``sigma``: when the
        section's is null, e.g. the template file's)."""
        s = self.sigma if sigma is None else sigma
        if s is None:
            fail("moments.sigma", "is needed to build templates (the k-sigma weight's "
                 "scale, in the sky units of the stamps' Jacobians)", None)
        return KSigmaWeight(sigma=float(s), N=self.N, max_deconv=self.max_deconv,
                            max_masked=self.max_masked)

    def selection(self):
        """The :class:`~pqrshear.moments.selection.FluxSelection` of ``flux_min`` and
        ``flux_max`` (None without either)."""
        if self.flux_min is None and self.flux_max is None:
            return None
        from ..moments.selection import FluxSelection

        lo = -math.inf if self.flux_min is None else self.flux_min
        hi = math.inf if self.flux_max is None else self.flux_max
        if not lo < hi:
            fail("moments.flux_max", f"must be above moments.flux_min ({lo:g})", hi)
        return FluxSelection(f_min=lo, f_max=hi)

    def build_settings(self) -> dict:
        """What a built template set depends on besides the population and the points."""
        return {"sigma": self.sigma, "N": self.N, "n_templates": self.n_templates,
                "rotations": self.rotations, "parity": self.parity}


#: the campaigns' default number of template galaxies: 2,500 x 4 turns = 10,000 templates,
#: the count of the validation rows of docs/moments.md (whose 2,500 x 4 rendered
#: orientations --rotations 4 reproduces)
CAMPAIGN_N_TEMPLATES = 2500


@dataclass(frozen=True)
class CampaignMoments(MomentsSection):
    """``moments`` of a campaign: by default its own template set, an independent noiseless
    draw of the simulated population built into the campaign directory."""

    templates: str | None = config_field(
        AUTO, "the template set: auto (an independent, noiseless draw of the simulated "
        "population, rendered on the simulation's PSF and pixels and built once into "
        "DIR/templates.fits) or the path of a file written by pqrshear templates",
        _templates(allow_auto=True))
    sigma: float | None = config_field(
        2.5, "sigma of the k-sigma weight, in the simulation's pixels (the value of the "
        "validation runs of docs/moments.md)",
        lambda k, v: check_float(k, v, positive=True, optional=True))
    n_templates: int | None = config_field(
        CAMPAIGN_N_TEMPLATES, "template galaxies drawn from the population (auto), each "
        "giving rotations x (1 + parity) templates", _opt_int(1, 10**7))
    rotations: int = config_field(
        4, "copies of each template galaxy turned by 180/rotations degrees (auto)",
        lambda k, v: check_int(k, v, 1, 64))
