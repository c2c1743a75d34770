"""The density of moments measured at a noisy centroid (the Kac-Rice formula).

A target is measured where its *noisy* odd moments vanish.  For a galaxy placed uniformly,
the density of the even moments ``M`` found there is

    p(M) = |det dM_o/dx|(M) * integral d^2s N(M - m_e(s); C_e) N(m_o(s); C_o),

the first factor the target's own centroid Jacobian, which is a function of its even
moments alone (``D(M) / 4``, ``D = M_R^2 - M_+^2 - M_x^2``), the integral over the
template's translations ``s``.  ``TemplateSampler`` uses this density (at one translation,
with the template's ``1 / D_t``).  Here 2,000 noise realisations of one GalSim galaxy at
S/N 12 are centred and measured, and the mean shift of their even moments from the
noiseless ones is compared with the formula, evaluated by a direct sum over a grid of
translations.  Tolerance: 4 standard errors of the Monte Carlo mean (the grid's own error
is below 1e-4 sigma).  The control, the same integral without the target's ``D(M)``,
predicts shifts of the opposite sign in ``M_F`` and ``M_R`` and must fail.
"""

import os
import sys

import numpy as np
import pytest

from helpers import MOMENTS_GSPARAMS, MOMENTS_WEIGHT
from pqrshear import Jacobian, Observation
from pqrshear.moments import (
    KSigmaWeight,
    centre_shift,
    deconvolved_transform,
    measure_moments,
    moment_covariance,
)

galsim = pytest.importorskip("galsim")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "scripts"))
from moments_centroid_density import predictions  # noqa: E402

GSP = galsim.GSParams(**MOMENTS_GSPARAMS)
WEIGHT = KSigmaWeight(**MOMENTS_WEIGHT)
def test_centred_moments_follow_the_kac_rice_density():
    n = 48
    jac = Jacobian(row0=(n - 1) / 2, col0=(n - 1) / 2, dudcol=0.98, dudrow=0.06,
                   dvdcol=-0.03, dvdrow=1.01)
    wcs = jac.to_galsim()
    gal = (galsim.Exponential(half_light_radius=1.6, gsparams=GSP).shear(g1=0.2, g2=0.1)
           .shift(0.3, -0.2))
    psf = galsim.Moffat(beta=3.5, fwhm=3.0, gsparams=GSP)
    img = galsim.Convolve([gal, psf], gsparams=GSP).drawImage(nx=n, ny=n, wcs=wcs).array
    psf_obs = Observation(psf.drawImage(nx=n, ny=n, wcs=wcs).array, jacobian=jac)
    noise = np.sqrt((img ** 2).sum()) / 12.0
    weight = np.full(img.shape, 1.0 / noise ** 2)
    kd = deconvolved_transform(Observation(img, weight=weight, jacobian=jac, psf=psf_obs),
                               WEIGHT)
    centre, m0, ok = centre_shift(kd, WEIGHT)
    assert ok
    ce, co = moment_covariance(kd, WEIGHT)
    sd = np.sqrt(np.diag(ce))

    rng = np.random.default_rng(11)
    n_real = 2000
    cache = {}
    draws = np.empty((n_real, 4))
    for i in range(n_real):
        obs = Observation(img + rng.normal(0.0, noise, img.shape), weight=weight,
                          jacobian=jac, psf=psf_obs)
        mom = measure_moments(obs, WEIGHT, psf_cache=cache)
        assert mom.flags == 0
        draws[i] = mom.even
    shift = draws.mean(axis=0) - m0[:4]
    err = draws.std(axis=0) / np.sqrt(n_real)

    # the grid integral over translations (scripts/moments_centroid_density.py)
    pred = predictions(kd, WEIGHT, ce, co, centre, n_grid=41, half=5.0)
    want, control = pred["Kac-Rice integral"], pred["integral without D(M)"]
    print("shift / sigma: MC", np.round(shift / sd, 3), "+-", np.round(err / sd, 3),
          "Kac-Rice", np.round(want / sd, 3), "without D(M)", np.round(control / sd, 3))
    np.testing.assert_array_less(np.abs(shift - want), 4.0 * err)
    # the measured shift is significant, and the density without D(M) is refuted
    assert shift[1] > 3.0 * err[1]
    assert np.abs(shift - control)[1] > 4.0 * err[1]
