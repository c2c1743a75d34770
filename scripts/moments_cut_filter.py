"""Cost of MomentMethod's exact sigma cut against the tree's candidates alone.

Targets: ring pairs of the GalSim campaign of docs/moments.md (Using it: exp, Moffat PSF,
32-pixel stamps, S/N 30, seed 3), measured at the +shear half's points with a template
file built for that campaign::

    PYTHONPATH=src python -m pqrshear.cli templates --config c.yaml --out t.fits
    PYTHONPATH=src python scripts/moments_cut_filter.py t.fits [--pairs 50]

with ``c.yaml`` = ``{seed: 3, method: moments, sim: {backend: galsim, psf: moffat,
stamp_size: 32, s2n: 30}}``.  Prints the per-target process time of the tree query, the
query plus the filter, ``TemplateSampler.pqr`` on the tree's candidates, and
``MomentMethod.measure`` (moments, filter, sum), twice each, and the median candidate
counts before and after the filter.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pqrshear.campaign.plan import pair_rng
from pqrshear.campaign.task import half_points, sim_spec
from pqrshear.config import config_from_dict
from pqrshear.methods import make_method
from pqrshear.moments.moments import measure_moments
from pqrshear.sim import simulate_sheared_pairs

SIM = {"s2n": 30, "backend": "galsim", "psf": "moffat", "stamp_size": 32}


def _per_target(fn, items) -> float:
    t0 = time.process_time()
    for x in items:
        fn(x)
    return 1e3 * (time.process_time() - t0) / len(items)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("templates", help="template file of the campaign")
    p.add_argument("--pairs", type=int, default=50)
    args = p.parse_args(argv)
    cfg = config_from_dict({"seed": 3, "method": "moments", "sim": dict(SIM)})
    method = make_method(cfg, templates=args.templates)
    points = half_points(cfg, 1.0)
    obs = []
    for pid in range(args.pairs):
        pair = simulate_sheared_pairs(sim_spec(cfg), pair_rng(cfg.seed, 10, pid),
                                      [tuple(cfg.sim.shear)])[0]
        obs += list(pair.obs)
    method.measure(obs[0], points)  # compile, build the tree
    mom = [measure_moments(o, method.weight) for o in obs]
    sampler = method._sampler_at(points, mom[0].cov_even)
    for _ in range(2):
        tree = _per_target(lambda m: sampler.candidates(m.even, m.cov_even), mom)
        cut = _per_target(lambda m: method._within_cut(sampler, m.even, m.cov_even), mom)
        pqr = _per_target(lambda m: sampler.pqr(m.even, m.cov_even), mom)
        full = _per_target(lambda o: method.measure(o, points), obs)
        print(f"ms per target: tree {tree:.2f}, tree + filter {cut:.2f}, pqr on the tree's "
              f"candidates {pqr:.2f}, MomentMethod.measure {full:.2f}")
    raw = [len(sampler.candidates(m.even, m.cov_even)) for m in mom]
    kept = [len(method._within_cut(sampler, m.even, m.cov_even)) for m in mom]
    print(f"median candidates: tree {np.median(raw):.0f}, within the cut {np.median(kept):.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
