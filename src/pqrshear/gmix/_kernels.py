"""Compiled kernels of the mixtures: fill, convolve, render and log-likelihood.

Layouts (all float64, C-contiguous):

- mixture ``gm``: shape (ngauss, 6), columns ``p, v, u, irr, irc, icc`` (flux, centre,
  covariance in sky units);
- model table: shape (2, ncomp), rows ``p`` and ``f`` (see :mod:`.models`);
- pixels: shape (4, npix), rows ``v, u, data, sqrt(weight)`` plus ``row_start``
  (int64, nrow + 1) for the rows of the weighted pixels;
- jacobian: ``row0, col0, dvdrow, dvdcol, dudrow, dudcol``; the pixel kernels take the
  pixel geometry, the same followed by ``ncol, nrow`` (``PixelData.geometry``);
- the galaxy layout of one or more exposures (:func:`~.likelihood.epoch_layout`):
  ``(pix, row_start, geom, box, row_ptr, psf_ptr, band)`` with the exposures' pixels
  concatenated in ``pix``, their ``row_start`` arrays (pointing into ``pix``) concatenated
  with exposure ``e``'s at ``row_start[row_ptr[e]:row_ptr[e + 1]]``, their geometries in
  the rows of ``geom`` (nexp, 8), and their PSF mixtures concatenated with exposure
  ``e``'s at ``psf[psf_ptr[e]:psf_ptr[e + 1]]``, and each exposure's band in ``band``
  (the parameters are then ``(v, u, g1, g2, T, flux_0 .. flux_{nband-1})``).  A convolved
  mixture holds the blocks of the exposures in turn, ``nobj * psf_ptr[e]`` to
  ``nobj * psf_ptr[e + 1]``.

The pixel loop runs Gaussians-outer, pixels-inner over contiguous arrays, is branch-free
and calls only the inline :func:`~._fastexp.gauss_kernel`, so LLVM vectorises it.  Each
Gaussian visits only the rows where its chi^2 can be below the tail cut-off; since the
cut-off makes the value exactly zero beyond it, the skipping changes nothing.
"""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit
from ._fastexp import CHI2_MAX, gauss_kernel

P, V, U, IRR, IRC, ICC = 0, 1, 2, 3, 4, 5
TWO_PI = 2.0 * math.pi


@njit
def fill_from_pars(pars, table, gm):
    """Fill ``gm`` (ncomp, 6) from ``pars = (v, u, g1, g2, T, flux)``; False if invalid.

    Invalid: non-finite values, ``|g| >= 1`` or ``T < 0``.
    """
    return fill_flux(pars, pars[5], table, gm)


@njit
def fill_bands(pars, table, gm, nband):
    """Fill ``gm`` (nband * ncomp, 6) from ``pars = (v, u, g1, g2, T, flux_0 ..
    flux_{nband-1})``: band ``b``'s mixture in rows ``b * ncomp`` to ``(b + 1) * ncomp``."""
    ncomp = table.shape[1]
    for b in range(nband):
        if not fill_flux(pars, pars[5 + b], table, gm[b * ncomp:(b + 1) * ncomp]):
            return False
    return True


@njit
def fill_flux(pars, flux, table, gm):
    """:func:`fill_from_pars` with the flux ``flux``."""
    v, u, g1, g2, T = pars[0], pars[1], pars[2], pars[3], pars[4]
    gsq = g1 * g1 + g2 * g2
    if not (gsq < 1.0 and T >= 0.0 and math.isfinite(v) and math.isfinite(u)
            and math.isfinite(T) and math.isfinite(flux)):
        return False
    fac = 2.0 / (1.0 + gsq)  # e = 2 g / (1 + |g|^2)
    e1 = g1 * fac
    e2 = g2 * fac
    for i in range(table.shape[1]):
        Ti = T * table[1, i]
        gm[i, P] = flux * table[0, i]
        gm[i, V] = v
        gm[i, U] = u
        gm[i, IRR] = 0.5 * Ti * (1.0 - e1)
        gm[i, IRC] = 0.5 * Ti * e2
        gm[i, ICC] = 0.5 * Ti * (1.0 + e1)
    return True


