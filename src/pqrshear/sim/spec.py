"""The galaxy population and observing set-up of a ring-test simulation (Sheldon 2014, sec. 3).

:class:`SimSpec` is a frozen, validated description of one simulation run: the galaxy model
and rendering backend, the distributions of size, flux, centre and intrinsic shape, the PSF,
the constant shear, the matched S/N that sets the noise, and the stamp geometry.

Units.  Sizes (``T_mean``, ``psf_T``) are in sky units squared and ``cen_sigma`` in sky
units; with the default pixel scale of 1 these are pixels, as in the paper.

Stamp size.  Every stamp of a run (both pair members and the PSF) has the same, square,
odd size, fixed by the *mean* galaxy: ``n = 2 ceil(stamp_nsigma sigma) + 1`` pixels with
``sigma = sqrt((T_mean + psf_T) / 2) / scale`` the per-axis r.m.s. size of the mean round
galaxy after the PSF.  The defaults give ``sigma = 2`` px and ``n = 21`` (the paper's
"about 2 x 5 sigma").  A fixed size keeps all stamps of a run alike (array batching, the same
weight map); galaxies in the far tail of the size distribution are cut at a smaller
multiple of their own sigma, which loses a little information but biases nothing, because
the fitter models exactly the pixels it is given.  An odd size puts the stamp centre, the
sky origin of the Jacobian at ``((n-1)/2, (n-1)/2)``, on a pixel centre; an explicit even
``stamp_size`` is allowed and then the centre is a pixel corner (``Jacobian.centred`` and
GalSim's ``true_center`` agree either way).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import numbers
from dataclasses import dataclass

from ..errors import ConfigError, ShapeRangeError
from ..gmix.models import MODELS
from ..jacobian import Jacobian

__all__ = ["SimSpec", "BACKENDS", "lognormal_params"]

#: the simulated profiles: the fitted ones and a bulge + disk
SIM_MODELS = (*sorted(MODELS), "bd")
#: rendering backends: the paper's Gaussian mixtures, or GalSim's true Sersic profiles
BACKENDS = ("mixture", "galsim")
PSF_PROFILES = ("gauss", "moffat", "kolmogorov")
SIZE_UNDER_SHEAR = ("T", "area")
MAX_EPOCHS = 64
#: the exposures' PSF ellipticities are clipped to |g| <= 0.5 (a 5-sigma draw at this sd)
MAX_EPOCH_PSF_SHAPE_SD = 0.1
#: the largest sim.wcs_distortion (each draw is clipped at 3 times it)
MAX_WCS_DISTORTION = 0.1
#: the largest sim.mask_fraction
MAX_MASK_FRACTION = 0.2
#: what a masked pixel of a simulated image holds (weight 0: the fit must not see it)
MASKED_VALUE = 1e30


def lognormal_params(mean: float, sd: float) -> tuple[float, float]:
    """``(mu, sigma)`` of ``ln x`` for a log-normal with linear ``mean`` and ``sd``.

    ``mu = ln(mean) - ln(1 + sd^2/mean^2) / 2`` and ``sigma^2 = ln(1 + sd^2/mean^2)``
    (FACTS.md), so that ``E[x] = mean`` and ``sd(x) = sd``.

    Parameters
    ----------
    mean : float
        Linear mean, > 0.
    sd : float
        Linear standard deviation, >= 0 (0 gives the constant ``mean``).
    """
    var_log = math.log1p((sd / mean) ** 2)
    return math.log(mean) - 0.5 * var_log, math.sqrt(var_log)


def _number(value, key, *, positive=False, nonneg=False, allow_inf=False):
    if isinstance(value, bool):
        raise ConfigError(f"{key} must be a number, got {value!r}", value, key=key)
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{key} must be a number, got {value!r}", value, key=key) from None
    if math.isnan(x) or (math.isinf(x) and not (allow_inf and x > 0)):
        raise ConfigError(f"{key} must be finite, got {x}", x, key=key)
    if positive and not x > 0:
        raise ConfigError(f"{key} must be > 0, got {x}", x, key=key)
    if nonneg and not x >= 0:
        raise ConfigError(f"{key} must be >= 0, got {x}", x, key=key)
    return x


def _integer(value, key, minimum):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{key} must be an integer, got {value!r}", value, key=key)
    value = int(value)
    if value < minimum:
        raise ConfigError(f"{key} must be >= {minimum}, got {value}", value, key=key)
    return value


@dataclass(frozen=True)
class SimSpec:
    """One ring-test simulation run: galaxy population, PSF, shear, noise and stamps.

    Parameters
    ----------
    model : {"exp", "dev", "gauss", "bd"}
        Galaxy profile: Sersic n = 1, n = 4, a Gaussian, or ``bd``, a bulge (Sersic n = 4)
        and a disk (n = 1) of one shape, the bulge with half the disk's half-light radius
        and the flux fraction ``bulge_fraction``, as nature makes galaxies (the mixture
        backend renders the mixtures ``bd:F`` of :func:`~pqrshear.gmix.models.model_table`;
        ``fit.model`` must be named: exp, dev, ``bdf`` or ``bd:F``).
    bulge_fraction : float
        Flux fraction of the bulge of ``model="bd"`` (0 to 1).
    backend : {"mixture", "galsim"}
        ``"mixture"`` renders the Gaussian-mixture model (as in the paper) integrated over
        ``nsub x nsub`` sub-pixels; ``"galsim"`` draws GalSim's true profiles with exact
        pixel convolution (needs the ``galsim`` package).
    T_mean : float
        Mean of the log-normal size distribution; ``T = <v^2> + <u^2>`` is the trace of
        the *intrinsic* (pre-shear) covariance of the mixture model (see
        :mod:`pqrshear.sim.backends` for the matching GalSim size).  With the default PSF,
        ``T_mean = 4`` gives the mean galaxy a post-PSF FWHM of 1.281 (exp), 1.130 (dev)
        and 1.414 (gauss) times the PSF's (:func:`~pqrshear.sim.fwhm_ratio`), the paper's
        "about 1.2".
    T_scatter : float
        Fractional scatter of ``T``: its standard deviation is ``T_scatter * T_mean``.
    flux_mean, flux_sd : float
        Linear mean and standard deviation of the log-normal total flux.
    cen_sigma : float
        Standard deviation of the Gaussian centre offset in each of ``v`` and ``u``
        (sky units), relative to the stamp centre.
    shape_sigma : float
        ``sigma`` of the BA14 prior ``P0(g)`` the intrinsic shapes are drawn from.
    psf_T : float
        ``T`` of the round Gaussian PSF (4: ``sigma = sqrt(2)`` pixels); for the other PSF
        profiles, the FWHM is that of this Gaussian (``2.3548 sqrt(psf_T / 2)``).
    psf : {"gauss", "moffat", "kolmogorov"}
        The PSF profile.  ``moffat`` and ``kolmogorov`` need ``backend="galsim"``, which
        draws galaxies and the PSF image with the pixel; the fit sees the PSF only as that
        image.
    psf_beta : float
        Moffat index (> 1.1).
    psf_shape : (float, float)
        Reduced-shear ellipticity of the PSF (area kept), ``|psf_shape| < 1``.
    psf_noise : float
        Gaussian noise per pixel of the PSF image given to the fit, in units of the PSF
        image's total flux (0: noiseless); the PSF observation then has the matching
        weight.
    n_epochs : int
        Exposures per galaxy (1: one stamp, the paper's).  With more, each exposure has
        its own pixel grid, rotated by a uniform angle about the stamp centre, its own
        PSF (size ``psf_T`` times a log-normal factor of fractional scatter
        ``epoch_psf_T_scatter``, ellipticity ``psf_shape`` plus Gaussian components of
        ``epoch_psf_shape_sd``) and its own noise at the run's level, so every exposure
        has the S/N ``s2n``; the fit sees an :class:`~pqrshear.ObservationList`.
    epoch_psf_T_scatter, epoch_psf_shape_sd : float
        The exposures' PSF variations (``n_epochs > 1`` or ``wcs_distortion > 0``);
        ``epoch_psf_shape_sd <=
        0.1`` and each exposure's PSF ellipticity is clipped to ``|g| <= 0.5``.
    wcs_distortion : float
        Each exposure's local WCS, besides its rotation, gets a random shear (two
        Gaussian components) and a scale factor ``1 + N(0, wcs_distortion)``, as field
        distortion and the tangent-plane projection give real images (at most 0.1).
        Above 0 the exposures are drawn also for ``n_epochs = 1``: every pair then has its
        own pixel grid and PSF draw (the fit sees one Observation).  The galaxies are the
        same as without it.
    mask_fraction : float
        Each exposure loses this fraction of its pixels at random and, above 0, one whole
        column (a bad column), as cosmic rays, detector defects and neighbours' masks
        take them: weight 0 there and the image set to :data:`MASKED_VALUE`, which the fit
        must ignore (at most 0.2).  The pair's second member has the first's mask, rotated
        by 90 degrees with its noise when ``noise_cancel``.  The masks are drawn after
        every other number, so the galaxies, grids and PSFs are those of the run without
        masks; with one exposure and no ``wcs_distortion`` the exposure is the run's own
        (its grid and PSF).
    shear : (float, float)
        Constant reduced shear applied to both pair members, ``|shear| < 1``.
    s2n : float
        Matched S/N of the mean, round galaxy, which sets one noise level for the whole run;
        ``inf`` for no noise.
    noise_cancel : bool
        Give pair member 2 the 90-degree rotation of member 1's noise field
        (see :func:`pqrshear.sim.simulate_pair`).  The cancellation is exact on square
        pixels; a sheared WCS (``wcs_distortion``) or a PSF of its own per exposure makes
        the rotated pixels differ from a rotation on the sky, which costs precision, not
        accuracy.
    size_under_shear : {"T", "area"}
        What the shear does to the size.  ``"T"`` (default, the paper's set-up): the
        drawn ``T`` is the trace of the *sheared* galaxy, the parameter the fit measures,
        so the fit's T prior is exactly the distribution of the fitted parameter.
        ``"area"``: the shear keeps the area (the drawn ``T`` is the intrinsic trace and
        the sheared trace is ``T_round / sqrt(1 - |e|^2)``), as lensing does; the sheared
        sizes then correlate with the intrinsic shapes at first order in the shear, the
        shape-blind T prior no longer matches them, and at low S/N, where that prior
        matters, the shear is biased by several per cent (measured in the README).
    nsub : int
        Sub-pixels per side for the mixture backend (16 in the paper).
    scale : float
        Pixel scale (sky units per pixel).
    stamp_size : int or None
        Side of the square stamps in pixels; None for the rule in the module docstring.
    stamp_nsigma : float
        Half-width of the stamp in units of the mean galaxy's post-PSF sigma (rule only).

    Raises
    ------
    ConfigError
        Unknown model or backend, ``backend="galsim"`` without GalSim, a non-numeric,
        non-finite or out-of-range number (``T_mean <= 0``, ``s2n <= 0``, ``nsub < 1``,
        ...) or a non-boolean ``noise_cancel``; ``.key`` names the field.
    ShapeRangeError
        ``|shear| >= 1`` or a non-finite shear.
    """

    model: str = "exp"
    backend: str = "mixture"
    bulge_fraction: float = 0.3
    T_mean: float = 4.0
    T_scatter: float = 0.3
    flux_mean: float = 100.0
    flux_sd: float = 30.0
    cen_sigma: float = 0.1
    shape_sigma: float = 0.3
    psf_T: float = 4.0
    psf: str = "gauss"
    psf_beta: float = 3.5
    psf_shape: tuple[float, float] = (0.0, 0.0)
    psf_noise: float = 0.0
    n_epochs: int = 1
    epoch_psf_T_scatter: float = 0.1
    epoch_psf_shape_sd: float = 0.02
    wcs_distortion: float = 0.0
    mask_fraction: float = 0.0
    shear: tuple[float, float] = (0.08, 0.0)
    s2n: float = 100.0
    noise_cancel: bool = False
    size_under_shear: str = "T"
    nsub: int = 16
    scale: float = 1.0
    stamp_size: int | None = None
    stamp_nsigma: float = 5.0

    def __post_init__(self):
        self._check_model()
        self._check_population()
        self._check_psf()
        self._check_epochs_and_pixels()
        self._check_imaging()
        self._check_shear()

    def _check_model(self) -> None:
        """The galaxy model, the backend and the bulge fraction."""
        put = object.__setattr__
        if not isinstance(self.model, str) or self.model not in SIM_MODELS:
            raise ConfigError(f"unknown model {self.model!r}; choose one of {SIM_MODELS}",
                              self.model, key="model")
        if not isinstance(self.backend, str) or self.backend not in BACKENDS:
            raise ConfigError(f"unknown backend {self.backend!r}; choose one of {BACKENDS}",
                              self.backend, key="backend")
        put(self, "bulge_fraction", _number(self.bulge_fraction, "bulge_fraction",
                                            nonneg=True))
        if self.bulge_fraction > 1.0:
            raise ConfigError(f"bulge_fraction must be between 0 and 1, got "
                              f"{self.bulge_fraction}", self.bulge_fraction,
                              key="bulge_fraction")
        if self.backend == "galsim" and importlib.util.find_spec("galsim") is None:
            raise ConfigError("backend='galsim' needs the galsim package (pip install galsim)",
                              self.backend, key="backend")

    def _check_population(self) -> None:
        """The galaxy population's sizes, fluxes, centres and shapes."""
        put = object.__setattr__
        put(self, "T_mean", _number(self.T_mean, "T_mean", positive=True))
        put(self, "T_scatter", _number(self.T_scatter, "T_scatter", nonneg=True))
        put(self, "flux_mean", _number(self.flux_mean, "flux_mean", positive=True))
        put(self, "flux_sd", _number(self.flux_sd, "flux_sd", nonneg=True))
        put(self, "cen_sigma", _number(self.cen_sigma, "cen_sigma", nonneg=True))
        put(self, "shape_sigma", _number(self.shape_sigma, "shape_sigma", positive=True))
        put(self, "psf_T", _number(self.psf_T, "psf_T", positive=True))

    def _check_psf(self) -> None:
        """The PSF profile, its Moffat index and its noise."""
        put = object.__setattr__
        if self.psf not in PSF_PROFILES:
            raise ConfigError(f"psf must be one of {PSF_PROFILES}, got {self.psf!r}",
                              self.psf, key="psf")
        if self.psf != "gauss" and self.backend != "galsim":
            raise ConfigError(f"psf={self.psf!r} needs backend='galsim' (the mixtures render "
                              "Gaussian PSFs only)", self.psf, key="psf")
        put(self, "psf_beta", _number(self.psf_beta, "psf_beta", positive=True))
        if self.psf_beta <= 1.1:
            raise ConfigError(f"psf_beta must be > 1.1, got {self.psf_beta}", self.psf_beta,
                              key="psf_beta")
        put(self, "psf_noise", _number(self.psf_noise, "psf_noise", nonneg=True))

    def _check_epochs_and_pixels(self) -> None:
        """Exposures, their PSFs' scatter, the WCS and the mask."""
        put = object.__setattr__
        put(self, "n_epochs", _integer(self.n_epochs, "n_epochs", 1))
        if self.n_epochs > MAX_EPOCHS:
            raise ConfigError(f"n_epochs must be <= {MAX_EPOCHS}, got {self.n_epochs}",
                              self.n_epochs, key="n_epochs")
        put(self, "epoch_psf_T_scatter", _number(self.epoch_psf_T_scatter,
                                                 "epoch_psf_T_scatter", nonneg=True))
        put(self, "epoch_psf_shape_sd", _number(self.epoch_psf_shape_sd,
                                                "epoch_psf_shape_sd", nonneg=True))
        if self.epoch_psf_shape_sd > MAX_EPOCH_PSF_SHAPE_SD:
            raise ConfigError(f"epoch_psf_shape_sd must be <= {MAX_EPOCH_PSF_SHAPE_SD} (PSF "
                              f"ellipticities stay well inside |g| < 1), got "
                              f"{self.epoch_psf_shape_sd}", self.epoch_psf_shape_sd,
                              key="epoch_psf_shape_sd")
        put(self, "wcs_distortion", _number(self.wcs_distortion, "wcs_distortion",
                                            nonneg=True))
        if self.wcs_distortion > MAX_WCS_DISTORTION:
            raise ConfigError(f"wcs_distortion must be <= {MAX_WCS_DISTORTION}, got "
                              f"{self.wcs_distortion}", self.wcs_distortion,
                              key="wcs_distortion")
        put(self, "mask_fraction", _number(self.mask_fraction, "mask_fraction", nonneg=True))
        if self.mask_fraction > MAX_MASK_FRACTION:
            raise ConfigError(f"mask_fraction must be <= {MAX_MASK_FRACTION}, got "
                              f"{self.mask_fraction}", self.mask_fraction, key="mask_fraction")

    def _check_imaging(self) -> None:
        """The PSF's shape, the S/N and the stamp's pixels."""
        put = object.__setattr__
        try:
            p1, p2 = (float(x) for x in self.psf_shape)
        except (TypeError, ValueError):
            raise ConfigError(f"psf_shape must be a pair (g1, g2), got {self.psf_shape!r}",
                              self.psf_shape, key="psf_shape") from None
        if not (math.isfinite(p1) and math.isfinite(p2)) or math.hypot(p1, p2) >= 1.0:
            raise ConfigError(f"psf_shape must be finite with |psf_shape| < 1, got "
                              f"({p1}, {p2})", self.psf_shape, key="psf_shape")
        put(self, "psf_shape", (p1, p2))
        put(self, "s2n", _number(self.s2n, "s2n", positive=True, allow_inf=True))
        put(self, "scale", _number(self.scale, "scale", positive=True))
        put(self, "stamp_nsigma", _number(self.stamp_nsigma, "stamp_nsigma", positive=True))
        put(self, "nsub", _integer(self.nsub, "nsub", 1))
        if self.stamp_size is not None:
            put(self, "stamp_size", _integer(self.stamp_size, "stamp_size", 3))

    def _check_shear(self) -> None:
        """The size under shear, the noise cancellation and the shear."""
        put = object.__setattr__
        if self.size_under_shear not in SIZE_UNDER_SHEAR:
            raise ConfigError(f"size_under_shear must be one of {SIZE_UNDER_SHEAR}, got "
                              f"{self.size_under_shear!r}", self.size_under_shear,
                              key="size_under_shear")
        if not isinstance(self.noise_cancel, bool):
            raise ConfigError(f"noise_cancel must be True or False, got {self.noise_cancel!r}",
                              self.noise_cancel, key="noise_cancel")
        try:
            s1, s2 = self.shear
            s1, s2 = float(s1), float(s2)
        except (TypeError, ValueError):
            raise ConfigError(f"shear must be a pair (g1, g2), got {self.shear!r}",
                              self.shear, key="shear") from None
        if not (math.isfinite(s1) and math.isfinite(s2)) or math.hypot(s1, s2) >= 1.0:
            raise ShapeRangeError(f"shear must be finite with |shear| < 1, got ({s1}, {s2})",
                                  (s1, s2))
        put(self, "shear", (s1, s2))

    # derived geometry --------------------------------------------------------
    @property
    def psf_fwhm(self) -> float:
        """FWHM of the PSF (sky units): that of the Gaussian of ``psf_T``."""
        return 2.0 * math.sqrt(2.0 * math.log(2.0)) * math.sqrt(0.5 * self.psf_T)

    @property
    def mean_sigma_pixels(self) -> float:
        """Per-axis r.m.s. size, in pixels, of the mean round galaxy after the PSF."""
        return math.sqrt(0.5 * (self.T_mean + self.psf_T)) / self.scale

    @property
    def size(self) -> int:
        """Side of every stamp of the run, in pixels (see the module docstring)."""
        if self.stamp_size is not None:
            return self.stamp_size
        return 2 * math.ceil(self.stamp_nsigma * self.mean_sigma_pixels) + 1

    @property
    def shape(self) -> tuple[int, int]:
        """``(nrow, ncol)`` of every stamp."""
        return (self.size, self.size)

    @property
    def jacobian(self) -> Jacobian:
        """The stamps' Jacobian: square pixels of side ``scale``, origin at the centre."""
        return Jacobian.centred(self.shape, self.scale)

    @property
    def noisy(self) -> bool:
        """Whether noise is added (``s2n`` finite)."""
        return math.isfinite(self.s2n)

    # convenience -------------------------------------------------------------
    def replace(self, **changes) -> SimSpec:
        """A validated copy with some fields changed (:func:`dataclasses.replace`)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain-``dict`` form (the shear as a list), for configuration files."""
        out = dataclasses.asdict(self)
        out["shear"] = list(self.shear)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> SimSpec:
        """Build from a mapping; an unknown key raises :class:`ConfigError` naming it."""
        names = {f.name for f in dataclasses.fields(cls)}
        for key in data:
            if key not in names:
                raise ConfigError(f"unknown simulation setting {key!r}; known: {sorted(names)}",
                                  data[key], key=key)
        return cls(**data)
