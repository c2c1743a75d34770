"""Compiled kernels of the fitters: model derivatives for LM, EM for PSF mixtures."""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit
from ..gmix._fastexp import gauss_kernel
from ..gmix._kernels import (
    TWO_PI,
    box_exponent,
    box_terms,
    convolve_epochs,
    copy_covariance,
    fill_bands,
    loglike_pars,
    row_band,
)
from ..priors._nonshape_kernels import logprior_one, n_residuals, prior_residuals

#: the problems of :func:`lm_minimize`
LM_GALAXY, LM_COELLIP, LM_FREE = 0, 1, 2


@njit
def model_and_derivs(pars, table, psf, layout, gm_obj, gm_conv, model, dmodel):
    """Model flux per pixel and its derivatives with respect to ``(v, u, g1, g2, T, flux)``.

    ``model`` (npix,) and ``dmodel`` (6, npix) are overwritten.  Returns False for
    invalid parameters.  With the pixel's box in the layout every Gaussian carries the
    box's cumulant correction (:func:`pqrshear.gmix._kernels.add_gaussians_box`), and
    the derivatives are those of the corrected model.
    """
    model[:] = 0.0
    dmodel[:, :] = 0.0
    if not fill_bands(pars, table, gm_obj, pars.size - 5):
        return False
    pix, row_start, geom, box, row_ptr, psf_ptr, band = layout
    if not convolve_epochs(gm_obj, psf, layout, gm_conv):
        return False
    nobj = table.shape[1]
    for e in range(geom.shape[0]):
        p0, p1 = psf_ptr[e], psf_ptr[e + 1]
        b = band[e]
        rows = row_start[row_ptr[e]:row_ptr[e + 1]]
        _add_model_and_derivs(pars[2], pars[3], pars[4], pars[5 + b], table, psf[p0:p1],
                              pix, rows, geom[e], box, gm_conv[nobj * p0:nobj * p1], model,
                              dmodel)
        if b > 0:  # the flux derivative is that of the exposure's band
            i0, i1 = rows[0], rows[rows.size - 1]
            for i in range(i0, i1):
                dmodel[5 + b, i] = dmodel[5, i]
                dmodel[5, i] = 0.0
    return True


@njit(fastmath={"contract"})
def _add_model_and_derivs(g1, g2, T, flux, table, psf, pix, row_start, jac, box, gm_conv,
                          model, dmodel):
    """Add the convolved mixture ``gm_conv`` of shape ``g``, size ``T`` and flux ``flux``,
    and its derivatives, at the pixels of one exposure.

    The derivative of a normalised Gaussian with respect to its covariance ``C`` is
    ``G (n n^T - C^-1) / 2`` with ``n = C^-1 y``.  With the box (``box`` not empty) the
    exponent gains ``corr = sum_a P_a(z_a^2; A_a)`` with ``z_a = w_a . y``,
    ``w_a = C^-1 e_a``, ``A_a = e_a . w_a``; then ``d corr = s_a w_a^T dC n + t_a w_a^T dC
    w_a`` (``s_a = -2 z_a P_a'``, ``t_a = -dP_a/dA_a``) and ``d corr / d centre = s_a
    w_a``; Gaussians too narrow for the series are the 2 x 2 copies.
    """
    gsq = g1 * g1 + g2 * g2
    den = 1.0 + gsq
    e1 = 2.0 * g1 / den
    e2 = 2.0 * g2 / den
    de1dg1 = 2.0 / den - 4.0 * g1 * g1 / (den * den)
    de1dg2 = -4.0 * g1 * g2 / (den * den)
    de2dg1 = de1dg2
    de2dg2 = 2.0 / den - 4.0 * g2 * g2 / (den * den)
    npsf = psf.shape[0]
    psum = 0.0
    for j in range(npsf):
        psum += psf[j, 0]
    for k in range(gm_conv.shape[0]):
        i = k // npsf
        j = k - i * npsf
        f = table[1, i]
        pfrac = table[0, i] * psf[j, 0] / psum  # flux fraction of this component
        irr, irc, icc = gm_conv[k, 3], gm_conv[k, 4], gm_conv[k, 5]
        v0, u0 = gm_conv[k, 1], gm_conv[k, 2]
        cT_vv = 0.5 * f * (1.0 - e1)
        cT_vu = 0.5 * f * e2
        cT_uu = 0.5 * f * (1.0 + e1)
        ce = 0.5 * T * f
        _component_and_derivs(pix, row_start, jac, box, model, dmodel, v0, u0, irr, irc, icc,
                              pfrac, flux, ce, cT_vv, cT_vu, cT_uu, de1dg1, de1dg2, de2dg1,
                              de2dg2)


