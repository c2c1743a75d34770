"""Campaign configuration (``pqrshear run``): the shared sections plus the simulation.

::

    seed          root seed of every random stream
    sim.*         galaxy population, PSF, noise, shear          (SimSection, campaigns only)
    fit.*         galaxy model, PSF fit, pixel, sampler         (pqrshear.config.sections)
    prior.*       the fit's priors ("sim": the population's)    (pqrshear.config.sections)
    estimate.*    expansion points, correction, drop rule       (pqrshear.config.sections)
    run.*         task size, workers, Dask scheduler or cluster (CampaignRun)

The ``sim`` defaults are the paper's choices (Sheldon 2014, section 3; FACTS.md); the
shared sections' defaults are the package's (the fast sampler, the pixel's box in the PSF)
and the paper's configurations in ``configs/paper/`` set the paper's fit explicitly.
:func:`load_config` reads YAML onto these defaults, applies ``key=value`` overrides and
validates everything: an unknown key, a value of the wrong type or a bad value raises
:class:`~pqrshear.errors.ConfigError` whose ``.key`` is the dotted key.  Without a file it
gives the built-in *default campaign* (:data:`DEFAULT_CAMPAIGN`: a few thousand
noise-cancelled pairs at S/N 50); ``configs/default.yaml`` lists it in full.

Two hashes identify a configuration (:meth:`Config.hash`): the *science hash* leaves out
the keys that cannot change any catalog row (``sim.n_pairs``, which a campaign may grow,
and the executor settings ``run.n_workers``, ``run.scheduler``, ``run.cluster``,
``run.progress``) and is taken in the format-1 layout (:mod:`.compat`), so committed
campaigns keep theirs; a campaign directory accepts a configuration only with its science
hash.
"""

from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass
from typing import Any

from ..sim.spec import BACKENDS, PSF_PROFILES, SIM_MODELS, SIZE_UNDER_SHEAR
from .compat import hash_form
from .moments import AUTO, MOMENTS_METHOD, CampaignMoments
from .schema import (
    ConfigTree,
    check_bool,
    check_choice,
    check_float,
    check_int,
    check_shear,
    config_field,
    fail,
    read_yaml,
)
from .sections import (
    FROM_SIM,
    MAX_OBJECTS,
    TRUTH,
    EstimateSection,
    FitSection,
    PriorSection,
    RunSection,
    check_correction_sampler,
    method_field,
    section,
)

__all__ = ["Config", "SimSection", "CampaignRun", "DEFAULT_CAMPAIGN", "EXECUTOR_KEYS",
           "load_config", "config_from_dict", "stored_config", "apply_overrides",
           "describe_defaults"]

#: keys that cannot change a catalog row; left out of the science hash
EXECUTOR_KEYS = ("sim.n_pairs", "run.n_workers", "run.scheduler", "run.cluster", "run.progress")

#: overrides of the defaults that make the built-in default campaign (``pqrshear run``)
DEFAULT_CAMPAIGN: dict[str, Any] = {
    "sim": {"n_pairs": 4000, "s2n": 50.0, "noise_cancel": True},
    "run": {"pairs_per_task": 50},
}


def _at_most(key, value, maximum):
    if value > maximum:
        fail(key, f"must be <= {maximum}", value)
    return value