@njit
def convolve_fill(obj, psf, out):
    """Convolve mixture ``obj`` with ``psf`` into ``out`` (len(obj) * len(psf) rows).

    The PSF flux is normalised to one and its overall centroid removed (offsets between
    its components are kept), so the object's centre is the centre of the result.
    Returns False if a component has a non-positive determinant.
    """
    npsf = psf.shape[0]
    psum = 0.0
    pv = 0.0
    pu = 0.0
    for j in range(npsf):
        psum += psf[j, P]
        pv += psf[j, P] * psf[j, V]
        pu += psf[j, P] * psf[j, U]
    pv /= psum
    pu /= psum
    k = 0
    ok = True
    for i in range(obj.shape[0]):
        for j in range(npsf):
            out[k, P] = obj[i, P] * psf[j, P] / psum
            out[k, V] = obj[i, V] + psf[j, V] - pv
            out[k, U] = obj[i, U] + psf[j, U] - pu
            irr = obj[i, IRR] + psf[j, IRR]
            irc = obj[i, IRC] + psf[j, IRC]
            icc = obj[i, ICC] + psf[j, ICC]
            out[k, IRR] = irr
            out[k, IRC] = irc
            out[k, ICC] = icc
            if not irr * icc - irc * irc > 0.0:
                ok = False
            k += 1
    return ok


@njit(inline="always")
def row_band(irr, irc, icc, v0, u0, jac):
    """Rows ``r_lo..r_hi`` where a Gaussian's chi^2 can be below ``CHI2_MAX``.

    chi^2 >= (row offset)^2 / var(row) in every column, with var(row) the row variance
    of the Gaussian in pixel coordinates.  ``jac`` is the pixel geometry (Jacobian, then
    ``ncol, nrow``).
    """
    row0 = jac[0]
    dvdcol, dudcol = jac[3], jac[5]
    jdet = jac[2] * jac[5] - jac[3] * jac[4]
    var_row = (dudcol * dudcol * irr - 2.0 * dudcol * dvdcol * irc
               + dvdcol * dvdcol * icc) / (jdet * jdet)
    half = math.sqrt(CHI2_MAX * var_row)
    rowc = row0 + (dudcol * v0 - dvdcol * u0) / jdet
    r_lo = max(int(math.ceil(rowc - half)), 0)
    r_hi = min(int(math.floor(rowc + half)), int(jac[7]) - 1)
    return r_lo, r_hi


@njit(fastmath={"contract"})
def add_gaussians(gm, pix, row_start, jac, model):
    """Add the mixture ``gm`` (flux per pixel) to ``model`` at the pixels.

    ``jac`` is the pixel geometry: the Jacobian's six numbers, then ``ncol`` and ``nrow``.
    Each Gaussian visits only the rows where its chi^2 can be below the tail cut-off
    (beyond it the value is exactly zero).  The caller guarantees positive determinants.
    """
    jdet = jac[2] * jac[5] - jac[3] * jac[4]
    area = abs(jdet)
    vv = pix[0]
    uu = pix[1]
    for k in range(gm.shape[0]):
        irr, irc, icc = gm[k, IRR], gm[k, IRC], gm[k, ICC]
        det = irr * icc - irc * irc
        idet = 1.0 / det
        drr = icc * idet
        drc = irc * idet
        dcc = irr * idet
        norm = gm[k, P] * area / (TWO_PI * math.sqrt(det))
        v0, u0 = gm[k, V], gm[k, U]
        r_lo, r_hi = row_band(irr, irc, icc, v0, u0, jac)
        if r_hi < r_lo:
            continue
        # one long contiguous loop over the rows of the band vectorises far better than
        # short loops over the ellipse's columns in each row (measured 0.66 against
        # 1.2 ns per pixel and Gaussian on 32x32 stamps: the short loops' scalar
        # remainders dominate).  Slices start at zero, so the index is provably
        # non-negative and numba emits no wrap-around check, which would stop the
        # vectorisation.
        j0, j1 = row_start[r_lo], row_start[r_hi + 1]
        vs = vv[j0:j1]
        us = uu[j0:j1]
        ms = model[j0:j1]
        for i in range(vs.size):
            dv = vs[i] - v0
            du = us[i] - u0
            chi2 = drr * dv * dv + dcc * du * du - 2.0 * drc * dv * du
            ms[i] += norm * gauss_kernel(chi2)


@njit(fastmath={"reassoc", "contract"})
def chi2_sum(pix, model):
    """``sum(((model - data) * sqrt(w))^2)`` over the pixels."""
    data = pix[2]
    sqrtw = pix[3]
    s = 0.0
    for i in range(model.size):
        r = (model[i] - data[i]) * sqrtw[i]
        s += r * r
    return s