@njit(fastmath={"contract"})
def _component_and_derivs(pix, row_start, jac, box, model, dmodel, v0, u0, irr, irc, icc,
                          pfrac, flux, ce, cT_vv, cT_vu, cT_uu, de1dg1, de1dg2, de2dg1,
                          de2dg2):
    """One convolved Gaussian of flux ``pfrac * flux`` and its derivatives, at the pixel
    centres or with the box (the series, or the 2 x 2 copies where it is too narrow).

    ``dmodel`` rows: centre v, u, g1, g2, then T and flux of the shape ``(ce, cT_*)``
    belongs to; ``ce = T f / 2`` and ``cT_* = dC/dT``.
    """
    with_box = box.size > 0
    b2 = box[3] if with_box else 0.0
    bb = math.sqrt(b2)
    c4 = box[0] if with_box else 0.0
    c6 = box[1] if with_box else 0.0
    jdet = jac[2] * jac[5] - jac[3] * jac[4]
    area = abs(jdet)
    e1v, e1u, e2v, e2u = jac[2], jac[4], jac[3], jac[5]
    series = False
    if with_box:
        (series, w1v, w1u, w2v, w2u, k3, k2a, k1a, k0a, k2b, k1b,
         k0b) = box_terms(irr, irc, icc, jac, box)
    if not with_box or series:
        det = irr * icc - irc * irc
        norm1 = pfrac * area / (TWO_PI * math.sqrt(det))  # per unit flux
        r_lo, r_hi = row_band(irr, irc, icc, v0, u0, jac)
        if r_hi < r_lo:
            return
        i0, i1 = row_start[r_lo], row_start[r_hi + 1]
        if not with_box:
            _gauss_and_derivs(pix, i0, i1, model, dmodel, v0, u0, irr, irc, icc, norm1,
                              flux, ce, cT_vv, cT_vu, cT_uu, de1dg1, de1dg2, de2dg1,
                              de2dg2)
        else:
            _box_and_derivs(pix, i0, i1, model, dmodel, v0, u0, irr, irc, icc, norm1,
                            flux, ce, cT_vv, cT_vu, cT_uu, de1dg1, de1dg2, de2dg1,
                            de2dg2, w1v, w1u, w2v, w2u, k3, k2a, k1a, k0a, k2b, k1b,
                            k0b, c4, c6, e1v, e1u, e2v, e2u)
        return
    # too narrow for the series: the 2 x 2 copies (covariance less b^2 per axis)
    crr, crc, ccc = copy_covariance(irr, irc, icc, b2, jac)
    det = crr * ccc - crc * crc
    if not det > 0.0:
        return
    norm1 = 0.25 * pfrac * area / (TWO_PI * math.sqrt(det))
    for s1 in (-1.0, 1.0):
        for s2 in (-1.0, 1.0):
            cv = v0 + bb * (s1 * e1v + s2 * e2v)
            cu = u0 + bb * (s1 * e1u + s2 * e2u)
            r_lo, r_hi = row_band(crr, crc, ccc, cv, cu, jac)
            if r_hi < r_lo:
                continue
            i0, i1 = row_start[r_lo], row_start[r_hi + 1]
            _gauss_and_derivs(pix, i0, i1, model, dmodel, cv, cu, crr, crc, ccc, norm1,
                              flux, ce, cT_vv, cT_vu, cT_uu, de1dg1, de1dg2, de2dg1,
                              de2dg2)


