"""The moment likelihood alone: targets drawn as noisy template moments (no images).

Targets are the moments of an independent template set (four orientations of each drawn
galaxy: ring pairs are orientations 0 and 90 deg, and 45 and 135 deg) sheared exactly by
+-0.02 (the filters' analytic shear), plus Gaussian noise of the covariance of a stamp at
the given S/N, the same noise for both shears.  P, Q, R come from the main template set.
Isolates the likelihood and estimator from images, PSF division, WCS and centring.

Run::

    PYTHONPATH=src python scripts/moments_toy.py TARGETS.fits TEMPLATES.fits --snr 30
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from validate_moments import (
    FLUX_MEAN,
    HLR_MEAN,
    STAMP,
    Observation,
    noise_sigma,
    profile,
    psf_observation,
    render,
    summarise,
    with_fluxes,
)

from pqrshear import Jacobian
from pqrshear.moments import KSigmaWeight, TemplateSampler, TemplateSet, measure_moments


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("targets")
    ap.add_argument("templates")
    ap.add_argument("--snr", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--correction", default="delta")
    ap.add_argument("--flux-copies", type=int, default=1)
    ap.add_argument("--sigma-cut", type=float, default=6.0)
    ap.add_argument("--save-terms", default=None,
                    help="write P, Q, R to this .npz, for scripts/moments_paired.py")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    tgt = with_fluxes(TemplateSet.read(args.targets), 1, np.random.default_rng(args.seed + 1))
    fseed = args.seed + 1 if args.templates == args.targets else args.seed + 2
    tpl = with_fluxes(TemplateSet.read(args.templates), args.flux_copies,
                      np.random.default_rng(fseed))
    w = KSigmaWeight(tpl.weight.sigma, tpl.weight.N)
    jac = Jacobian.centred((STAMP, STAMP))
    sig = noise_sigma(args.snr)
    cov = measure_moments(Observation(render(profile(HLR_MEAN, FLUX_MEAN, 0, 0), jac),
                                      weight=np.full((STAMP, STAMP), 1 / sig ** 2),
                                      jacobian=jac, psf=psf_observation(jac)), w).cov_even
    # the toy's targets are template moments plus noise, with no centring: no centroid density
    sampler = TemplateSampler(tpl, cov, args.sigma_cut, centroid_density=False)
    n = len(tgt)
    # pairs: (4j, 4j + 2) and (4j + 1, 4j + 3)
    order = np.arange(n).reshape(-1, 4)[:, [0, 2, 1, 3]].reshape(-1)
    noise = rng.multivariate_normal(np.zeros(4), cov, n)
    corr = None if args.correction == "none" else args.correction
    P = np.zeros((2, n, 3))
    Q = np.zeros((2, n, 3, 2))
    R = np.zeros((2, n, 3, 2, 2))
    Qr, Rr = np.zeros_like(Q), np.zeros_like(R)
    for run_i, idx in enumerate((1, 2)):
        for k, t in enumerate(order):
            p, q, r, _, raw = sampler.pqr(tgt.m[t, idx, :4] + noise[k], cov,
                                          correction=corr, return_raw=True)
            P[run_i, k], Q[run_i, k], R[run_i, k] = p, q, r
            Qr[run_i, k], Rr[run_i, k] = raw[1], raw[2]
    if args.save_terms:
        np.savez(args.save_terms, P=P, Q=Q, R=R, Qr=Qr, Rr=Rr)
    print(json.dumps(dict(summarise(P, Q, R, n // 2),
                          uncorrected=summarise(P, Qr, Rr, n // 2), snr=args.snr,
                          correction=str(corr), targets=n, templates=len(tpl)), indent=1))


if __name__ == "__main__":
    raise SystemExit(main())