@dataclass(frozen=True)
class SimSection:
    """``sim``: the simulated ring-pair population (paper section 3; campaigns only)."""

    model: str = config_field("exp", "galaxy profile: exp (Sersic n=1), dev (n=4), gauss, "
                              "or bd (bulge + disk; fit.model must then be named)",
                              lambda k, v: check_choice(k, v, SIM_MODELS))
    bulge_fraction: float = config_field(
        0.3, "flux fraction of the bulge of sim.model bd (its half-light radius is half "
        "the disk's)", lambda k, v: _at_most(k, check_float(k, v, minimum=0.0), 1.0))
    backend: str = config_field(
        "mixture", "renderer: mixture (Gaussian mixtures, nsub x nsub sub-pixels; the "
        "paper's) or galsim (true Sersic, exact pixel)",
        lambda k, v: check_choice(k, v, BACKENDS))
    n_pairs: int = config_field(
        10000, "number of ring pairs (2 objects each); a larger value given again for an "
        "existing campaign extends it", lambda k, v: check_int(k, v, 1, MAX_OBJECTS // 2))
    s2n: float = config_field(
        50.0, "matched S/N of the mean, round galaxy; 'inf' for no noise (the paper's grid "
        "is 10 ... 1000)", lambda k, v: check_float(k, v, positive=True, allow_inf=True))
    shear: tuple = config_field((0.08, 0.0), "constant reduced shear [g1, g2] applied to "
                                "both members",
                                lambda k, v: check_shear(k, v, "[g1, g2]", "|shear|"))
    T_mean: float = config_field(
        4.0, "mean of the log-normal T = <x^2>+<y^2> (pixels^2); 4 gives post-PSF FWHM "
        "about 1.2 x PSF FWHM", lambda k, v: check_float(k, v, positive=True))
    T_scatter: float = config_field(0.3, "fractional scatter (sd/mean) of T",
                                    lambda k, v: check_float(k, v, minimum=0.0, maximum=10.0))
    flux_mean: float = config_field(100.0, "mean of the log-normal flux",
                                    lambda k, v: check_float(k, v, positive=True))
    flux_sd: float = config_field(30.0, "standard deviation of the log-normal flux",
                                  lambda k, v: check_float(k, v, minimum=0.0))
    cen_sigma: float = config_field(0.1, "sigma of the Gaussian centre offsets (pixels), "
                                    "each axis", lambda k, v: check_float(k, v, minimum=0.0))
    shape_sigma: float = config_field(0.3, "sigma of the BA14 shape prior P0 the intrinsic "
                                      "shapes are drawn from",
                                      lambda k, v: check_float(k, v, positive=True))
    psf_T: float = config_field(4.0, "T = 2 sigma^2 of the round Gaussian PSF (pixels^2); "
                                "4 is sigma = sqrt(2) px; the other profiles have its FWHM",
                                lambda k, v: check_float(k, v, positive=True))
    psf: str = config_field(
        "gauss", "PSF profile: gauss (the paper's), moffat or kolmogorov (GalSim, with "
        "sim.backend galsim); drawn with its pixel and given to the fit only as an image; "
        "PSFs with wings need fit.psf_fit lm and fit.psf_ngauss 3 (one EM Gaussian is "
        "flagged as a poor PSF fit)",
        lambda k, v: check_choice(k, v, PSF_PROFILES))
    psf_beta: float = config_field(3.5, "Moffat index beta of sim.psf moffat",
                                   lambda k, v: check_float(k, v, minimum=1.1))
    psf_shape: tuple = config_field((0.0, 0.0), "reduced-shear ellipticity [g1, g2] of the "
                                    "PSF", lambda k, v: check_shear(k, v, "[g1, g2]",
                                                                    "|psf_shape|"))
    psf_noise: float = config_field(
        0.0, "Gaussian noise per pixel of each pair's PSF image, in units of its total flux "
        "(0: noiseless)", lambda k, v: check_float(k, v, minimum=0.0))
    n_epochs: int = config_field(
        1, "exposures per galaxy, fitted jointly: each with its own rotated pixel grid, "
        "PSF and noise at S/N sim.s2n", lambda k, v: check_int(k, v, 1, 64))
    epoch_psf_T_scatter: float = config_field(
        0.1, "fractional log-normal scatter of the exposures' PSF T (n_epochs > 1 or "
        "wcs_distortion > 0)",
        lambda k, v: check_float(k, v, minimum=0.0))
    epoch_psf_shape_sd: float = config_field(
        0.02, "sigma of each component of the exposures' PSF ellipticity about "
        "sim.psf_shape (n_epochs > 1 or wcs_distortion > 0; at most 0.1, ellipticities "
        "clipped to |g| <= 0.5)",
        lambda k, v: _at_most(k, check_float(k, v, minimum=0.0), 0.1))
    wcs_distortion: float = config_field(
        0.0, "r.m.s. of a random shear and scale change of each exposure's local WCS on top "
        "of its rotation; above 0 every pair gets its own WCS and PSF draw also for "
        "n_epochs 1 (at most 0.1)",
        lambda k, v: _at_most(k, check_float(k, v, minimum=0.0), 0.1))
    mask_fraction: float = config_field(
        0.0, "fraction of each exposure's pixels masked at random, plus one bad column "
        "(weight 0, garbage in the image); above 0 every pair gets its own exposure draw "
        "also for n_epochs 1 (at most 0.2)",
        lambda k, v: _at_most(k, check_float(k, v, minimum=0.0), 0.2))
    nsub: int = config_field(16, "sub-pixels per axis of the mixture renderer",
                             lambda k, v: check_int(k, v, 1, 256))
    stamp_nsigma: float = config_field(5.0, "stamp half-size in sigma of the mean convolved "
                                       "galaxy", lambda k, v: check_float(k, v, positive=True))
    stamp_size: int | None = config_field(
        None, "stamp side in pixels; null = from stamp_nsigma",
        lambda k, v: None if v is None else check_int(k, v, 3, 4096))
    noise_cancel: bool = config_field(
        False, "second member's noise = first member's rotated by 90 degrees (cancels the "
        "pair's noise-driven scatter)", check_bool)
    size_under_shear: str = config_field(
        "T", "T: the drawn T is the sheared galaxy's trace, the fitted parameter (the "
        "paper's); area: the shear keeps the area, as lensing does",
        lambda k, v: check_choice(k, v, SIZE_UNDER_SHEAR))
    paired_shear: bool = config_field(
        False, "render every pair twice, sheared by +shear and by -shear (the same galaxies "
        "and noise) and estimate m from (s(+) - s(-)) / 2: the scatter common to both "
        "cancels", check_bool)


@dataclass(frozen=True)
class CampaignRun(RunSection):
    """``run``: how a campaign is split into tasks and where they run."""

    pairs_per_task: int = config_field(100, "ring pairs per task (one FITS catalog and one "
                                       "partial-sum file each)",
                                       lambda k, v: check_int(k, v, 1, 10**6))


@dataclass(frozen=True)
class Config(ConfigTree):
    """A complete, validated campaign configuration.

    Build with :func:`load_config` or :func:`config_from_dict`; never mutate (use
    :meth:`replace`).
    """

    COMMAND = "campaign"
    PROFILE = DEFAULT_CAMPAIGN
    EXECUTOR_KEYS = EXECUTOR_KEYS

    seed: int = config_field(314159, "root seed; task k uses SeedSequence(seed, "
                             "spawn_key=(k,))", lambda k, v: check_int(k, v, 0, 2**63 - 1))
    method: str = method_field()
    sim: SimSection = section(SimSection, "simulation")
    fit: FitSection = section(FitSection, "fitting")
    prior: PriorSection = section(PriorSection, "priors")
    estimate: EstimateSection = section(EstimateSection, "shear estimate")
    moments: CampaignMoments = section(CampaignMoments, "Fourier moments with templates "
                                       "(method moments)")
    run: CampaignRun = section(CampaignRun, "execution")

    @property
    def fit_model(self) -> str:
        """The model fitted (``fit.model``, or ``sim.model`` when that is null)."""
        return self.fit.model or self.sim.model

    @property
    def stencil_center(self) -> tuple:
        """The stencil centre (``estimate.center``; ``truth``: ``sim.shear``)."""
        c = self.estimate.center
        return tuple(self.sim.shear) if c == TRUTH else tuple(c)

    def half_points(self, sign: float = 1.0):
        """The (10, 2) expansion points of the ``+shear`` half (``sign`` 1: zero, then the
        stencil about :attr:`stencil_center`) or of the ``-shear`` half (about minus it)."""
        import numpy as np

        from ..estimate.points import expansion_points

        center = np.asarray(self.stencil_center, dtype=np.float64)
        return expansion_points(sign * center, self.estimate.stencil_step)

    def expansion_points(self):
        """Every expansion point the campaign measures at: the ``+shear`` half's, then
        (``sim.paired_shear``) those of the ``-shear`` half it does not share (zero is
        shared: 19 points)."""
        import numpy as np

        points = self.half_points(1.0)
        if self.sim.paired_shear:
            new = [p for p in self.half_points(-1.0)
                   if not np.any(np.all(np.abs(points - p) < 1e-12, axis=1))]
            if new:
                points = np.concatenate([points, np.array(new)])
        return points

    @property
    def shape_sigma(self) -> float:
        """The estimator's BA14 width (``prior.shape_sigma``, ``sim``: ``sim.shape_sigma``)."""
        s = self.prior.shape_sigma
        return self.sim.shape_sigma if s == FROM_SIM else float(s)

    @property
    def size_variable(self) -> str:
        """What the T prior describes (``prior.size``, ``sim``: ``sim.size_under_shear``)."""
        v = self.prior.size
        return self.sim.size_under_shear if v == FROM_SIM else v

    def joint_prior(self):
        """The fit's priors (:class:`~pqrshear.priors.JointPrior`): ``prior.*``, where
        ``sim`` takes the simulated population's distribution (the paper: the priors equal
        the true distributions)."""
        from ..priors import JointPrior

        s, p = self.sim, self.prior

        def value(key, sim_value):
            v = getattr(p, key)
            return sim_value if v == FROM_SIM else v

        return JointPrior.from_numbers(
            value("cen_sigma", s.cen_sigma), value("T_mean", s.T_mean),
            value("T_sd", s.T_scatter * s.T_mean), value("flux_mean", s.flux_mean),
            value("flux_sd", s.flux_sd), self.shape_sigma, self.size_variable)

    def warnings(self) -> list[str]:
        """Settings that will make a run useless, said before it starts (not errors: a
        run may want to show exactly that)."""
        out = []
        if self.method == "fit" and self.sim.psf != "gauss" and self.fit.psf_ngauss == 1:
            out.append(f"sim.psf {self.sim.psf} with fit.psf_ngauss 1: one Gaussian cannot "
                       "fit a PSF with wings, so every object will be flagged PSF_FIT_FAILED "
                       "and rejected; measure's default is fit.psf_fit lm, fit.psf_ngauss 3 "
                       "and fit.pixel_integration box")
        return out

    def _hash_dict(self, science: bool) -> dict:
        d = self.science_dict() if science else self.to_dict()
        # the same science whether written as sim or as the value it takes
        d["prior"]["size"] = self.size_variable
        if d.get("method") != MOMENTS_METHOD:  # the section changes nothing then
            d.pop("moments", None)
        return hash_form(d)

    def _cross_check(self) -> Config:
        if self.prior.size is None:
            fail("prior.size", "must be stated in a campaign: sim (the simulation's "
                 "sim.size_under_shear), T, area or det", None)
        c = self.stencil_center
        reach = math.hypot(*c) + math.sqrt(2.0) * self.estimate.stencil_step
        if reach >= 1.0:
            fail("estimate.stencil_step", "the stencil around the centre leaves |s| < 1",
                 self.estimate.stencil_step)
        if self.sim.model == "bd" and self.fit.model is None:
            fail("fit.model", "sim.model bd (bulge + disk) needs the fitted model named: "
                 "fit.model exp, dev, bdf (the bulge fraction fitted) or bd:F", None)
        if self.run.scheduler is not None and self.run.cluster is not None:
            fail("run.cluster", "give run.scheduler or run.cluster, not both", "both set")
        check_correction_sampler(self)
        if self.method == MOMENTS_METHOD:
            self._check_moments()
        return self

    def _check_moments(self) -> None:
        m = self.moments
        m.selection()  # flux_min < flux_max
        if self.sim.n_epochs != 1:
            fail("sim.n_epochs", "method moments measures one exposure per object; set "
                 "sim.n_epochs: 1", self.sim.n_epochs)
        if m.templates == AUTO:
            if m.sigma is None:
                fail("moments.sigma", "templates: auto builds the set and needs the "
                     "weight's sigma (pixels)", None)
            if m.n_templates is None:
                fail("moments.n_templates", "templates: auto draws this many template "
                     "galaxies from the population; give a number", None)


def stored_config(data: dict) -> Config:
    """The configuration stored in a campaign's manifest or catalogs, by any version.

    Keys that did not exist when it was written take the value that reproduces the
    results of that time (:data:`~pqrshear.config.compat.HASH_NEUTRAL`), not today's
    default.
    """
    from .compat import HASH_NEUTRAL
    from .schema import get_dotted, set_dotted

    data = copy.deepcopy(data)
    missing = object()
    for key, neutral in HASH_NEUTRAL.items():
        if get_dotted(data, key, missing) is missing:
            set_dotted(data, key, neutral)
    return Config.from_dict(data, profile=False)


def config_from_dict(data: dict | None, base: dict | None = None) -> Config:
    """Validate a nested dict (e.g. parsed YAML) laid over ``base`` (default: the schema's
    defaults; :func:`load_config` lays the default campaign under a missing file only).

    Raises
    ------
    ConfigError
        Unknown key, wrong type or bad value; ``.key`` is the dotted key.
    """
    from .schema import merge

    merged = merge(dict(base or {}), dict(data or {}), "") if base else data
    return Config.from_dict(merged, profile=False)


def apply_overrides(cfg: Config, overrides) -> Config:
    """A new config with overrides (``{"sim.s2n": 10}`` or ``["sim.s2n=10", ...]``) applied."""
    return cfg.replace(overrides)


def load_config(path: str | os.PathLike | None = None, overrides=()) -> Config:
    """Read a YAML configuration (or the default campaign) and apply overrides.

    Parameters
    ----------
    path : path-like or None
        YAML file laid over the defaults; None gives the built-in default campaign
        (defaults plus :data:`DEFAULT_CAMPAIGN`).
    overrides : iterable of str or mapping
        ``key=value`` strings (``--set``) or a ``{dotted key: value}`` mapping.

    Raises
    ------
    ConfigError
        The file is unusable (``.key`` is None) or a key or value is bad.
    """
    if path is None:
        return Config.from_dict({}, profile=True, overrides=overrides)
    return Config.from_dict(read_yaml(path), profile=False, overrides=overrides)


def describe_defaults() -> list[tuple[str, Any, str]]:
    """``(dotted key, default of pqrshear run without a file, documentation)`` per key."""
    return Config.describe()