@njit(fastmath={"contract"})
def _gauss_and_derivs(pix, i0, i1, model, dmodel, v0, u0, irr, irc, icc, norm1, flux, ce,
                      cT_vv, cT_vu, cT_uu, de1dg1, de1dg2, de2dg1, de2dg2):
    """One Gaussian and its derivatives added over the pixels ``i0:i1``."""
    det = irr * icc - irc * irc
    idet = 1.0 / det
    drr = icc * idet
    drc = irc * idet
    dcc = irr * idet
    # zero-based slices: no wrap-around checks, so the loop vectorises
    vs = pix[0, i0:i1]
    us = pix[1, i0:i1]
    ms = model[i0:i1]
    d0 = dmodel[0, i0:i1]
    d1 = dmodel[1, i0:i1]
    d2 = dmodel[2, i0:i1]
    d3 = dmodel[3, i0:i1]
    d4 = dmodel[4, i0:i1]
    d5 = dmodel[5, i0:i1]
    for n in range(vs.size):
        dv = vs[n] - v0
        du = us[n] - u0
        chi2 = drr * dv * dv + dcc * du * du - 2.0 * drc * dv * du
        g_unit = norm1 * gauss_kernel(chi2)
        gval = g_unit * flux
        a = drr * dv - drc * du
        b = dcc * du - drc * dv
        mvv = a * a - drr
        muu = b * b - dcc
        mvu = a * b + drc
        ms[n] += gval
        d0[n] += gval * a
        d1[n] += gval * b
        dgde1 = 0.5 * gval * ce * (muu - mvv)
        dgde2 = gval * ce * mvu
        d2[n] += dgde1 * de1dg1 + dgde2 * de2dg1
        d3[n] += dgde1 * de1dg2 + dgde2 * de2dg2
        d4[n] += 0.5 * gval * (mvv * cT_vv + 2.0 * mvu * cT_vu + muu * cT_uu)
        d5[n] += g_unit


@njit(fastmath={"contract"})
def _box_and_derivs(pix, i0, i1, model, dmodel, v0, u0, irr, irc, icc, norm1, flux, ce,
                    cT_vv, cT_vu, cT_uu, de1dg1, de1dg2, de2dg1, de2dg2, w1v, w1u, w2v, w2u,
                    k3, k2a, k1a, k0a, k2b, k1b, k0b, c4, c6, e1v, e1u, e2v, e2u):
    """One Gaussian with the box's cumulant correction, and its derivatives."""
    det = irr * icc - irc * irc
    idet = 1.0 / det
    drr = icc * idet
    drc = irc * idet
    dcc = irr * idet
    a1 = e1v * w1v + e1u * w1u
    a2 = e2v * w2v + e2u * w2u
    # t_a = -dP_a/dA_a = -(q2 p^2 + q1 p + q0)
    q2 = -15.0 * c6
    q1a = 90.0 * a1 * c6 - 6.0 * c4
    q0a = 6.0 * a1 * c4 - 45.0 * a1 * a1 * c6
    q1b = 90.0 * a2 * c6 - 6.0 * c4
    q0b = 6.0 * a2 * c4 - 45.0 * a2 * a2 * c6
    # w_a^T dC w_a for dC/de1, dC/de2, dC/dT (constants of the Gaussian)
    ka_e1 = ce * (w1u * w1u - w1v * w1v)
    ka_e2 = 2.0 * ce * w1v * w1u
    ka_T = cT_vv * w1v * w1v + 2.0 * cT_vu * w1v * w1u + cT_uu * w1u * w1u
    kb_e1 = ce * (w2u * w2u - w2v * w2v)
    kb_e2 = 2.0 * ce * w2v * w2u
    kb_T = cT_vv * w2v * w2v + 2.0 * cT_vu * w2v * w2u + cT_uu * w2u * w2u
    vs = pix[0, i0:i1]
    us = pix[1, i0:i1]
    ms = model[i0:i1]
    d0 = dmodel[0, i0:i1]
    d1 = dmodel[1, i0:i1]
    d2 = dmodel[2, i0:i1]
    d3 = dmodel[3, i0:i1]
    d4 = dmodel[4, i0:i1]
    d5 = dmodel[5, i0:i1]
    for n in range(vs.size):
        dv = vs[n] - v0
        du = us[n] - u0
        chi2 = drr * dv * dv + dcc * du * du - 2.0 * drc * dv * du
        z1 = w1v * dv + w1u * du
        z2 = w2v * dv + w2u * du
        p1 = z1 * z1
        p2 = z2 * z2
        corr = ((k3 * p1 + k2a) * p1 + k1a) * p1 + k0a \
            + ((k3 * p2 + k2b) * p2 + k1b) * p2 + k0b
        g_unit = norm1 * gauss_kernel(box_exponent(chi2, corr))
        gval = g_unit * flux
        s1 = -2.0 * z1 * ((3.0 * k3 * p1 + 2.0 * k2a) * p1 + k1a)
        s2 = -2.0 * z2 * ((3.0 * k3 * p2 + 2.0 * k2b) * p2 + k1b)
        t1 = -((q2 * p1 + q1a) * p1 + q0a)
        t2 = -((q2 * p2 + q1b) * p2 + q0b)
        a = drr * dv - drc * du
        b = dcc * du - drc * dv
        mvv = a * a - drr
        muu = b * b - dcc
        mvu = a * b + drc
        # w_a^T dC n for dC/de1, dC/de2, dC/dT
        x1 = w1v * a
        y1 = w1u * b
        m1 = w1v * b + w1u * a
        x2 = w2v * a
        y2 = w2u * b
        m2 = w2v * b + w2u * a
        c_e1 = ce * (s1 * (y1 - x1) + s2 * (y2 - x2)) + t1 * ka_e1 + t2 * kb_e1
        c_e2 = ce * (s1 * m1 + s2 * m2) + t1 * ka_e2 + t2 * kb_e2
        c_T = (s1 * (cT_vv * x1 + cT_vu * m1 + cT_uu * y1)
               + s2 * (cT_vv * x2 + cT_vu * m2 + cT_uu * y2) + t1 * ka_T + t2 * kb_T)
        ms[n] += gval
        d0[n] += gval * (a + s1 * w1v + s2 * w2v)
        d1[n] += gval * (b + s1 * w1u + s2 * w2u)
        dgde1 = gval * (0.5 * ce * (muu - mvv) + c_e1)
        dgde2 = gval * (ce * mvu + c_e2)
        d2[n] += dgde1 * de1dg1 + dgde2 * de2dg1
        d3[n] += dgde1 * de1dg2 + dgde2 * de2dg2
        d4[n] += gval * (0.5 * (mvv * cT_vv + 2.0 * mvu * cT_vu + muu * cT_uu) + c_T)
        d5[n] += g_unit


