"""Plain-numpy references for the compiled kernels (exact exp, no tail cut-off)."""

import numpy as np


def model_pars_mixture(model, pars, psf_data=None):
    """Components (p, v, u, irr, irc, icc) of the model convolved with a PSF, by numpy."""
    from pqrshear.gmix.models import MODELS

    p, f = MODELS[model]
    v, u, g1, g2, T, flux = pars
    gsq = g1 * g1 + g2 * g2
    e1, e2 = 2 * g1 / (1 + gsq), 2 * g2 / (1 + gsq)
    comps = []
    if psf_data is None:
        psf_data = np.array([[1.0, 0, 0, 0, 0, 0]])
    psf_data = np.asarray(psf_data, float)
    psum = psf_data[:, 0].sum()
    pv = psf_data[:, 0] @ psf_data[:, 1] / psum
    pu = psf_data[:, 0] @ psf_data[:, 2] / psum
    for pi, fi in zip(p, f, strict=True):
        Ti = T * fi
        for q in psf_data:
            comps.append([flux * pi * q[0] / psum, v + q[1] - pv, u + q[2] - pu,
                          Ti / 2 * (1 - e1) + q[3], Ti / 2 * e2 + q[4],
                          Ti / 2 * (1 + e1) + q[5]])
    return np.array(comps)


def eval_mixture(comps, v, u, area):
    """Flux per pixel of the components at sky positions (v, u)."""
    out = np.zeros_like(np.asarray(v, float))
    for p, v0, u0, irr, irc, icc in comps:
        det = irr * icc - irc * irc
        dv, du = v - v0, u - u0
        chi2 = (icc * dv * dv + irr * du * du - 2 * irc * dv * du) / det
        out += p * area / (2 * np.pi * np.sqrt(det)) * np.exp(-0.5 * chi2)
    return out


def loglike(comps, obs):
    pix = obs.pixels
    model = eval_mixture(comps, pix.v, pix.u, obs.jacobian.area)
    return -0.5 * np.sum(((model - pix.data) * pix.sqrtw) ** 2)


def image_moments(image, jacobian):
    """Flux, centroid (v, u) and covariance (v, u) of an image in sky coordinates."""
    nrow, ncol = image.shape
    rows, cols = np.mgrid[0:nrow, 0:ncol]
    v, u = jacobian.pixel_to_sky(rows, cols)
    flux = image.sum()
    vc, uc = (image * v).sum() / flux, (image * u).sum() / flux
    dv, du = v - vc, u - uc
    cov = np.array([[(image * dv * dv).sum(), (image * dv * du).sum()],
                    [(image * dv * du).sum(), (image * du * du).sum()]]) / flux
    return flux, (vc, uc), cov
