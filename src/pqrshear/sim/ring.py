"""Ring-test pairs: a galaxy and its 90-degree rotated partner, both sheared, with noise.

Each pair draws one galaxy from the population of a :class:`~pqrshear.sim.SimSpec`
(intrinsic shape ``g0`` from the BA14 prior, log-normal ``T`` and flux, Gaussian centre
offset in sky coordinates ``(v, u)``).  Member 2 is member 1 with the intrinsic shape
rotated by 90 degrees (``g0 -> -g0``) and the same ``T``, flux and centre; then the same
shear ``s`` acts on both, ``g = (g0 + s) / (1 + conj(s) g0)``, keeping each galaxy's area.

Noise cancellation.  With ``noise_cancel`` member 2's noise field is ``np.rot90`` of member
1's, i.e. the pixel noise rotated by +90 degrees about the stamp centre (the Jacobian
origin; the square stamp and its sub-pixel grid are invariant under this rotation).  A
rotated noise field cancels noise only together with a rotated galaxy: rotating member 1's
noise-free image by 90 degrees gives a galaxy with shape ``-(g0 + s)/(1 + conj(s) g0)``
centred at the rotated offset ``R c``, whereas member 2 has ``(-g0 + s)/(1 - conj(s) g0)``
centred at ``c``.  At zero shear and zero offset member 2 *is* the rotated member 1,
noise included, so a rotation-equivariant fit returns exactly opposite shapes and the pair
cancels both shape noise and pixel noise.  With a shear (not rotated, by design: it is the
signal) and an offset (the paper's set-up keeps it) the two differ at first order in
``s`` and ``c``, so the noise of the pair's mean shape is strongly reduced but not removed.
Each member's noise alone is unchanged by the trick: a permutation of i.i.d. Gaussian
pixels is i.i.d. Gaussian with the same sigma, and both members carry the same uniform
weight.  Only the correlation between the two members changes, and a pair is the unit of
every resampling.

Random streams.  Per pair, in this order: the shape, ``T``, the flux, the centre ``(v, u)``
and two unit-variance noise fields, always, whatever ``s2n`` and ``noise_cancel`` (which
only scale or replace the fields).  The same seed therefore gives the same galaxies and
the same noise pattern at every S/N, with and without noise cancellation.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import numpy as np

from ..errors import PqrshearValueError
from ..jacobian import Jacobian
from ..observation import Observation, ObservationList
from ..priors import BAPrior
from ..shapes import g_to_e, shear_shape
from .backends import backend_from_key, get_backend, trace_from_round
from .noise import (
    PSF_NOISE_FRACTION,
    noise_sigma,
    noisy_psf_observation,
    psf_observation,
    weight_sigma,
)
from .spec import MASKED_VALUE, SimSpec, lognormal_params

__all__ = ["GalaxyTruth", "Pair", "sample_population", "simulate_pair", "simulate_pairs",
           "simulate_sheared_pairs"]


@dataclass(frozen=True, eq=False)
class GalaxyTruth:
    """What went into one simulated image.

    Attributes
    ----------
    g0 : (float, float)
        Intrinsic shape (reduced shear), before the shear.
    g : (float, float)
        Sheared shape, ``shear_shape(g0, shear)``.
    T : float
        The population draw: trace of the intrinsic covariance of the mixture model.
    T_round : float
        Area-equivalent size ``T sqrt(1 - |e0|^2)``, invariant under the shear.
    T_sheared : float
        Trace of the sheared covariance, ``T_round / sqrt(1 - |e|^2)``: the ``T`` of the
        rendered mixture, and what a fit of the right model estimates.
    flux : float
        Total flux (the stamp holds slightly less).
    cen : (float, float)
        Centre offset ``(v, u)`` in sky units from the stamp centre.
    noise_sigma : float
        Standard deviation of the added pixel noise (0 for no noise).
    s2n_true : float
        Matched S/N of the noise-free image, ``sqrt(sum(image^2)) / noise_sigma``
        (``inf`` without noise).
    pars : ndarray, shape (6,)
        ``(v, u, g1, g2, T_sheared, flux)``: the true parameters in the fitter's convention.
    image : ndarray
        The noise-free image (read-only).
    noise : ndarray
        The noise field added to it (read-only).
    """

    g0: tuple[float, float]
    g: tuple[float, float]
    T: float
    T_round: float
    T_sheared: float
    flux: float
    cen: tuple[float, float]
    noise_sigma: float
    s2n_true: float
    pars: np.ndarray
    image: np.ndarray
    noise: np.ndarray


@dataclass(frozen=True, eq=False)
class Pair:
    """A ring pair: two observations, each with the PSF observation attached, and truth.

    Attributes
    ----------
    obs : (Observation, Observation)
        Member 1 and member 2 (intrinsic shape ``g0`` and ``-g0``); ``obs[i].psf`` is the
        PSF image to be fitted, ``obs[i].meta["member"]`` is ``i``.
    truth : (GalaxyTruth, GalaxyTruth)
        Truth of each member.
    shear : (float, float)
        The applied shear.
    psf_T : float
        True ``T`` of the run's (pre-pixel) PSF, ``sim.psf_T`` (a Gaussian's; for a Moffat
        or Kolmogorov PSF the Gaussian of the same FWHM); with exposures of their own
        (``n_epochs > 1`` or ``wcs_distortion``) each exposure's PSF is scaled from it.
    index : int or None
        Position in the :func:`simulate_pairs` sequence.
    """

    obs: tuple[Observation, Observation]
    truth: tuple[GalaxyTruth, GalaxyTruth]
    shear: tuple[float, float]
    psf_T: float
    index: int | None = None

    def __iter__(self):
        return iter(self.obs)


def _check_spec(spec):
    if not isinstance(spec, SimSpec):
        raise PqrshearValueError(f"spec must be a SimSpec, got {type(spec).__name__}", spec)


def _draw_intrinsic(spec, prior, rng):
    """One galaxy: ``g0`` (2,), intrinsic trace ``T``, flux, centre ``(v, u)``."""
    g1, g2 = prior.sample(1, rng)
    mu_T, sig_T = lognormal_params(spec.T_mean, spec.T_scatter * spec.T_mean)
    mu_F, sig_F = lognormal_params(spec.flux_mean, spec.flux_sd)
    T = float(rng.lognormal(mu_T, sig_T))
    flux = float(rng.lognormal(mu_F, sig_F))
    v, u = rng.normal(0.0, 1.0, size=2) * spec.cen_sigma
    return (float(g1[0]), float(g2[0])), T, flux, (float(v), float(u))


def sample_population(spec: SimSpec, n: int, rng=None) -> dict:
    """Draw ``n`` galaxies' intrinsic parameters from the population of ``spec``.

    The same distributions as :func:`simulate_pair` (not the same draws: these are
    vectorised).

    Parameters
    ----------
    spec : SimSpec
    n : int
        Number of galaxies, >= 0.
    rng : numpy.random.Generator or seed, optional
        Passed through :func:`numpy.random.default_rng`.

    Returns
    -------
    dict
        ``g1, g2`` (intrinsic shapes), ``T`` (intrinsic trace), ``flux``, ``v``, ``u``:
        arrays of shape (n,).
    """
    _check_spec(spec)
    n = _check_count(n, "n")
    rng = np.random.default_rng(rng)
    g1, g2 = BAPrior(spec.shape_sigma).sample(n, rng)
    mu_T, sig_T = lognormal_params(spec.T_mean, spec.T_scatter * spec.T_mean)
    mu_F, sig_F = lognormal_params(spec.flux_mean, spec.flux_sd)
    T = rng.lognormal(mu_T, sig_T, size=n)
    flux = rng.lognormal(mu_F, sig_F, size=n)
    cen = rng.normal(0.0, 1.0, size=(n, 2)) * spec.cen_sigma
    return {"g1": g1, "g2": g2, "T": T, "flux": flux, "v": cen[:, 0], "u": cen[:, 1]}


def _readonly(a):
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class _Epoch:
    """One exposure of a multi-epoch pair: its noise fields, PSF and pixel grid."""

    z1: np.ndarray
    z2: np.ndarray
    psf_T: float
    psf_shape: tuple[float, float]
    jacobian: Jacobian
    mask: np.ndarray | None = None  # True: a masked pixel (sim.mask_fraction)

    def backend_key(self, spec):
        return (spec.backend, spec.model, self.psf_T, spec.shape, self.jacobian, spec.nsub,
                (spec.psf, spec.psf_beta, self.psf_shape), spec.bulge_fraction)


def _draw_epochs(spec, rng, z1, z2):
    """The exposures of a pair (``n_epochs > 1`` or ``wcs_distortion > 0``): after the
    pair's usual numbers, the noise fields of exposures 2 to n, then each exposure's PSF
    size factor, PSF ellipticity, rotation of the pixel grid and (``wcs_distortion``) the
    shear and scale of its WCS."""
    fields = [(z1, z2)]
    for _ in range(1, spec.n_epochs):
        a = rng.standard_normal(spec.shape)
        b = rng.standard_normal(spec.shape)
        fields.append((a, np.ascontiguousarray(np.rot90(a)) if spec.noise_cancel else b))
    mu, sig = lognormal_params(1.0, spec.epoch_psf_T_scatter)
    centred = spec.jacobian
    epochs = []
    for a, b in fields:
        factor = float(rng.lognormal(mu, sig))
        d1, d2 = rng.normal(0.0, 1.0, size=2) * spec.epoch_psf_shape_sd
        theta = float(rng.uniform(0.0, 2.0 * math.pi))
        c, si = math.cos(theta) * spec.scale, math.sin(theta) * spec.scale
        if spec.wcs_distortion > 0:  # drawn only then: the runs without it do not change
            lim = 3.0 * spec.wcs_distortion
            s1, s2, k = np.clip(rng.normal(0.0, spec.wcs_distortion, 3), -lim, lim)
            c, si = c * (1.0 + k), si * (1.0 + k)
            # the rotation times the shear [[1 + s1, s2], [s2, 1 - s1]]
            jac = Jacobian(centred.row0, centred.col0, dvdrow=c * (1 + s1) - si * s2,
                           dvdcol=c * s2 - si * (1 - s1), dudrow=si * (1 + s1) + c * s2,
                           dudcol=si * s2 + c * (1 - s1))
        else:
            jac = Jacobian(centred.row0, centred.col0, dvdrow=c, dvdcol=-si, dudrow=si,
                           dudcol=c)
        shape = (spec.psf_shape[0] + float(d1), spec.psf_shape[1] + float(d2))
        norm = math.hypot(*shape)
        if norm > 0.5:  # a far tail of the draw (or a very elliptical sim.psf_shape)
            shape = (0.5 * shape[0] / norm, 0.5 * shape[1] / norm)
        epochs.append(_Epoch(a, b, spec.psf_T * factor, shape, jac))
    return tuple(epochs)


def _draw_mask(spec, rng):
    """A random ``mask_fraction`` of the pixels and one whole column."""
    mask = rng.random(spec.shape) < spec.mask_fraction
    mask[:, int(rng.integers(spec.shape[1]))] = True
    mask.setflags(write=False)
    return mask


def _draw_pair(spec, rng, prior):
    """The random part of a pair: the galaxy and the two noise fields (in stream order),
    then, for several exposures, theirs (:func:`_draw_epochs`), then each exposure's mask
    (``mask_fraction``)."""
    g0, T, flux, cen = _draw_intrinsic(spec, prior, rng)
    z1 = rng.standard_normal(spec.shape)
    z2 = rng.standard_normal(spec.shape)
    if spec.noise_cancel:
        z2 = np.ascontiguousarray(np.rot90(z1))
    own = spec.n_epochs > 1 or spec.wcs_distortion > 0
    epochs = _draw_epochs(spec, rng, z1, z2) if own else None
    if spec.mask_fraction > 0:  # drawn last: the exposures are those of the run without
        if epochs is None:  # the run's own exposure: its grid, PSF and noise
            epochs = (_Epoch(z1, z2, spec.psf_T, tuple(spec.psf_shape), spec.jacobian),)
        epochs = tuple(dataclasses.replace(ep, mask=_draw_mask(spec, rng)) for ep in epochs)
    return g0, T, flux, cen, z1, z2, epochs


def _epoch_psfs(spec, epochs, rng):
    """Each exposure's PSF observation (noisy with ``psf_noise``, drawn in order)."""
    out = []
    for ep in epochs:
        image = backend_from_key(ep.backend_key(spec)).psf()
        sigma = PSF_NOISE_FRACTION * float(image.max())
        obs = Observation(image, np.full(image.shape, 1.0 / (sigma * sigma)), ep.jacobian,
                          meta={"kind": "psf"})
        out.append(_pair_psf(spec, obs, rng))
    return tuple(out)