@njit(inline="always")
def _unit_shape(g1, g2):
    """For a Gaussian of shape ``g`` and unit size: ``de1/dg1, de1/dg2, de2/dg2`` and the
    covariance per unit ``T``, ``(cT_vv, cT_vu, cT_uu)``."""
    den = 1.0 + (g1 * g1 + g2 * g2)
    e1 = 2.0 * g1 / den
    e2 = 2.0 * g2 / den
    de1dg1 = 2.0 / den - 4.0 * g1 * g1 / (den * den)
    de1dg2 = -4.0 * g1 * g2 / (den * den)
    de2dg2 = 2.0 / den - 4.0 * g2 * g2 / (den * den)
    return de1dg1, de1dg2, de2dg2, 0.5 * (1.0 - e1), 0.5 * e2, 0.5 * (1.0 + e1)


@njit
def coellip_residuals(x, args, r, J):
    """:func:`lm_minimize` residuals of a co-elliptical PSF mixture.

    ``x = (v, u, g1, g2, T_1..T_n, F_1..F_n)``: ``n`` Gaussians with one centre and one
    shape, their own sizes and fluxes (ngmix's ``coellip``).  ``args = (n, layout,
    add_cov, model, dmodel, scratch)``: each component's covariance gains ``add_cov``
    (``(irr, irc, icc)``, the pixel's box variance when the layout carries the box, so that
    the mixture fitted is the PSF without its pixel), and is evaluated like a galaxy
    model's Gaussians (:func:`_component_and_derivs`).
    """
    n, layout, add_cov, model, dmodel, scratch = args
    pix, row_start, jac, box = layout
    g1, g2 = x[2], x[3]
    gsq = g1 * g1 + g2 * g2
    if not (gsq < 1.0 and math.isfinite(x[0]) and math.isfinite(x[1])):
        return False
    for k in range(n):
        if not (x[4 + k] > 0.0 and math.isfinite(x[4 + k]) and math.isfinite(x[4 + n + k])):
            return False
    de1dg1, de1dg2, de2dg2, cT_vv, cT_vu, cT_uu = _unit_shape(g1, g2)
    model[:] = 0.0
    dmodel[:, :] = 0.0
    npix = model.size
    for k in range(n):
        Tk = x[4 + k]
        scratch[:, :] = 0.0
        _component_and_derivs(pix, row_start, jac, box, model, scratch, x[0], x[1],
                              Tk * cT_vv + add_cov[0], Tk * cT_vu + add_cov[1],
                              Tk * cT_uu + add_cov[2], 1.0, x[4 + n + k], 0.5 * Tk, cT_vv,
                              cT_vu, cT_uu, de1dg1, de1dg2, de1dg2, de2dg2)
        for i in range(npix):
            for a in range(4):
                dmodel[a, i] += scratch[a, i]
            dmodel[4 + k, i] = scratch[4, i]
            dmodel[4 + n + k, i] = scratch[5, i]
    return _pixel_residuals(pix, model, dmodel, x.size, r, J)


