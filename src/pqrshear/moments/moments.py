"""PSF-corrected Fourier moments of a stamp (Bernstein & Armstrong 2014, "BFD").

Conventions (the one place they are stated; ``docs/moments.md`` derives the rest)
---------------------------------------------------------------------------------
Sky coordinates are ``x = (u, v)`` (``u`` along GalSim's x, :mod:`pqrshear.jacobian`),
sky frequencies ``k = (ku, kv)``.  The transform of a surface brightness ``f`` is

    f~(k) = int d^2x f(x) exp(-i k.x)

so a shift by ``x0`` multiplies it by ``exp(-i k.x0)`` and ``f~(0)`` is the flux.  A
stamp's pixel values ``a_p`` (flux per pixel, pixel centres ``x_p`` relative to the
Jacobian's origin) give ``D(k) = sum_p a_p exp(-i k.x_p)``, the transform of the
pixel-convolved image; dividing by the same sum of the PSF image (normalised to unit sum,
its own origin at the PSF centre) removes the PSF and the pixel, ``I(k) = D(k) / T(k)``.
Pixel frequencies ``(kc, kr)`` (radians per pixel along columns and rows) relate to sky
frequencies by ``(kc, kr) = J^T (ku, kv)``, ``J = [[dudcol, dudrow], [dvdcol, dvdrow]]``.

The weight is the k-sigma weight ``W(k) = (1 - k^2 sigma^2 / (2 N))^N`` for
``k^2 < 2 N / sigma^2`` (zero beyond) and the moments are

    M_a = int d^2k / (2 pi)^2  W(k) F_a(k) I(k)
        = c sum_grid W F_a I,   c = 1 / (nrow ncol abs(det J))

with ``F = 1, k^2, ku^2 - kv^2, 2 ku kv`` (even: ``M_F, M_R, M_+, M_x``) and
``F = i ku, i kv`` (odd: ``M_X, M_Y``).  A source at ``x0`` has ``M_X ~ +x0_u``.  Measuring
about the origin ``x0`` multiplies ``I`` by ``exp(+i k.x0)``; the target is centred by
Newton steps on ``x0`` until ``M_X = M_Y = 0``, with ``d(M_X, M_Y)/dx0 = -1/2 [[M_R + M_+,
M_x], [M_x, M_R - M_+]]``.

Noise: independent pixel noise of variance ``s^2`` gives Gaussian moments with
``Cov(M_a, M_b) = s^2 c^2 nrow ncol Re sum_grid W^2 F_a conj(F_b) / |T|^2``; even and odd
moments are uncorrelated.  ``s^2`` is the mean of ``1/weight`` over the unmasked pixels
(the stationary approximation); masked pixels (zero weight) keep the value the stamp has
there, and above ``max_masked`` of the stamp the covariance is not trusted and the stamp
is flagged ``MOMENTS_MASKED``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import flags as F
from ..errors import MomentsError, ObservationError
from ..jacobian import Jacobian
from ._kernels import newton_centre

__all__ = ["KSigmaWeight", "Moments", "KData", "EVEN_NAMES", "ODD_NAMES", "MOMENT_NAMES",
           "deconvolved_transform", "measure_moments", "moments_of", "moment_covariance",
           "centre_shift"]

EVEN_NAMES = ("MF", "MR", "M1", "M2")
ODD_NAMES = ("MX", "MY")
MOMENT_NAMES = EVEN_NAMES + ODD_NAMES


@dataclass(frozen=True)
class KSigmaWeight:
    """The k-sigma weight ``W = (1 - k^2 sigma^2 / (2N))^N`` on ``k^2 < 2N / sigma^2``.

    Parameters
    ----------
    sigma : float
        Scale in sky units (one value per survey, of the order of the galaxies' size).
    N : int
        Power (>= 3 so that the sheared weight has two continuous derivatives).  Default 8:
        N = 4 (the literature's) aliases its edge into 1.8e-3 of the shear derivatives on a
        48-pixel stamp, N = 8 into 5e-7 (``scripts/moments_aliasing.py``).
    max_deconv : float
        A stamp is flagged ``MOMENTS_PSF_SMALL`` when ``W(k) T(0) / |T(k)|`` exceeds this
        anywhere in the support (the PSF transform is too small where the weight is not).
    max_masked : float
        Largest fraction of zero-weight pixels for which the stationary covariance is
        used; above it the stamp is flagged ``MOMENTS_MASKED``.
    """

    sigma: float = 2.0
    N: int = 8
    max_deconv: float = 5.0
    max_masked: float = 0.02

    def __post_init__(self):
        if not (np.isfinite(self.sigma) and self.sigma > 0):
            raise MomentsError(f"weight sigma must be positive and finite, got {self.sigma}",
                               self.sigma)
        if isinstance(self.N, bool) or int(self.N) != self.N or self.N < 3:
            raise MomentsError(f"weight N must be an integer >= 3, got {self.N}", self.N)
        if not self.max_deconv > 1:
            raise MomentsError(f"max_deconv must be > 1, got {self.max_deconv}",
                               self.max_deconv)
        if not 0 <= self.max_masked < 1:
            raise MomentsError(f"max_masked must be in [0, 1), got {self.max_masked}",
                               self.max_masked)

    @property
    def kmax(self) -> float:
        """Radius of the support, ``sqrt(2N) / sigma``."""
        return float(np.sqrt(2.0 * self.N) / self.sigma)

    def __call__(self, ksq):
        a = self.sigma ** 2 / (2.0 * self.N)
        base = np.clip(1.0 - a * np.asarray(ksq, dtype=np.float64), 0.0, None)
        return base ** self.N


@dataclass
class KData:
    """A stamp's deconvolved transform on the grid points inside a radius.

    Attributes
    ----------
    ku, kv : ndarray (n,)
        Sky frequencies of the kept grid points.
    I : ndarray (n,) complex
        ``D / T`` there (about the Jacobian's origin).
    inv_T2 : ndarray (n,)
        ``1 / |T|^2`` (PSF normalised to unit sum).
    c : float
        ``1 / (nrow ncol |det J|)``, the measure of one grid cell over ``(2 pi)^2``.
    npix : int
        ``nrow ncol``.
    """

    ku: np.ndarray
    kv: np.ndarray
    I: np.ndarray
    inv_T2: np.ndarray
    c: float
    npix: int
    flags: int = 0
    message: str = ""
    masked_fraction: float = 0.0
    noise_var: float = np.nan
    extra: dict = field(default_factory=dict)


@dataclass
class Moments:
    """The measured moments of a stamp.

    Attributes
    ----------
    even : ndarray (4,)
        ``M_F, M_R, M_+, M_x`` at the centre.
    odd : ndarray (2,)
        ``M_X, M_Y`` there (zero after a converged centring).
    cov_even : ndarray (4, 4)
    cov_odd : ndarray (2, 2)
    shift : ndarray (2,)
        The centre ``(u, v)`` relative to the Jacobian's origin, in sky units.
    flags : int
    message : str
    """

    even: np.ndarray
    odd: np.ndarray
    cov_even: np.ndarray
    cov_odd: np.ndarray
    shift: np.ndarray
    flags: int = 0
    message: str = ""
    masked_fraction: float = 0.0


def _sky_matrix(jac: Jacobian) -> np.ndarray:
    """``J`` mapping pixel offsets ``(dcol, drow)`` to ``(u, v)``."""
    return np.array([[jac.dudcol, jac.dudrow], [jac.dvdcol, jac.dvdrow]])


def _same_derivatives(a: Jacobian, b: Jacobian, rtol=1e-9) -> bool:
    x = np.array(a.astuple()[2:])
    y = np.array(b.astuple()[2:])
    return bool(np.all(np.abs(x - y) <= rtol * np.max(np.abs(x))))


def _psf_transform(psf_image, psf_jac, kr, kc):
    """``sum_p psf_p exp(-i (kr drow + kc dcol))`` on the outer grid ``kr x kc``, about the
    PSF's own origin (a direct, separable DFT: the PSF stamp may differ in size)."""
    prow, pcol = psf_image.shape
    er = np.exp(-1j * np.outer(kr, np.arange(prow) - psf_jac.row0))
    ec = np.exp(-1j * np.outer(kc, np.arange(pcol) - psf_jac.col0))
    return er @ psf_image @ ec.T


def _psf_on_grid(psf, shape, kr, kc, keep_r, keep_c, key, psf_cache):
    """The PSF image's unit-sum transform about its origin on the stamp's sub-grid."""
    entry = psf_cache.get(key) if psf_cache is not None else None
    if entry is not None and entry[0] is psf:
        return entry[1]
    total = float(psf.image.sum())
    if not total > 0:
        raise ObservationError(f"the PSF image sums to {total}: it cannot be normalised",
                               total)
    if psf.shape == shape:
        # same grid: an FFT, moved to the PSF's origin
        T = np.fft.fft2(psf.image)[np.ix_(keep_r, keep_c)]
        T = T * np.exp(1j * (kr[:, None] * psf.jacobian.row0
                             + kc[None, :] * psf.jacobian.col0)) / total
    else:
        T = _psf_transform(psf.image, psf.jacobian, kr, kc) / total
    if psf_cache is not None:
        if len(psf_cache) > 64:
            psf_cache.clear()
        psf_cache[key] = (psf, T)
    return T


def _quality(weight: KSigmaWeight, W, absT, pixel_weight):
    """Flags and messages of a small PSF transform and of masking; the masked fraction
    and the mean noise variance of the unmasked pixels."""
    flags, msgs = 0, []
    with np.errstate(divide="ignore"):
        amp = np.where(W > 0, W / absT, 0.0)
    if not np.all(np.isfinite(amp)) or amp.max(initial=0.0) > weight.max_deconv:
        flags |= F.MOMENTS_PSF_SMALL
        msgs.append(f"the PSF transform is too small inside the weight's support: "
                    f"max W T(0)/|T| = {amp.max(initial=np.inf):.3g} > {weight.max_deconv:g}")
    masked = float(np.mean(pixel_weight <= 0))
    if masked > weight.max_masked:
        flags |= F.MOMENTS_MASKED
        msgs.append(f"{100 * masked:.2f} % of the pixels are masked (zero weight), more than "
                    f"{100 * weight.max_masked:.2f} %: the stationary covariance is not valid")
    noise_var = float(np.mean(1.0 / pixel_weight[pixel_weight > 0]))
    return flags, msgs, masked, noise_var


def deconvolved_transform(obs, weight: KSigmaWeight, radius_factor: float = 1.0,
                          psf_cache: dict | None = None) -> KData:
    """The stamp's transform divided by its PSF's, on the grid inside ``radius_factor kmax``.

    Parameters
    ----------
    obs : Observation
        With a PSF observation sharing its Jacobian's derivatives.
    weight : KSigmaWeight
    radius_factor : float
        Keep grid points with ``|k| < radius_factor * kmax`` (templates need room for the
        sheared weight's support).
    psf_cache : dict, optional
        Reused PSF transforms keyed by PSF object and grid (targets sharing a PSF).

    Returns
    -------
    KData
        Flags ``MOMENTS_PSF_SMALL`` (PSF transform too small inside the weight's support),
        ``MOMENTS_MASKED`` (too many zero-weight pixels), ``BAD_INPUT`` (the support reaches
        the grid's Nyquist frequency: sigma too small for the pixel scale).

    Raises
    ------
    MissingPSFError
        No PSF.
    ObservationError
        The PSF's Jacobian differs from the stamp's, or its image has no positive sum.
    """
    psf = obs.require_psf()
    jac = obs.jacobian
    if not _same_derivatives(jac, psf.jacobian):
        raise ObservationError("the PSF and the stamp must share the Jacobian's derivatives "
                               f"(stamp {jac!r}, PSF {psf.jacobian!r})", psf.jacobian)
    nrow, ncol = obs.shape
    J = _sky_matrix(jac)
    kmax = weight.kmax
    flags, msgs = 0, []
    # largest pixel frequency on the support: |(J^T k)_i| <= kmax |J[:, i]|
    kpix_max = kmax * radius_factor * np.hypot(J[0], J[1])
    if np.any(kpix_max >= np.pi):
        flags |= F.BAD_INPUT
        msgs.append(f"the weight's support (kmax {kmax:.3g}) reaches the grid's Nyquist "
                    "frequency: sigma is too small for the pixel scale")
    kr_all = 2.0 * np.pi * np.fft.fftfreq(nrow)
    kc_all = 2.0 * np.pi * np.fft.fftfreq(ncol)
    keep_r = np.abs(kr_all) <= kpix_max[1] + 1e-12
    keep_c = np.abs(kc_all) <= kpix_max[0] + 1e-12
    kr, kc = kr_all[keep_r], kc_all[keep_c]
    # sky frequencies of the sub-grid: (ku, kv) = J^-T (kc, kr)
    Jit = np.linalg.inv(J).T
    KC, KR = np.meshgrid(kc, kr)
    ku = Jit[0, 0] * KC + Jit[0, 1] * KR
    kv = Jit[1, 0] * KC + Jit[1, 1] * KR
    inside = ku * ku + kv * kv < (radius_factor * kmax) ** 2
    D = np.fft.fft2(obs.image)[np.ix_(keep_r, keep_c)]
    D = D * np.exp(1j * (kr[:, None] * jac.row0 + kc[None, :] * jac.col0))
    # keyed by the PSF object (kept in the entry, so that its id cannot be reused) and grid
    key = (id(psf), nrow, ncol, radius_factor, kmax, jac.astuple()[2:])
    T = _psf_on_grid(psf, obs.shape, kr, kc, keep_r, keep_c, key, psf_cache)
    ku, kv, D, T = ku[inside], kv[inside], D[inside], T[inside]
    absT = np.abs(T)
    more_flags, more_msgs, masked, noise_var = _quality(weight, weight(ku * ku + kv * kv),
                                                        absT, obs.weight)
    flags |= more_flags
    msgs += more_msgs
    with np.errstate(divide="ignore", invalid="ignore"):
        I = np.where(absT > 0, D / T, 0.0)
        inv_T2 = np.where(absT > 0, 1.0 / (absT * absT), np.inf)
    return KData(ku=ku, kv=kv, I=I, inv_T2=inv_T2, c=1.0 / (nrow * ncol * abs(jac.det)),
                 npix=nrow * ncol, flags=flags, message="; ".join(msgs),
                 masked_fraction=masked, noise_var=noise_var)


def _filters(ku, kv, W):
    """``W F_a`` for the six moments; the odd ones without their factor ``i``."""
    return np.stack([W, W * (ku * ku + kv * kv), W * (ku * ku - kv * kv), W * 2.0 * ku * kv,
                     W * ku, W * kv])


def _cached_filters(kd: KData, weight: KSigmaWeight):
    key = ("filters", weight.sigma, weight.N)
    filt = kd.extra.get(key)
    if filt is None:
        filt = kd.extra[key] = _filters(kd.ku, kd.kv, weight(kd.ku * kd.ku + kd.kv * kd.kv))
    return filt


def moments_of(kd: KData, weight: KSigmaWeight, shift=(0.0, 0.0)) -> np.ndarray:
    """The six moments ``(M_F, M_R, M_+, M_x, M_X, M_Y)`` about the origin ``shift``."""
    ku, kv = kd.ku, kd.kv
    if shift[0] == 0.0 and shift[1] == 0.0:
        Ik = kd.I
    else:
        Ik = kd.I * np.exp(1j * (ku * shift[0] + kv * shift[1]))
    filt = _cached_filters(kd, weight)
    out = np.empty(6)
    out[:4] = kd.c * (filt[:4] @ Ik.real)
    # Re(i ku I) = -ku Im(I)
    out[4:] = -kd.c * (filt[4:] @ Ik.imag)
    return out


def moment_covariance(kd: KData, weight: KSigmaWeight, noise_var: float | None = None):
    """``(cov_even (4, 4), cov_odd (2, 2))`` for pixel noise of variance ``noise_var``."""
    s2 = kd.noise_var if noise_var is None else float(noise_var)
    filt = _cached_filters(kd, weight)
    scaled = filt * kd.inv_T2
    full = (s2 * kd.c * kd.c * kd.npix) * (scaled @ filt.T)
    return full[:4, :4].copy(), full[4:, 4:].copy()


def centroid_jacobian(even) -> np.ndarray:
    """``d(M_X, M_Y) / d(shift)`` from the even moments at that shift."""
    mr, mp, mx = even[1], even[2], even[3]
    return -0.5 * np.array([[mr + mp, mx], [mx, mr - mp]])


def centre_shift(kd: KData, weight: KSigmaWeight, start=(0.0, 0.0), max_iter: int = 20,
                 tol: float = 1e-10, max_shift: float | None = None):
    """Newton steps on the origin until ``M_X = M_Y = 0`` (compiled: ``_kernels``).

    Returns
    -------
    shift : ndarray (2,)
    moments : ndarray (6,)
        At ``shift``.
    ok : bool
        Converged (step below ``tol / kmax``), with a positive-definite
        ``-d(M_X, M_Y)/d(shift)``, within ``max_shift``.
    """
    filt = _cached_filters(kd, weight)
    shift, m = np.empty(2), np.empty(6)
    ok = newton_centre(kd.ku, kd.kv, np.ascontiguousarray(kd.I.real),
                       np.ascontiguousarray(kd.I.imag), filt, kd.c,
                       np.asarray(start, dtype=np.float64), max_iter, tol / weight.kmax,
                       np.inf if max_shift is None else float(max_shift), shift, m)
    return shift, m, bool(ok)


def measure_moments(obs, weight: KSigmaWeight, psf_cache: dict | None = None,
                    centre: bool = True) -> Moments:
    """Moments of a stamp at its centre (``M_X = M_Y = 0``) with their noise covariance.

    Parameters
    ----------
    obs : Observation
        Stamp with PSF; the weight map is its inverse variance.
    weight : KSigmaWeight
    psf_cache : dict, optional
        See :func:`deconvolved_transform`.
    centre : bool
        Centre the stamp (default); otherwise measure about the Jacobian's origin.

    Returns
    -------
    Moments
        With ``flags`` ``MOMENTS_PSF_SMALL``, ``MOMENTS_MASKED``, ``BAD_INPUT`` (from
        :func:`deconvolved_transform`) or ``MOMENTS_NO_CENTRE`` (the Newton steps did not
        converge within half the stamp).
    """
    kd = deconvolved_transform(obs, weight, psf_cache=psf_cache)
    flags, msgs = kd.flags, [kd.message] if kd.message else []
    if centre:
        half = 0.5 * min(obs.shape) * obs.jacobian.scale
        shift, m, ok = centre_shift(kd, weight, max_shift=half)
        if not ok:
            flags |= F.MOMENTS_NO_CENTRE
            msgs.append("the centroid moments could not be brought to zero (Newton steps on "
                        f"the shift ended at {shift[0]:.3g}, {shift[1]:.3g})")
    else:
        shift = np.zeros(2)
        m = moments_of(kd, weight)
    cov_e, cov_o = moment_covariance(kd, weight)
    return Moments(even=m[:4], odd=m[4:], cov_even=cov_e, cov_odd=cov_o, shift=shift,
                   flags=flags, message="; ".join(msgs), masked_fraction=kd.masked_fraction)