@njit
def loglike_gmix(gm, pix, row_start, jac, model):
    """Log-likelihood of a filled mixture (already convolved) against the pixels."""
    model[:] = 0.0
    add_gaussians(gm, pix, row_start, jac, model)
    return -0.5 * chi2_sum(pix, model)


@njit(inline="always")
def box_terms(irr, irc, icc, jac, box):
    """Per-Gaussian constants of the pixel's box as a cumulant correction (:mod:`.pixel`).

    Returns ``(ok, w1v, w1u, w2v, w2u, k3, k2a, k1a, k0a, k2b, k1b, k0b)``: the vectors
    ``w_a = C^-1 e_a`` for the pixel axes ``e_1 = (dvdrow, dudrow)``, ``e_2 = (dvdcol,
    dudcol)`` and the coefficients of ``P_a(p) = c4 He4 + c6 He6`` as a cubic in
    ``p = z_a^2``, ``z_a = w_a . y``; ``ok`` is False where the Gaussian is too narrow
    along an axis (``A_a = e_a . w_a > box[2]``) for the series, which then takes the
    explicit copies.
    """
    c4, c6, amax = box[0], box[1], box[2]
    det = irr * icc - irc * irc
    e1v, e1u, e2v, e2u = jac[2], jac[4], jac[3], jac[5]
    # C^-1 = [[icc, -irc], [-irc, irr]] / det in (v, u)
    w1v = (icc * e1v - irc * e1u) / det
    w1u = (irr * e1u - irc * e1v) / det
    w2v = (icc * e2v - irc * e2u) / det
    w2u = (irr * e2u - irc * e2v) / det
    a1 = e1v * w1v + e1u * w1u
    a2 = e2v * w2v + e2u * w2u
    ok = a1 <= amax and a2 <= amax
    k3 = c6
    k2a = c4 - 15.0 * a1 * c6
    k1a = 45.0 * a1 * a1 * c6 - 6.0 * a1 * c4
    k0a = 3.0 * a1 * a1 * c4 - 15.0 * a1 * a1 * a1 * c6
    k2b = c4 - 15.0 * a2 * c6
    k1b = 45.0 * a2 * a2 * c6 - 6.0 * a2 * c4
    k0b = 3.0 * a2 * a2 * c4 - 15.0 * a2 * a2 * a2 * c6
    return ok, w1v, w1u, w2v, w2u, k3, k2a, k1a, k0a, k2b, k1b, k0b


@njit(inline="always")
def box_exponent(chi2, corr):
    """``chi2 - 2 corr``, the exponent of a Gaussian with the box's cumulant correction,
    where the Gaussian's own ``chi2 < CHI2_MAX``; ``CHI2_MAX`` (a value of exactly 0)
    beyond.  The series is an expansion about the centre: within the cut-off its terms are
    bounded (``z_a^2 <= A_a chi2``, so ``|corr| < 0.25`` per axis for ``A_a <= 1``), but
    its ``+c6 z^6`` grows without bound far out, where it would turn the tail into an
    exponential growth on large stamps."""
    return chi2 - 2.0 * corr if chi2 < CHI2_MAX else CHI2_MAX


@njit(inline="always")
def copy_covariance(irr, irc, icc, b2, jac):
    """The covariance of each of the 2 x 2 copies of a Gaussian too narrow for the box's
    series: its own less ``b^2`` along each pixel axis (``jac``'s columns)."""
    e1v, e1u, e2v, e2u = jac[2], jac[4], jac[3], jac[5]
    return (irr - b2 * (e1v * e1v + e2v * e2v), irc - b2 * (e1v * e1u + e2v * e2u),
            icc - b2 * (e1u * e1u + e2u * e2u))