@njit
def free_residuals(x, args, r, J):
    """:func:`lm_minimize` residuals of a mixture of free Gaussians.

    ``x`` holds ``(v, u, g1, g2, T, F)`` of each of the ``n`` Gaussians in turn (each its
    own centre, shape, size and flux: ngmix's ``full`` mixture); ``args`` as for
    :func:`coellip_residuals`.
    """
    n, layout, add_cov, model, dmodel, scratch = args
    pix, row_start, jac, box = layout
    for k in range(n):
        o = 6 * k
        if not (x[o + 2] * x[o + 2] + x[o + 3] * x[o + 3] < 1.0 and x[o + 4] > 0.0):
            return False
        for a in range(6):
            if not math.isfinite(x[o + a]):
                return False
    model[:] = 0.0
    dmodel[:, :] = 0.0
    npix = model.size
    for k in range(n):
        o = 6 * k
        Tk = x[o + 4]
        de1dg1, de1dg2, de2dg2, cT_vv, cT_vu, cT_uu = _unit_shape(x[o + 2], x[o + 3])
        scratch[:, :] = 0.0
        _component_and_derivs(pix, row_start, jac, box, model, scratch, x[o], x[o + 1],
                              Tk * cT_vv + add_cov[0], Tk * cT_vu + add_cov[1],
                              Tk * cT_uu + add_cov[2], 1.0, x[o + 5], 0.5 * Tk, cT_vv,
                              cT_vu, cT_uu, de1dg1, de1dg2, de1dg2, de2dg2)
        for a in range(6):
            for i in range(npix):
                dmodel[o + a, i] = scratch[a, i]
    return _pixel_residuals(pix, model, dmodel, x.size, r, J)


@njit
def _pixel_residuals(pix, model, dmodel, npar, r, J):
    """``r = (model - data) sqrt(w)`` and ``J = dmodel^T sqrt(w)``; False if not finite."""
    data = pix[2]
    sqrtw = pix[3]
    npix = model.size
    for i in range(npix):
        r[i] = (model[i] - data[i]) * sqrtw[i]
        for a in range(npar):
            J[i, a] = dmodel[a, i] * sqrtw[i]
    for i in range(npix):
        if not math.isfinite(r[i]):
            return False
    return True