def _render_pair(spec, draws, shear, psf_obs, sigma, wsigma, index):
    """The pair of ``draws`` under ``shear``: two observations and their truth.

    With several exposures each member is an ObservationList; the truth's image and noise
    are then the first exposure's, and its S/N that of all of them together.
    """
    g0, T, flux, (v, u), z1, z2, epochs = draws
    if epochs is None:
        exposures = [(get_backend(spec), spec.jacobian, psf_obs, z1, z2, None)]
    else:
        exposures = [(backend_from_key(ep.backend_key(spec)), ep.jacobian, pobs, ep.z1, ep.z2,
                      ep.mask) for ep, pobs in zip(epochs, psf_obs, strict=True)]
    e1, e2 = g_to_e(*g0)
    T_round = T * math.sqrt(1.0 - float(e1 * e1 + e2 * e2))
    weight = np.full(spec.shape, 1.0 / (wsigma * wsigma))
    s1, s2 = shear
    obs, truth = [], []
    for member, sign in enumerate((1.0, -1.0)):
        g0m = (sign * g0[0] + 0.0, sign * g0[1] + 0.0)
        gs1, gs2 = shear_shape(g0m[0], g0m[1], s1, s2)
        gs1, gs2 = float(gs1), float(gs2)
        if spec.size_under_shear == "T":
            # the drawn T is the trace of the sheared galaxy, the fitted parameter
            es1, es2 = g_to_e(gs1, gs2)
            T_round = T * math.sqrt(1.0 - float(es1 * es1 + es2 * es2))
        meta = {"member": member} if index is None else {"member": member, "pair": index}
        images, noises, observations, masks = [], [], [], []
        for be, jac, pobs, a, b, mask in exposures:
            image = be.galaxy(gs1, gs2, T_round, flux, v, u)
            noise = sigma * (a if member == 0 else b)
            images.append(image)
            noises.append(noise)
            observed, w = image + noise, weight
            if mask is not None:
                if member == 1 and spec.noise_cancel:  # rotated with the noise it masks
                    mask = np.rot90(mask)
                observed[mask] = MASKED_VALUE
                w = np.where(mask, 0.0, weight)
            masks.append(mask)
            observations.append(Observation(observed, w, jac, psf=pobs,
                                            meta=meta if len(exposures) == 1 else None))
        T_sheared = trace_from_round(T_round, gs1, gs2)
        power = sum(float(np.sum(image * image if mask is None else image[~mask] ** 2))
                    for image, mask in zip(images, masks, strict=True))  # pixels seen
        s2n_true = math.sqrt(power) / sigma if sigma > 0 else math.inf
        truth.append(GalaxyTruth(
            g0=g0m, g=(gs1, gs2), T=T, T_round=T_round, T_sheared=T_sheared, flux=flux,
            cen=(v, u), noise_sigma=sigma, s2n_true=s2n_true,
            pars=_readonly([v, u, gs1, gs2, T_sheared, flux]),
            image=_readonly(images[0]), noise=_readonly(noises[0])))
        obs.append(observations[0] if len(observations) == 1
                   else ObservationList(observations, meta=meta))
    return Pair(obs=tuple(obs), truth=tuple(truth), shear=tuple(shear), psf_T=spec.psf_T,
                index=index)