@njit(fastmath={"contract"})
def add_gaussians_box(gm, pix, row_start, jac, box, model):
    """:func:`add_gaussians` for mixtures that carry the pixel's box variance, with the
    rest of the box applied to each Gaussian (:mod:`.pixel`).

    Where the series holds (a Gaussian at least about a pixel wide along both pixel
    axes), the box's fourth and sixth cumulants enter the exponent as polynomials:
    ``exp(-chi2/2 + P_1(z_1^2) + P_2(z_2^2))``, ~13 operations per pixel more than a
    Gaussian.  Narrower Gaussians are split into the 2 x 2 copies of ``points=2``
    (``box[3]`` is their ``b^2``).
    """
    jdet = jac[2] * jac[5] - jac[3] * jac[4]
    area = abs(jdet)
    vv = pix[0]
    uu = pix[1]
    b2 = box[3]
    b = math.sqrt(b2)
    e1v, e1u, e2v, e2u = jac[2], jac[4], jac[3], jac[5]
    for k in range(gm.shape[0]):
        irr, irc, icc = gm[k, IRR], gm[k, IRC], gm[k, ICC]
        ok, w1v, w1u, w2v, w2u, k3, k2a, k1a, k0a, k2b, k1b, k0b = box_terms(
            irr, irc, icc, jac, box)
        v0, u0 = gm[k, V], gm[k, U]
        if ok:
            det = irr * icc - irc * irc
            idet = 1.0 / det
            drr, drc, dcc = icc * idet, irc * idet, irr * idet
            norm = gm[k, P] * area / (TWO_PI * math.sqrt(det))
            r_lo, r_hi = row_band(irr, irc, icc, v0, u0, jac)
            if r_hi < r_lo:
                continue
            j0, j1 = row_start[r_lo], row_start[r_hi + 1]
            vs = vv[j0:j1]
            us = uu[j0:j1]
            ms = model[j0:j1]
            for i in range(vs.size):
                dv = vs[i] - v0
                du = us[i] - u0
                chi2 = drr * dv * dv + dcc * du * du - 2.0 * drc * dv * du
                z1 = w1v * dv + w1u * du
                z2 = w2v * dv + w2u * du
                p1 = z1 * z1
                p2 = z2 * z2
                corr = ((k3 * p1 + k2a) * p1 + k1a) * p1 + k0a \
                    + ((k3 * p2 + k2b) * p2 + k1b) * p2 + k0b
                ms[i] += norm * gauss_kernel(box_exponent(chi2, corr))
            continue
        # the explicit copies: covariance less b^2 along each pixel axis, centres +-b
        crr, crc, ccc = copy_covariance(irr, irc, icc, b2, jac)
        det = crr * ccc - crc * crc
        if not det > 0.0:
            continue  # excluded by prepare_psf: the PSF carries at least the box variance
        idet = 1.0 / det
        drr, drc, dcc = ccc * idet, crc * idet, crr * idet
        norm = 0.25 * gm[k, P] * area / (TWO_PI * math.sqrt(det))
        for s1 in (-1.0, 1.0):
            for s2 in (-1.0, 1.0):
                cv = v0 + b * (s1 * e1v + s2 * e2v)
                cu = u0 + b * (s1 * e1u + s2 * e2u)
                r_lo, r_hi = row_band(crr, crc, ccc, cv, cu, jac)
                if r_hi < r_lo:
                    continue
                j0, j1 = row_start[r_lo], row_start[r_hi + 1]
                vs = vv[j0:j1]
                us = uu[j0:j1]
                ms = model[j0:j1]
                for i in range(vs.size):
                    dv = vs[i] - cv
                    du = us[i] - cu
                    chi2 = drr * dv * dv + dcc * du * du - 2.0 * drc * dv * du
                    ms[i] += norm * gauss_kernel(chi2)


@njit
def convolve_epochs(obj, psf, layout, out):
    """Convolve the mixture of each exposure's band (``obj`` from :func:`fill_bands`)
    with the exposure's PSF (``psf[psf_ptr[e]:psf_ptr[e + 1]]``) into the exposures'
    blocks of ``out``; False if a component is degenerate."""
    psf_ptr, band = layout[5], layout[6]
    nobj = out.shape[0] // psf_ptr[-1]
    ok = True
    for e in range(psf_ptr.size - 1):
        p0, p1 = psf_ptr[e], psf_ptr[e + 1]
        b = band[e]
        if not convolve_fill(obj[nobj * b:nobj * (b + 1)], psf[p0:p1],
                             out[nobj * p0:nobj * p1]):
            ok = False
    return ok