@njit
def em_fit(image_vals, vv, uu, gm, maxiter, tol, sky, area, out_info):
    """Expectation-maximisation fit of the mixture ``gm`` (ngauss, 6) to pixel values.

    ``image_vals`` is flux per pixel at sky positions ``vv, uu`` (pixel area ``area``),
    negative values (noise) included: clipping them biases the size.  ``sky`` is a
    uniform level added to the data and to the model as a fixed component (ngmix's
    habit); with ``sky = 0`` the updates are linear in the data for given parameters, so
    noise does not move the fixed point at first order (a sky down-weights the wings).
    Updates ``gm`` in place; ``out_info`` receives (iterations, the last change of the
    objective over the total flux, converged flag, the objective
    ``sum (d+sky) ln(m+sky) - sum_k F_k``, which EM increases).

    Convergence: the objective changes by less than ``tol`` times the total flux in one
    iteration (EM converges linearly, so components that trade flux slowly keep the
    size and centre of the mixture fixed; the mixture's total moments equal the data's
    after every iteration without sky), or no component's size and flux change by more
    than ``tol`` relative (one Gaussian: the first iteration).  The fit reproduces the
    pixelised moments, so a PSF fitted this way absorbs the pixel response.
    """
    ngauss = gm.shape[0]
    npix = image_vals.size
    total = 0.0
    for n in range(npix):
        total += image_vals[n]
    sums = np.zeros((ngauss, 6))
    tau = np.zeros(ngauss)
    dets = np.empty(ngauss)
    converged = 0.0
    frac = np.inf
    objective = -np.inf
    last = -np.inf
    sky_tau = sky * TWO_PI / area  # the sky level in the units of tau below
    it = 0
    for it in range(1, maxiter + 1):
        sums[:, :] = 0.0
        for k in range(ngauss):
            dets[k] = gm[k, 3] * gm[k, 5] - gm[k, 4] * gm[k, 4]
            if not dets[k] > 0.0:
                out_info[0] = it
                out_info[1] = np.inf
                out_info[2] = 0.0
                out_info[3] = -np.inf
                return
        objective = 0.0
        for n in range(npix):
            s = sky_tau
            for k in range(ngauss):
                dv = vv[n] - gm[k, 1]
                du = uu[n] - gm[k, 2]
                chi2 = (gm[k, 5] * dv * dv + gm[k, 3] * du * du
                        - 2.0 * gm[k, 4] * dv * du) / dets[k]
                tau[k] = gm[k, 0] / math.sqrt(dets[k]) * math.exp(-0.5 * chi2)
                s += tau[k]
            if s <= 0.0:
                continue
            d = image_vals[n] + sky
            if d > 0.0:
                objective += d * math.log(s * area / TWO_PI)
            w = d / s
            for k in range(ngauss):
                t = tau[k] * w
                sums[k, 0] += t
                sums[k, 1] += t * vv[n]
                sums[k, 2] += t * uu[n]
                sums[k, 3] += t * vv[n] * vv[n]
                sums[k, 4] += t * vv[n] * uu[n]
                sums[k, 5] += t * uu[n] * uu[n]
        for k in range(ngauss):
            objective -= gm[k, 0]
        frac = abs(objective - last) / max(abs(total), 1e-300)
        last = objective
        step = 0.0
        for k in range(ngauss):
            sk = sums[k, 0]
            if not sk > 0.0:
                out_info[0] = it
                out_info[1] = np.inf
                out_info[2] = 0.0
                out_info[3] = objective
                return
            v0 = sums[k, 1] / sk
            u0 = sums[k, 2] / sk
            T_new = sums[k, 3] / sk - v0 * v0 + sums[k, 5] / sk - u0 * u0
            step = max(step, abs(T_new - gm[k, 3] - gm[k, 5]) / max(abs(T_new), 1e-300),
                       abs(sk - gm[k, 0]) / max(abs(total), 1e-300))
            gm[k, 0] = sk  # image values are flux per pixel
            gm[k, 1] = v0
            gm[k, 2] = u0
            gm[k, 3] = sums[k, 3] / sk - v0 * v0
            gm[k, 4] = sums[k, 4] / sk - v0 * u0
            gm[k, 5] = sums[k, 5] / sk - u0 * u0
        if frac < tol or step < tol:
            converged = 1.0
            break
    out_info[0] = it
    out_info[1] = frac
    out_info[2] = converged
    out_info[3] = objective


@njit
def _residuals_and_jacobian(pars, table, psf, layout, gm_obj, gm_conv, model, dmodel, ptable,
                            pres, pdres, r, J):
    """Fill the stacked residuals ``r`` (npix + nres) and Jacobian ``J`` (npix + nres, 6)."""
    if not model_and_derivs(pars, table, psf, layout, gm_obj, gm_conv, model, dmodel):
        return False
    pix = layout[0]
    npix = model.size
    npar = pars.size
    data = pix[2]
    sqrtw = pix[3]
    for n in range(npix):
        r[n] = (model[n] - data[n]) * sqrtw[n]
        for p in range(npar):
            J[n, p] = dmodel[p, n] * sqrtw[n]
    nres = pres.size
    if nres:
        prior_residuals(pars, ptable, pres, pdres)
        for k in range(nres):
            r[npix + k] = pres[k]
            for p in range(npar):
                J[npix + k, p] = pdres[k, p]
    for n in range(r.size):
        if not math.isfinite(r[n]):
            return False
    return True