def _pair_psf(spec, psf_obs, rng):
    """The pair's PSF observation: the run's, with its own noise if ``psf_noise`` (drawn
    after the pair's other numbers, so that the galaxies do not change)."""
    if spec.psf_noise > 0:
        return noisy_psf_observation(psf_obs, spec.psf_noise, rng)
    return psf_obs


def _psf_of_pair(spec, draws, psf_obs, rng):
    if draws[-1] is not None:
        return _epoch_psfs(spec, draws[-1], rng)
    return _pair_psf(spec, psf_obs, rng)


def _make_pair(spec, rng, prior, psf_obs, sigma, wsigma, index):
    draws = _draw_pair(spec, rng, prior)
    return _render_pair(spec, draws, spec.shear, _psf_of_pair(spec, draws, psf_obs, rng),
                        sigma, wsigma, index)


def simulate_sheared_pairs(spec: SimSpec, rng=None, shears=None) -> tuple[Pair, ...]:
    """One ring pair rendered under several shears: the same galaxies and noise fields.

    The paired-shear simulations (``sim.paired_shear``) render each pair under ``+g`` and
    ``-g``: the shape- and noise-driven scatter of the two ensembles is common and
    cancels in ``(s(+g) - s(-g)) / 2``.  The random numbers are those of
    :func:`simulate_pair`, so the first shear's pair is :func:`simulate_pair`'s.

    Parameters
    ----------
    spec : SimSpec
    rng : numpy.random.Generator or seed, optional
    shears : sequence of (float, float), optional
        Default ``(spec.shear, -spec.shear)``.

    Returns
    -------
    tuple of Pair
        One per shear, in order.
    """
    _check_spec(spec)
    rng = np.random.default_rng(rng)
    if shears is None:
        shears = (spec.shear, (-spec.shear[0], -spec.shear[1]))
    draws = _draw_pair(spec, rng, BAPrior(spec.shape_sigma))
    psf_obs, sigma, wsigma = psf_observation(spec), noise_sigma(spec), weight_sigma(spec)
    psf_obs = _psf_of_pair(spec, draws, psf_obs, rng)
    return tuple(_render_pair(spec, draws, tuple(float(x) for x in s), psf_obs, sigma, wsigma,
                              None) for s in shears)


