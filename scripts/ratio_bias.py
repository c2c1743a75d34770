"""The importance sampler's finite-sample biases on Figure 2 galaxies, paired.

The galaxies, noise and fits of a ``fig2box-*`` point (the same configuration and seed,
so the same pairs), with every object sampled with a pool of ``--pool`` importance
samples (the sampler's own proposals), cut at random into ``--split`` disjoint subsets
of ``pool / split`` samples kept in the order drawn.  Each galaxy's P, Q, R are computed
from the pool and from every subset in three ways, from the same samples:

- ``plain``: no correction;
- ``jackknife``: the campaigns' per-galaxy delete-a-group correction
  (``estimate.correction``), on contiguous groups of the samples in the order drawn (the
  importance sampler draws its defensive component last, so the groups are not alike);
- ``jackknife_shuffled``: the same correction after a random permutation of the samples
  (groups alike);
- ``delta``: the delta-method correction (``estimate.correction: delta``), which does
  not depend on the order (runs before it have the other three only).

With ``m(n)`` the ensemble's m when each galaxy's terms come from ``n`` samples,

    b = mean over subsets of m(subset) - m(whole pool)

is the second-order (ratio) bias, with a small error: the galaxies, their noise and the
parts of the sampling noise linear in it are common to both terms and cancel (the subsets
partition the pool); ``m(n) - m(oo) = b * split / (split - 1)`` for a bias in ``1/n``.
The differences between the three ways on the same samples (``plain - jackknife`` and so
on) are paired in the same way.  With ``--pool 1000 --split 1`` the pool is exactly a
campaign's draw and its ``jackknife`` terms are the campaign's.

Work is done in chunks of ``--chunk`` pairs, each written to ``OUT/chunk-NNNNN.json`` (the
additive sums of every variant); a killed run resumes, and a larger ``--pairs`` extends
it.  ``python scripts/ratio_bias.py --model dev --s2n 15 --pairs 10000 --workers 2`` (a
``fig2box`` point), or ``--row NAME [--set KEY=VALUE ...] --out DIR`` (any row of the
plan); ``--report`` prints the result of what is there.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

VARIANTS = ("plain", "jackknife", "jackknife_shuffled", "delta")
CONFIG_NAME = "config.json"


def config_for(row: str, pool: int, overrides=()):
    """The configuration of plan row ``row`` (``scripts/validate.py --list``) with ``pool``
    importance samples per object, in the order drawn, and ``overrides`` (``KEY=VALUE``)."""
    import validate

    from pqrshear.config import apply_overrides, load_config
    from pqrshear.errors import PqrshearError

    found = next((r for r in validate.plan() if r["name"] == row), None)
    if found is None:
        raise SystemExit(f"no plan row {row!r} (python scripts/validate.py --list)")
    # the samples in the order drawn, whatever the row says: the script orders them itself
    # and computes every correction itself (the posterior target's jackknife in that order
    # is refused by the configuration, so there the row's own is left out)
    over = {**found["set"], "fit.isample.n_samples": pool, "fit.isample.shuffle": False}
    try:
        if apply_overrides(load_config(found["path"], found["set"]),
                           list(overrides)).fit.isample.target == "posterior":
            over["estimate.correction"] = None
        cfg = apply_overrides(load_config(found["path"], over), list(overrides))
    except PqrshearError as err:
        raise SystemExit(f"--set: {err}") from None
    if cfg.fit.sampler != "isample" or cfg.fit.isample.n_samples != pool \
            or cfg.fit.isample.shuffle:
        raise SystemExit("the overrides must keep the importance sampler, --pool samples "
                         "and fit.isample.shuffle false")
    return cfg


def cuts(n: int, split: int, rng: np.random.Generator):
    """Index sets of one object's ``n`` samples: the pool, then ``split`` random disjoint
    subsets; each in the order drawn (``drawn``) and in a random order (``shuffled``)."""
    parts = [np.arange(n)] + [np.sort(c) for c in np.array_split(rng.permutation(n), split)]
    return parts, [rng.permutation(idx) for idx in parts]


def _chunk(args):
    """Measure the pairs of one chunk; the sums of every variant at the truth."""
    from pqrshear.campaign.plan import pair_rng
    from pqrshear.campaign.task import measure_pair, population_prior
    from pqrshear.estimate import PQRSums
    from pqrshear.estimate.pergalaxy import terms_at_points
    from pqrshear.flags import flag_mask

    cfg, split, first, n_pairs = args
    prior = population_prior(cfg).full
    center = np.asarray(cfg.stencil_center, dtype=np.float64)
    drop = flag_mask(cfg.estimate.drop_flags)
    objs, pids = [], []
    for pid in range(first, first + n_pairs):
        got = measure_pair(cfg, pid, pair_rng(cfg.seed, cfg.run.pairs_per_task, pid))
        objs.extend(got)
        pids.extend([pid] * len(got))
    pids = np.array(pids)
    rejected = np.array([bool(o.flags & drop) or np.size(o.g1) == 0 for o in objs])
    # one random cut of each object's pool into `split` subsets, each in draw order, and
    # a random order of each
    drawn = [[] for _ in range(split + 1)]
    shuffled = [[] for _ in range(split + 1)]
    for o, pid in zip(objs, pids, strict=True):
        rng = np.random.default_rng([cfg.seed, pid, 20141209])
        for target, sets in zip((drawn, shuffled), cuts(np.size(o.g1), split, rng),
                                strict=True):
            for k, order in enumerate(sets):
                target[k].append(tuple(None if a is None else a[order]
                                       for a in (o.g1, o.g2, o.weights, o.T)))
    out = {"first_pair": first, "n_pairs": n_pairs, "nlike": int(sum(o.nlike for o in objs))}
    usable = ~rejected
    terms = {}
    for corr, sets in (("plain", drawn), ("jackknife", drawn),
                       ("jackknife_shuffled", shuffled), ("delta", drawn)):
        c = {"plain": None, "delta": "delta"}.get(corr, "jackknife")
        terms[corr] = [terms_at_points(prior, s, center[None, :], c, cfg.estimate.n_groups)
                       for s in sets]
        for t in terms[corr]:
            usable &= t[5][:, 0]  # a pair enters every variant or none
    for corr in VARIANTS:
        out[corr] = [PQRSums.from_terms(t[3][:, 0], t[4][:, 0], usable, center,
                                        pids).to_dict() for t in terms[corr]]
    return out


def _m(sums, g_true):
    return sums.shear()[0][0] / g_true - 1.0


#: the paired differences ``report`` gives, between variants on the same samples
DIFFERENCES = (("plain", "jackknife"), ("plain", "jackknife_shuffled"),
               ("jackknife", "jackknife_shuffled"), ("plain", "delta"),
               ("jackknife_shuffled", "delta"))


def report(out: str) -> dict:
    """What a run holds, with a delete-one-chunk jackknife error on every number.

    Per variant: ``m_pool``, ``m_subsets`` (mean over the subsets) and, with ``split > 1``,
    ``b = m_subsets - m_pool``.  ``A-B``: ``m_A - m_B`` of the pool and of the subsets for
    each pair of :data:`DIFFERENCES`; with ``split = 1``, where the "subset" is the pool
    again in a second random order, also ``both``, their mean (the order's effect
    averaged over two shuffles).
    """
    from pqrshear.estimate import PQRSums, jackknife_cov

    with open(os.path.join(out, CONFIG_NAME)) as fh:
        meta = json.load(fh)
    g = meta["shear"][0]
    chunks = []
    for name in sorted(os.listdir(out)):
        if name.startswith("chunk-") and name.endswith(".json"):
            with open(os.path.join(out, name)) as fh:
                chunks.append(json.load(fh))
    if len(chunks) < 2:
        raise SystemExit(f"{out}: fewer than 2 chunks")
    n = len(chunks)
    variants = [v for v in VARIANTS if all(v in c for c in chunks)]
    differences = [(a, b) for a, b in DIFFERENCES if a in variants and b in variants]
    # parts[variant, chunk, sums]: the pool, then the subsets
    parts = np.array([[[PQRSums.from_dict(d) for d in c[corr]] for c in chunks]
                      for corr in variants], dtype=object)
    total = parts.sum(axis=1)
    index = {v: i for i, v in enumerate(variants)}
    names = []
    for v in variants:
        names += [(v, "m_pool"), (v, "m_subsets"), (v, "b")]
    for a, b in differences:
        names += [(f"{a}-{b}", "pool"), (f"{a}-{b}", "subsets"), (f"{a}-{b}", "both")]

    def stat(tot):
        ms = np.array([[_m(s, g) for s in row] for row in tot])
        m_pool, m_sub = ms[:, 0], ms[:, 1:].mean(axis=1)
        vals = []
        for i in range(len(variants)):
            vals += [m_pool[i], m_sub[i], m_sub[i] - m_pool[i]]
        for a, b in differences:
            ia, ib = index[a], index[b]
            d_pool, d_sub = m_pool[ia] - m_pool[ib], m_sub[ia] - m_sub[ib]
            vals += [d_pool, d_sub, 0.5 * (d_pool + d_sub)]
        return np.array(vals)

    value = stat(total)
    jk = np.array([stat(total - parts[:, i]) for i in range(n)])
    err = np.sqrt(np.diag(jackknife_cov(jk)[0]))
    res = {"n_pairs": sum(c["n_pairs"] for c in chunks), "n_chunks": n,
           "pool": meta["pool"], "split": meta["split"],
           "nlike": sum(c["nlike"] for c in chunks)}
    for (group, key), v, e in zip(names, value, err, strict=True):
        if (key == "b" and meta["split"] == 1) or (key == "both" and meta["split"] > 1):
            continue
        res.setdefault(group, {})[key] = v
        res[group][key + "_err"] = e
    return res


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", choices=("exp", "dev"),
                        help="with --s2n: the plan row fig2box-MODEL-sNNNN")
    parser.add_argument("--s2n", type=int, default=15)
    parser.add_argument("--row", help="any plan row instead (scripts/validate.py --list)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a configuration key of the row (repeatable)")
    parser.add_argument("--pairs", type=int, default=2000)
    parser.add_argument("--pool", type=int, default=4000)
    parser.add_argument("--split", type=int, default=4)
    parser.add_argument("--chunk", type=int, default=100)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", default=None,
                        help="default results/ratio_bias/MODEL-sNNNN-poolP-splitK, or "
                        "ROW-poolP-splitK; needed with --set")
    parser.add_argument("--report", action="store_true", help="only report what is there")
    args = parser.parse_args(argv)
    if args.report and args.out:
        out = args.out
    else:
        if (args.model is None) == (args.row is None):
            raise SystemExit("give --model (a fig2box point) or --row, not both")
        if args.set and not args.out:
            raise SystemExit("--set needs --out (the default name does not hold the overrides)")
        stem = args.row or f"{args.model}-s{args.s2n:04d}"
        out = args.out or os.path.join(ROOT, "results", "ratio_bias",
                                       f"{stem}-pool{args.pool}-split{args.split}")
    if args.report:
        if not os.path.isfile(os.path.join(out, CONFIG_NAME)):
            raise SystemExit(f"{out}: not a ratio_bias run (no {CONFIG_NAME})")
        print(json.dumps(report(out), indent=1))
        return
    if args.pairs <= 0 or args.chunk <= 0 or args.pairs % args.chunk:
        raise SystemExit("--pairs must be a positive multiple of --chunk")
    if args.split < 1 or args.pool < 2 * args.split:
        raise SystemExit("need --split >= 1 and at least 2 samples per subset "
                         "(--pool >= 2 --split)")
    row = args.row or f"fig2box-{args.model}-s{args.s2n:04d}"
    cfg = config_for(row, args.pool, args.set)
    meta = {"model": cfg.sim.model if args.row else args.model,
            "s2n": cfg.sim.s2n if args.row else args.s2n, "pool": args.pool,
            "split": args.split, "chunk": args.chunk, "seed": cfg.seed,
            "shear": list(cfg.sim.shear), "config_hash": cfg.hash()}
    if args.row:
        meta.update(row=args.row, set=list(args.set))
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, CONFIG_NAME)
    if os.path.exists(path):
        with open(path) as fh:
            old = json.load(fh)
        if old != meta:
            raise SystemExit(f"{out} holds another run: {old}")
    else:
        with open(path, "w") as fh:
            json.dump(meta, fh, indent=1)
    todo = [(cfg, args.split, first, args.chunk) for first in range(0, args.pairs, args.chunk)
            if not os.path.exists(os.path.join(out, f"chunk-{first // args.chunk:05d}.json"))]
    with ProcessPoolExecutor(args.workers) as ex:
        for job, res in zip(todo, ex.map(_chunk, todo), strict=True):
            name = os.path.join(out, f"chunk-{job[2] // args.chunk:05d}.json")
            with open(name + ".tmp", "w") as fh:
                json.dump(res, fh)
            os.replace(name + ".tmp", name)
            print(f"{name}: done", flush=True)
    print(json.dumps(report(out), indent=1))


if __name__ == "__main__":
    main()