@njit
def model_into(gm, layout, model):
    """The model flux of the convolved mixture ``gm`` at the kept pixels into ``model``.

    ``layout`` is a galaxy layout (module notes) and ``gm`` holds one block per exposure.
    With an empty ``box`` each block is evaluated at its exposure's pixel centres (the
    paper); else with the rest of the pixel's box (:func:`add_gaussians_box`).
    """
    pix, row_start, geom, box, row_ptr, psf_ptr, _ = layout
    nobj = gm.shape[0] // psf_ptr[-1]
    model[:] = 0.0
    for e in range(geom.shape[0]):
        block = gm[nobj * psf_ptr[e]:nobj * psf_ptr[e + 1]]
        rows = row_start[row_ptr[e]:row_ptr[e + 1]]
        if box.size == 0:
            add_gaussians(block, pix, rows, geom[e], model)
        else:
            add_gaussians_box(block, pix, rows, geom[e], box, model)


@njit
def loglike_pars(pars, table, psf, layout, gm_obj, gm_conv, model):
    """Log-likelihood of one parameter vector: fill, convolve, evaluate; -inf if invalid."""
    if not fill_bands(pars, table, gm_obj, pars.size - 5):
        return -np.inf
    if not convolve_epochs(gm_obj, psf, layout, gm_conv):
        return -np.inf
    model_into(gm_conv, layout, model)
    return -0.5 * chi2_sum(layout[0], model)


@njit
def loglike_pars_batch(pars, table, psf, layout, gm_obj, gm_conv, model, out):
    """:func:`loglike_pars` for every row of ``pars`` (n, 6) into ``out`` (n,)."""
    for n in range(pars.shape[0]):
        out[n] = loglike_pars(pars[n], table, psf, layout, gm_obj, gm_conv, model)


@njit
def model_pars(pars, table, psf, layout, gm_obj, gm_conv, model):
    """Fill ``model`` with the convolved model of ``pars`` at the pixels; False if invalid."""
    model[:] = 0.0
    if not fill_bands(pars, table, gm_obj, pars.size - 5):
        return False
    if not convolve_epochs(gm_obj, psf, layout, gm_conv):
        return False
    model_into(gm_conv, layout, model)
    return True


@njit(fastmath={"contract"})
def render(gm, jac, nsub, image):
    """Add the mixture to ``image`` (nrow, ncol) as flux per pixel.

    With ``nsub > 1`` each pixel is the mean over an ``nsub x nsub`` grid of sub-pixel
    centres, which integrates the profile over the (square, in pixel space) pixel.
    """
    nrow, ncol = image.shape
    row0, col0 = jac[0], jac[1]
    dvdrow, dvdcol, dudrow, dudcol = jac[2], jac[3], jac[4], jac[5]
    area = abs(dvdrow * dudcol - dvdcol * dudrow)
    step = 1.0 / nsub
    off0 = -0.5 + 0.5 * step
    scale = area / (nsub * nsub)
    ngauss = gm.shape[0]
    norms = np.empty(ngauss)
    dinv = np.empty((ngauss, 3))
    for k in range(ngauss):
        irr, irc, icc = gm[k, IRR], gm[k, IRC], gm[k, ICC]
        det = irr * icc - irc * irc
        dinv[k, 0] = icc / det
        dinv[k, 1] = irc / det
        dinv[k, 2] = irr / det
        norms[k] = gm[k, P] * scale / (TWO_PI * math.sqrt(det))
    for r in range(nrow):
        for a in range(nsub):
            drow = r + off0 + a * step - row0
            for c in range(ncol):
                acc = 0.0
                for b in range(nsub):
                    dcol = c + off0 + b * step - col0
                    v = dvdrow * drow + dvdcol * dcol
                    u = dudrow * drow + dudcol * dcol
                    for k in range(ngauss):
                        dv = v - gm[k, V]
                        du = u - gm[k, U]
                        chi2 = (dinv[k, 0] * dv * dv + dinv[k, 2] * du * du
                                - 2.0 * dinv[k, 1] * dv * du)
                        acc += norms[k] * gauss_kernel(chi2)
                image[r, c] += acc


@njit
def residuals_pars(pars, table, psf, layout, gm_obj, gm_conv, model, out):
    """``out[:npix] = (model - data) sqrt(w)`` for ``pars``; False (and NaN) if invalid."""
    ok = model_pars(pars, table, psf, layout, gm_obj, gm_conv, model)
    pix = layout[0]
    data = pix[2]
    sqrtw = pix[3]
    if not ok:
        for i in range(model.size):
            out[i] = np.nan
        return False
    for i in range(model.size):
        out[i] = (model[i] - data[i]) * sqrtw[i]
    return True