def simulate_pair(spec: SimSpec, rng=None) -> Pair:
    """Simulate one ring pair of ``spec`` (see the module docstring for the design).

    Parameters
    ----------
    spec : SimSpec
        Population, PSF, shear, noise and stamps.
    rng : numpy.random.Generator or seed, optional
        The only source of randomness (through :func:`numpy.random.default_rng`, so a
        Generator is used and advanced in place).

    Returns
    -------
    Pair
        Two observations with the PSF observation attached, and their truth.

    Examples
    --------
    >>> import numpy as np
    >>> from pqrshear.sim import SimSpec, simulate_pair
    >>> pair = simulate_pair(SimSpec(model="exp", s2n=50), np.random.default_rng(1))
    >>> pair.obs[0].shape, pair.truth[1].g0 == tuple(-x for x in pair.truth[0].g0)
    ((21, 21), True)
    """
    _check_spec(spec)
    rng = np.random.default_rng(rng)
    return _make_pair(spec, rng, BAPrior(spec.shape_sigma), psf_observation(spec),
                      noise_sigma(spec), weight_sigma(spec), None)


def simulate_pairs(spec: SimSpec, n_pairs: int, rng=None):
    """Iterate over ``n_pairs`` ring pairs of ``spec``, drawn in sequence from ``rng``.

    ``Pair.index`` and ``obs[i].meta["pair"]`` count from 0.  The arguments are checked
    when this is called, not on the first iteration.

    Parameters
    ----------
    spec : SimSpec
    n_pairs : int
        Number of pairs, >= 0.
    rng : numpy.random.Generator or seed, optional
        As for :func:`simulate_pair`; ``simulate_pairs(spec, n, seed)`` gives the same
        pairs as ``n`` calls of ``simulate_pair`` with one generator made from ``seed``.

    Yields
    ------
    Pair
    """
    _check_spec(spec)
    n_pairs = _check_count(n_pairs, "n_pairs")
    rng = np.random.default_rng(rng)
    prior = BAPrior(spec.shape_sigma)
    psf_obs = psf_observation(spec)
    sigma, wsigma = noise_sigma(spec), weight_sigma(spec)

    def generate():
        for index in range(n_pairs):
            yield _make_pair(spec, rng, prior, psf_obs, sigma, wsigma, index)

    return generate()


def _check_count(n, name):
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 0:
        raise PqrshearValueError(f"{name} must be a non-negative integer, got {n!r}", n)
    return int(n)
