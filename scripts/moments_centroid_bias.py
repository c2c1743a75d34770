"""How centring on a noisy stamp shifts its even moments (the neglected translation integral).

One exponential disk (r50 = 1.6 px, g = (0.2, 0)) with the validation's Moffat PSF; 3,000
noise realisations at each S/N; the even moments measured at the noisy centroid (where
M_X = M_Y = 0) and about the true centre, against the noiseless moments, in units of the
noise sigma (Monte Carlo error 0.018 sigma).

Run::

    PYTHONPATH=src python scripts/moments_centroid_bias.py
"""

from __future__ import annotations

import numpy as np
from validate_moments import noise_sigma, profile, psf_observation, render

from pqrshear import Jacobian, Observation
from pqrshear.moments import KSigmaWeight, deconvolved_transform, measure_moments, moments_of


def main(n_real=3000):
    w = KSigmaWeight(2.5, 8)
    jac = Jacobian.centred((48, 48))
    pobs = psf_observation(jac)
    img = render(profile(1.6, 1.0, 0.2, 0.0), jac)
    m0 = moments_of(deconvolved_transform(Observation(img, jacobian=jac, psf=pobs), w), w)[:4]
    for snr in (30, 100):
        sig = noise_sigma(snr)
        rng = np.random.default_rng(3)
        cen, fix = [], []
        for _ in range(n_real):
            o = Observation(img + rng.normal(0, sig, img.shape),
                            weight=np.full(img.shape, 1 / sig ** 2), jacobian=jac, psf=pobs)
            mom = measure_moments(o, w)
            cen.append(mom.even)
            fix.append(moments_of(deconvolved_transform(o, w), w)[:4])
        sd = np.sqrt(np.diag(mom.cov_even))
        cen, fix = np.array(cen), np.array(fix)
        print(f"S/N {snr}: (MF, MR, M+, Mx) bias / sigma at the centroid "
              f"{np.round((cen.mean(0) - m0) / sd, 3)}, about the true centre "
              f"{np.round((fix.mean(0) - m0) / sd, 3)}; relative MR bias at the centroid "
              f"{(cen.mean(0)[1] - m0[1]) / m0[1]:.2e}")


if __name__ == "__main__":
    main()
