"""The even moments of a target centred on its noise, against the centroid density.

One exponential disk (r50 = 1.6 px, g = (0.2, 0.1), offset (0.3, -0.2) px) with the
validation's Moffat PSF on a unit WCS; ``N`` noise realisations at S/N ``snr``, each centred
where its noisy odd moments vanish.  Printed, in units of the noise sigma: the mean shift
of the measured even moments from the noiseless ones (Monte Carlo, with its standard
error) and four predictions: the Kac-Rice density integrated over a grid of translations
(exact for Gaussian noise), its second-order form (the target's D(M) and the curvature of
the even moments over the translations), the one-translation form the sampler uses (D(M)
alone) and the translation integral without D(M).

Run::

    PYTHONPATH=src python scripts/moments_centroid_density.py --snr 15 --n 4000
"""

from __future__ import annotations

import argparse

import numpy as np
from validate_moments import noise_sigma, profile, psf_observation, render

from pqrshear import Jacobian, Observation
from pqrshear.moments import (
    KSigmaWeight,
    centre_shift,
    deconvolved_transform,
    measure_moments,
    moment_covariance,
    moments_of,
)

SIGN = np.array([0.0, 1.0, -1.0, -1.0])


def _D(m):
    return m[1] ** 2 - m[2] ** 2 - m[3] ** 2


def predictions(kd, w, ce, co, centre, n_grid=61, half=6.0, h=0.05):
    me = moments_of(kd, w, centre)[:4]
    jac = -0.5 * np.array([[me[1] + me[2], me[3]], [me[3], me[1] - me[2]]])
    jinv = np.linalg.inv(jac)
    sig_s = jinv @ co @ jinv.T
    chol = np.linalg.cholesky(sig_s)
    coi = np.linalg.inv(co)
    tr = 2.0 * (ce[1, 1] - ce[2, 2] - ce[3, 3])
    num, den, num0, den0 = np.zeros(4), 0.0, np.zeros(4), 0.0
    for a in np.linspace(-half, half, n_grid):
        for b in np.linspace(-half, half, n_grid):
            m = moments_of(kd, w, centre + chol @ np.array([a, b]))
            wt = np.exp(-0.5 * m[4:] @ coi @ m[4:])
            dm = _D(m[:4]) + 0.5 * tr
            num += wt * (m[:4] * dm + ce @ (2.0 * SIGN * m[:4]))
            den += wt * dm
            num0 += wt * m[:4]
            den0 += wt
    hess = np.zeros((4, 2, 2))
    for i in range(2):
        for j in range(2):
            ei, ej = np.eye(2)[i] * h, np.eye(2)[j] * h
            hess[:, i, j] = (moments_of(kd, w, centre + ei + ej) - moments_of(
                kd, w, centre + ei - ej) - moments_of(kd, w, centre - ei + ej)
                + moments_of(kd, w, centre - ei - ej))[:4] / (4 * h * h)
    broad = 0.5 * np.einsum("aij,ij->a", hess, sig_s)
    mb = me + broad
    return {"Kac-Rice integral": num / den - me,
            "second order": broad + ce @ (2 * SIGN * mb) / (_D(mb) + 0.5 * tr),
            "one translation (the sampler)": ce @ (2 * SIGN * me) / (_D(me) + 0.5 * tr),
            "integral without D(M)": num0 / den0 - me}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--snr", type=float, default=15.0)
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args(argv)
    w = KSigmaWeight(2.5, 8)
    jac = Jacobian.centred((48, 48))
    pobs = psf_observation(jac)
    img = render(profile(1.6, 1.0, 0.2, 0.1), jac, (0.3, -0.2))
    sig = noise_sigma(args.snr)
    wmap = np.full(img.shape, 1 / sig ** 2)
    kd = deconvolved_transform(Observation(img, weight=wmap, jacobian=jac, psf=pobs), w)
    centre, m0, _ = centre_shift(kd, w)
    ce, co = moment_covariance(kd, w)
    sd = np.sqrt(np.diag(ce))
    rng = np.random.default_rng(args.seed)
    draws = np.array([measure_moments(Observation(img + rng.normal(0, sig, img.shape),
                                                  weight=wmap, jacobian=jac, psf=pobs),
                                      w).even for _ in range(args.n)])
    shift, err = draws.mean(0) - m0[:4], draws.std(0) / np.sqrt(args.n)
    np.set_printoptions(precision=3, suppress=True)
    print(f"S/N {args.snr:g}, {args.n} realisations; (M_F, M_R, M_+, M_x) shift / sigma")
    print(f"  Monte Carlo                    {shift / sd} +- {err / sd}")
    for name, pred in predictions(kd, w, ce, co, centre).items():
        print(f"  {name:30s} {pred / sd}  (MC - it) / se {(shift - pred) / err}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
