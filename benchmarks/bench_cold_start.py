"""Cold start: import and the first object of the whole chain, compiling or from the cache.

Runs, in fresh Python processes, ``import pqrshear`` and then one object through the whole
chain (``bench_fit.make_obs``'s exp galaxy at S/N 50 on the paper's Gaussian PSF; PSF fit
by LM of one Gaussian, LM, and ``measure``'s sampler settings: the box, the merged model,
the importance sampler aimed at the posterior; P, Q, R with the jackknife correction),
and prints the wall time of each part: first with an empty numba cache
(``NUMBA_CACHE_DIR`` in a new temporary folder: every kernel compiles), then twice with
that cache filled.

    python benchmarks/bench_cold_start.py
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

#: the child process: the galaxy of ``bench_fit.make_obs`` (exp, S/N 50, the paper's
#: Gaussian PSF), fitted with measure's sampler settings
CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
import pqrshear
from pqrshear.estimate import galaxy_pqr
from pqrshear.fitting import fit_galaxy
from pqrshear.priors import BAPrior, JointPrior
t1 = time.perf_counter()
sys.path.insert(0, BENCHMARKS)
from bench_fit import make_obs
rng = np.random.default_rng(1)
obs = make_obs("exp", 50, rng)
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
    here = os.path.dirname(os.path.abspath(__file__))
    code = f"BENCHMARKS = {here!r}\n" + CHILD
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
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
