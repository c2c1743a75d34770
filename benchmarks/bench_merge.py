"""Cost of the sampler's model with its narrowest Gaussians merged (``fit.merge_tol``).

Each galaxy is measured twice by ``fit_galaxy`` (PSF fit, LM, importance sampling, the
pixel's box), with the model's own table and with ``merge_tol`` (default 1e-4, the
default of ``fit.merge_tol``), in alternating order, from the same seed: the paper's galaxies of
``bench_fit.py`` (T = 4, a Gaussian PSF of T = 4, 32 x 32) for exp and dev at S/N 10
and 100, and the GalSim exp galaxy through an elliptical Moffat (beta 3.5) fitted with
3 Gaussians by LM (``bench_psf.py``, ``measure``'s PSF fit) at S/N 50.  Prints the mean
time per object of each, their ratio, the Gaussians in the sampled model, and the
largest difference of the posterior mean shape between the two over its error.

    python benchmarks/bench_merge.py [--n 30] [--tol 1e-4]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from bench_fit import make_obs  # noqa: E402
from bench_psf import _galaxy  # noqa: E402

from pqrshear.fitting import fit_galaxy  # noqa: E402
from pqrshear.priors import JointPrior  # noqa: E402

CASES = (("dev", 10, "gauss"), ("dev", 100, "gauss"), ("exp", 10, "gauss"),
         ("exp", 100, "gauss"), ("exp", 50, "moffat"))


def _obs(model, s2n, psf, rng):
    return make_obs(model, s2n, rng) if psf == "gauss" else _galaxy("moffat", rng, s2n)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=30, help="galaxies per case")
    parser.add_argument("--tol", type=float, default=1e-4, help="merge_tol")
    args = parser.parse_args(argv)
    prior = JointPrior.paper()
    rng = np.random.default_rng(7)
    print(f"fit_galaxy with the model's own table and with merge_tol = {args.tol:g}, "
          f"{args.n} galaxies per case, the same draws, interleaved")
    print("| galaxy | PSF fit | S/N | ms, own table | ms, merged | ratio | Gaussians | "
          "max abs(d mean g) / sigma |")
    print("|---|---|---|---|---|---|---|---|")
    for model, s2n, psf in CASES:
        kw = dict(pixel_integration="box")
        if psf == "moffat":
            kw.update(psf_method="lm", psf_ngauss=3)
        times = {None: [], args.tol: []}
        ngauss, dg = [], []
        for i in range(args.n + 1):
            obs = _obs(model, s2n, psf, rng)
            seed = int(rng.integers(2**31))
            fits = {}
            for tol in ((None, args.tol) if i % 2 else (args.tol, None)):
                t0 = time.perf_counter()
                fits[tol] = fit_galaxy(obs, model, prior, rng=np.random.default_rng(seed),
                                       merge_tol=tol, **kw)
                if i:  # the first is compilation
                    times[tol].append(time.perf_counter() - t0)
            exact, merged = fits[None], fits[args.tol]
            ngauss.append((exact.model_ngauss, merged.model_ngauss))
            if i and exact.samples is not None and merged.samples is not None:
                err = np.sqrt(np.diag(exact.samples.cov())[2:4])
                dg.append(np.max(np.abs(merged.samples.mean()[2:4]
                                        - exact.samples.mean()[2:4]) / err))
        a, b = np.mean(times[None]) * 1e3, np.mean(times[args.tol]) * 1e3
        n0, n1 = np.median(np.array(ngauss), axis=0)
        label = "Gaussian, EM 1" if psf == "gauss" else "Moffat 3.5, LM 3"
        print(f"| {model} | {label} | {s2n} | {a:.2f} | {b:.2f} | {b / a:.2f} | "
              f"{n0:.0f} -> {n1:.0f} | {max(dg):.1e} |")


if __name__ == "__main__":
    main()
