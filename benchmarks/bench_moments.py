"""Cost per target of the Fourier-moment method against the model fit, on the same stamps.

GalSim exponential disks of the moments validation (``scripts/validate_moments.py``: r50
log-normal around 1.6 px, a Moffat PSF of FWHM 3 px drawn with its pixel, a random WCS per
object, 48x48 stamps) at S/N ``--snr``.  For each stamp, interleaved, the process time of:
the moments alone (transform, PSF division, centring, covariance), the whole moment
measurement (moments and the template sum at the three expansion points of the
validation), and the model fit with ``measure``'s defaults (``ModelFitMethod``: exp model,
PSF fit, LM, importance sampling, P, Q, R at the same points).  Prints medians and means,
the templates each target summed, and the ratio of the model fit's cost to the moments'.

Templates: ``--template-file`` (unit-flux templates from ``validate_moments.py
--build-only``), or built here: ``--templates`` galaxies with ``--rotations`` turns.

    PYTHONPATH=src:scripts python benchmarks/bench_moments.py [--n 200] [--snr 30]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "scripts"))
from validate_moments import (  # noqa: E402
    SHEAR,
    build_templates,
    draw_galaxy,
    noise_sigma,
    profile,
    psf_observation,
    random_jacobian,
    render,
    with_fluxes,
)

from pqrshear import Observation  # noqa: E402
from pqrshear.config import MeasureConfig  # noqa: E402
from pqrshear.methods.fit import ModelFitMethod  # noqa: E402
from pqrshear.moments import (  # noqa: E402
    KSigmaWeight,
    MomentMethod,
    TemplateSet,
    measure_moments,
)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="stamps")
    ap.add_argument("--snr", type=float, default=30.0)
    ap.add_argument("--templates", type=int, default=625)
    ap.add_argument("--rotations", type=int, default=16)
    ap.add_argument("--template-file", default=None)
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args(argv)
    weight = KSigmaWeight(2.5, 8)
    points = np.array([[0.0, 0.0], [SHEAR, 0.0], [-SHEAR, 0.0]])
    t0 = time.perf_counter()
    if args.template_file:
        unit = TemplateSet.read(args.template_file)
    else:
        unit = build_templates(args.templates, weight, points, np.random.default_rng(8),
                               args.rotations)
    templates = with_fluxes(unit, 1, np.random.default_rng(9))
    build_s = time.perf_counter() - t0
    moments = MomentMethod(templates, min_templates=100)
    # measure's defaults: exp model, its priors and fit options (unit-pixel priors: the
    # stamps' pixels are about 1 in sky units)
    fit = ModelFitMethod.from_config(MeasureConfig.from_dict({}))
    rng = np.random.default_rng(args.seed)
    sigma_n = noise_sigma(args.snr)
    stamps = []
    for _ in range(args.n):
        hlr, flux, g1, g2 = draw_galaxy(rng)
        jac = random_jacobian(rng)
        img = render(profile(hlr, flux, g1, g2), jac, rng.uniform(-0.5, 0.5, 2))
        stamps.append(Observation(img + rng.normal(0, sigma_n, img.shape),
                                  weight=np.full(img.shape, sigma_n ** -2), jacobian=jac,
                                  psf=psf_observation(jac)))
    # compile (or load) every kernel before timing
    moments.measure(stamps[0], points)
    fit.measure(stamps[0], points, np.random.default_rng(0))
    t_mom, t_meas, t_fit, used = [], [], [], []
    for i, obs in enumerate(stamps):
        a = time.process_time()
        measure_moments(obs, weight, psf_cache=moments._psf_cache)
        b = time.process_time()
        res = moments.measure(obs, points)
        c = time.process_time()
        fit.measure(obs, points, np.random.default_rng(i))
        d = time.process_time()
        t_mom.append(b - a)
        t_meas.append(c - b)
        t_fit.append(d - c)
        used.append(res.values["n_templates"])
    ms = {k: 1e3 * np.array(v) for k, v in
          (("moments", t_mom), ("moment method", t_meas), ("model fit", t_fit))}
    print(f"{args.n} stamps, S/N {args.snr:g}, {len(templates)} templates "
          f"(built or read in {build_s:.1f} s); CPU ms per target")
    for name, v in ms.items():
        print(f"  {name:14s} median {np.median(v):7.2f}  mean {v.mean():7.2f}")
    print(f"  template sum   median {np.median(ms['moment method'] - ms['moments']):7.2f}")
    print(f"  templates summed: median {np.median(used):.0f}, 10-90 % "
          f"{np.percentile(used, 10):.0f}-{np.percentile(used, 90):.0f}")
    fit_ms, mom_ms = ms["model fit"], ms["moment method"]
    print(f"  model fit / moment method: median {np.median(fit_ms) / np.median(mom_ms):.1f}, "
          f"mean {fit_ms.mean() / mom_ms.mean():.1f} (the fit's P, Q, R step, vectorised "
          "later over the catalog, not included)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
