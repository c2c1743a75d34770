"""Cold start: import and the first object of the whole chain, compiling or from the cache.

Runs, in fresh Python processes, ``import pqrshear`` and then one object through the whole
chain with ``measure``'s settings (PSF fit by LM of one Gaussian on a Gaussian PSF image,
LM, the importance sampler aimed at the posterior, P, Q, R with the jackknife
correction), and prints the wall time of each part: first with an empty numba cache
(``NUMBA_CACHE_DIR`` in a new temporary folder: every kernel compiles), then twice with
that cache filled.

    python benchmarks/bench_cold_start.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import json, time
t0 = time.perf_counter()
import numpy as np
import pqrshear
from pqrshear import GMix, Observation
from pqrshear.estimate import galaxy_pqr
from pqrshear.fitting import fit_galaxy
from pqrshear.priors import BAPrior, JointPrior
t1 = time.perf_counter()
rng = np.random.default_rng(1)
psf = GMix.gaussian(4.0)
psf_im = psf.render((25, 25), nsub=4)
im = GMix.from_model("exp", (0, 0, 0.2, 0.1, 4.0, 100.0)).convolve(psf).render((32, 32),
                                                                            nsub=4)
sigma = np.sqrt(np.sum(im**2)) / 50.0
im = im + rng.normal(0, sigma, im.shape)
obs = Observation(im, np.full(im.shape, 1 / sigma**2),
                  psf=Observation(psf_im / psf_im.sum()))
prior = JointPrior.paper(shape=BAPrior(0.3))
fit = fit_galaxy(obs, "exp", prior, "isample", rng, pixel_integration="box",
                 psf_method="lm", psf_ngauss=1, merge_tol=1e-4,
                 sampler_kw={"target": "posterior"})
g = fit.samples.g
galaxy_pqr(BAPrior(0.3), g[None, :, 0], g[None, :, 1], weights=fit.samples.weights[None],
           expand=(0.0, 0.0), correction="jackknife")
t2 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "first object": t2 - t1, "flags": int(fit.flags)}))
"""


def run(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PQRSHEAR_NUMBA_CACHE="1")
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    with tempfile.TemporaryDirectory() as cache:
        rows = [("compiling (empty cache)", run(cache))]
        rows += [(f"from the cache ({k})", run(cache)) for k in (1, 2)]
    print("| start | import s | first object s | total s |")
    print("|---|---|---|---|")
    for name, r in rows:
        print(f"| {name} | {r['import']:.2f} | {r['first object']:.2f} | "
              f"{r['import'] + r['first object']:.2f} |")


if __name__ == "__main__":
    main()