@njit
def galaxy_residuals(x, args, r, J):
    """:func:`lm_minimize` residuals of a galaxy fit; ``args`` from :func:`galaxy_lm_args`."""
    table, psf, layout, gm_obj, gm_conv, model, dmodel, ptable, pres, pdres = args
    return _residuals_and_jacobian(x, table, psf, layout, gm_obj, gm_conv, model, dmodel,
                                   ptable, pres, pdres, r, J)


@njit
def galaxy_lm_args(table, psf, layout, ptable):
    """The work arrays of :func:`galaxy_residuals` and the number of residuals.

    """
    ncomp = table.shape[1] * psf.shape[0]
    npix = layout[0].shape[1]
    nres = n_residuals(ptable)
    nband = layout[6].max() + 1
    npar = 5 + nband
    args = (table, psf, layout, np.empty((table.shape[1] * nband, 6)), np.empty((ncomp, 6)),
            np.empty(npix), np.empty((npar, npix)), ptable, np.empty(nres),
            np.empty((nres, npar)))
    return args, npix + nres


@njit
def _problem_residuals(kind, x, galaxy_args, psf_args, r, J):
    if kind == LM_GALAXY:
        return galaxy_residuals(x, galaxy_args, r, J)
    if kind == LM_FREE:
        return free_residuals(x, psf_args, r, J)
    return coellip_residuals(x, psf_args, r, J)


@njit
def lm_minimize(kind, galaxy_args, psf_args, x0, m, maxiter, xtol, ftol, out_x, out_info):
    """Compiled Levenberg-Marquardt (Marquardt's diagonal scaling) with analytic Jacobian.

    ``kind`` picks the problem: :data:`LM_GALAXY` (:func:`galaxy_residuals` with
    ``galaxy_args``), :data:`LM_COELLIP` or :data:`LM_FREE` (:func:`coellip_residuals`,
    :func:`free_residuals` with ``psf_args``);
    the other argument is a placeholder of the right types (numba cannot cache a
    function that takes another as an argument across processes, so the problems are
    switched inside).  They fill the ``m`` residuals ``r`` and their Jacobian ``J``
    (m, len(x)) and return False for invalid parameters (the step is then refused).
    ``out_info`` receives (status, iterations, function evaluations, cost, lambda):
    status 1 converged on the step size, 2 on the cost change, 0 hit ``maxiter``,
    -1 invalid start, -2 damping grew without an improving step.
    """
    npar = x0.size
    r = np.empty(m)
    J = np.empty((m, npar))
    r_try = np.empty(m)
    J_try = np.empty((m, npar))
    x = x0.copy()
    nfev = 1
    if not _problem_residuals(kind, x, galaxy_args, psf_args, r, J):
        out_x[:] = x
        out_info[0] = -1.0
        out_info[1] = 0.0
        out_info[2] = nfev
        out_info[3] = np.inf
        out_info[4] = np.nan
        return
    cost = 0.5 * np.dot(r, r)
    JTJ = J.T @ J
    g = J.T @ r
    lam = 1e-3
    status = 0
    it = 0
    A = np.empty((npar, npar))
    x_try = np.empty(npar)
    delta = np.zeros(npar)
    cost_try = cost
    for it in range(1, maxiter + 1):  # noqa: B007 (reported after the loop)
        improved = False
        while lam < 1e12:
            for a in range(npar):
                for b in range(npar):
                    A[a, b] = JTJ[a, b]
                A[a, a] = JTJ[a, a] * (1.0 + lam) + 1e-300
            delta = np.linalg.solve(A, -g)
            for a in range(npar):
                x_try[a] = x[a] + delta[a]
            nfev += 1
            ok = _problem_residuals(kind, x_try, galaxy_args, psf_args, r_try, J_try)
            cost_try = 0.5 * np.dot(r_try, r_try) if ok else np.inf
            if cost_try < cost:
                improved = True
                break
            lam *= 10.0
        if not improved:
            status = -2
            break
        small_step = True
        for a in range(npar):
            if abs(delta[a]) > xtol * (abs(x[a]) + xtol):
                small_step = False
        dcost = cost - cost_try
        x[:] = x_try
        r[:] = r_try
        J[:, :] = J_try
        cost = cost_try
        JTJ = J.T @ J
        g = J.T @ r
        lam = max(lam * 0.1, 1e-9)
        if small_step:
            status = 1
            break
        if dcost <= ftol * cost:
            status = 2
            break
    out_x[:] = x
    out_info[0] = status
    out_info[1] = it
    out_info[2] = nfev
    out_info[3] = cost
    out_info[4] = lam


@njit
def logpost_one(pars, table, psf, layout, ptable, gm_obj, gm_conv, model):
    """Log-likelihood plus the non-shape log-priors of one vector; ``-inf`` outside a
    prior's support (the likelihood is then not evaluated)."""
    lp = logprior_one(pars, ptable)
    if lp == -np.inf:
        return -np.inf
    return lp + loglike_pars(pars, table, psf, layout, gm_obj, gm_conv, model)


@njit
def logpost_batch(pars, table, psf, layout, ptable, gm_obj, gm_conv, model, out):
    """:func:`logpost_one` for every row of ``pars`` (n, 6)."""
    for n in range(pars.shape[0]):
        out[n] = logpost_one(pars[n], table, psf, layout, ptable, gm_obj, gm_conv, model)


@njit
def stretch_ensemble(walkers, lp, table, psf, layout, ptable, a, nburn,
                     perm, partner, uz, uacc, chain, chain_lp):
    """Goodman & Weare's affine-invariant ensemble sampler with the stretch move.

    The algorithm of emcee's ``StretchMove`` (two halves updated in turn, each from the
    other's current positions, halves re-drawn at random every step), compiled, with all
    random numbers drawn beforehand by the caller: ``perm`` (nsteps, nwalkers) a
    permutation per step (the first half of it is updated first), ``partner``
    (nsteps, nwalkers) uniform in [0, 1) choosing the partner in the other half, ``uz``
    and ``uacc`` (nsteps, nwalkers) uniforms for the stretch factor and the acceptance.

    ``walkers`` (nwalkers, 6) and ``lp`` (nwalkers,) are updated in place; steps after
    the first ``nburn`` are stored in ``chain`` (nsteps - nburn, nwalkers, 6) and
    ``chain_lp``.  Returns the number of accepted moves after burn-in.
    """
    nsteps, nwalkers = perm.shape
    ndim = walkers.shape[1]
    half = nwalkers // 2
    gm_obj = np.empty((table.shape[1] * (layout[6].max() + 1), 6))
    gm_conv = np.empty((table.shape[1] * psf.shape[0], 6))
    model = np.empty(layout[0].shape[1])
    proposal = np.empty(ndim)
    accepted = 0
    for step in range(nsteps):
        for split in range(2):
            if split == 0:
                lo, hi, olo, ohi = 0, half, half, nwalkers
            else:
                lo, hi, olo, ohi = half, nwalkers, 0, half
            nother = ohi - olo
            # the other half's positions are frozen during this half's update
            frozen = np.empty((nother, ndim))
            for m in range(nother):
                frozen[m] = walkers[perm[step, olo + m]]
            for s in range(lo, hi):
                k = perm[step, s]
                j = int(partner[step, s] * nother)
                z = ((a - 1.0) * uz[step, s] + 1.0) ** 2 / a
                for d in range(ndim):
                    proposal[d] = frozen[j, d] + z * (walkers[k, d] - frozen[j, d])
                lp_new = logpost_one(proposal, table, psf, layout, ptable, gm_obj, gm_conv,
                                     model)
                log_ratio = (ndim - 1.0) * math.log(z) + lp_new - lp[k]
                if math.log(uacc[step, s]) < log_ratio:
                    walkers[k] = proposal
                    lp[k] = lp_new
                    if step >= nburn:
                        accepted += 1
        if step >= nburn:
            chain[step - nburn] = walkers
            chain_lp[step - nburn] = lp
    return accepted
