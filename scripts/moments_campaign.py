"""A resumable validation run of the Fourier-moment method: validate_moments.py's set-up in
chunks of ring pairs, each chunk's partial sums kept, so that a killed run loses nothing.

Each chunk draws its pairs from its own stream (``default_rng([seed, chunk])``): the same
seed gives the same numbers whatever the order or the number of processes.  A chunk is
written (``OUT/chunk_NNNN.npz``) with, for each of its 10 groups of pairs, the sums of
Q/P and of the curvature of both shear runs over the pairs usable in both, the count of
pairs kept and of targets per flag; ``OUT/summary.json`` gives m and c with a jackknife
over all groups.  With ``--controls`` each target is also summed without the centroid
density and about its noiseless centre (the paired controls of ``docs/moments.md``).

Run::

    PYTHONPATH=src python scripts/moments_campaign.py OUT --snr 15 --chunks 40 \
        --template-file /tmp/t625x16.fits [--controls] [--workers 1]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import time

import numpy as np
from validate_moments import (
    POPULATIONS,
    PSFS,
    SHEAR,
    STAMP,
    draw_extra,
    draw_galaxy,
    galaxy,
    moments_at_true_centre,
    noise_sigma,
    pair_sums,
    profile,
    psf_observation,
    random_jacobian,
    render,
    shear_stats,
    with_fluxes,
)

from pqrshear import Jacobian, Observation
from pqrshear.errors import PqrshearError
from pqrshear.estimate import jackknife_cov
from pqrshear.moments import (
    FluxSelection,
    MomentMethod,
    TemplateSampler,
    TemplateSet,
    dropped_terms,
    measure_moments,
)

GROUPS_PER_CHUNK = 10
VARIANTS = ("main", "no_centroid_density", "true_centre")
#: with --select-snr: every target cut at M_F >= snr * sigma_F, dropped ones with the
#: selection term, and the same kept targets with the dropped ones left out (the control)
#: and "selected_field": the kept targets with the field's expected-count term, the
#: likelihood of detections in a field, -sum over placed targets of P_sel(g) (docs)
SELECTION_VARIANTS = ("selected", "selected_no_term", "selected_field")
#: with --template-groups K: the main terms with each of K blocks of templates left out
TEMPLATE_GROUP = "without_templates_"


def _terms(n_obj):
    return (np.zeros((2, n_obj, 3)), np.zeros((2, n_obj, 3, 2)),
            np.zeros((2, n_obj, 3, 2, 2)))


def measure_chunk(chunk, args, method, control, sigma_n, points, selection=None):
    """Per-group sums of one chunk of ``args.chunk_pairs`` ring pairs."""
    dropped = {}
    n_cut = np.zeros(2, dtype=np.int64)
    rng = np.random.default_rng([args.seed, chunk])
    n = args.chunk_pairs
    names = list(VARIANTS if args.controls else VARIANTS[:1])
    if selection is not None:
        names += SELECTION_VARIANTS
    n_groups = args.template_groups
    names += [f"{TEMPLATE_GROUP}{j}" for j in range(n_groups)]
    terms = {v: _terms(2 * n) for v in names}
    # the expected-count term of each placed target: -dP_sel and +d2P_sel (per run, point)
    field_q = np.zeros((2, 2 * n, 3, 2))
    field_c = np.zeros((2, 2 * n, 3, 2, 2))
    flags = np.zeros((2, 2 * n), dtype=np.int64)
    n_used = np.zeros((2, 2 * n), dtype=np.int64)
    weight = method.weight
    # with --template-blocks K: pair i of the run sums block i mod K (both members, both
    # shears), and the pairs of one block are one jackknife group
    K = args.template_blocks
    pair_block = (chunk * n + np.arange(n)) % K
    t0 = time.process_time()
    for p in range(n):
        hlr, flux, g1, g2 = draw_galaxy(rng)
        extra = draw_extra(rng, args.population)
        jac = random_jacobian(rng)
        offset = rng.uniform(-0.5, 0.5, 2)
        pobs = psf_observation(jac, PSFS[args.psf])
        noises = [rng.normal(0.0, sigma_n, (STAMP, STAMP)) for _ in range(2)]
        wmap = np.full((STAMP, STAMP), 1.0 / sigma_n ** 2)
        for member in range(2):
            intrinsic = galaxy(hlr, flux, g1, g2, extra, args.population, turned=member == 1)
            for run_i, sgn in enumerate((1.0, -1.0)):
                clean = render(intrinsic.shear(g1=sgn * SHEAR, g2=0.0), jac, offset,
                               PSFS[args.psf])
                obs = Observation(clean + noises[member], weight=wmap, jacobian=jac,
                                  psf=pobs)
                i = 2 * p + member
                res, deleted = method.measure_delete_groups(
                    obs, points, n_groups, block=pair_block[p]) if n_groups else (
                    method.measure(obs, points, block=pair_block[p]), None)
                flags[run_i, i] = res.flags
                n_used[run_i, i] = res.values["n_templates"]
                if res.terms is None:
                    continue
                for k, arr in enumerate(terms["main"]):
                    arr[run_i, i] = res.terms[k]
                for j in range(n_groups):
                    # a target without deleted terms (a dropped one) keeps the full set's
                    for k, arr in enumerate(terms[f"{TEMPLATE_GROUP}{j}"]):
                        arr[run_i, i] = res.terms[k] if deleted is None else deleted[k][j]
                if selection is not None:
                    kept = selection.keeps(res.values["moments"][0])
                    sigma_flux = float(np.sqrt(res.values["moments_cov"][0, 0]))
                    # the set the target was summed over (its block, with blocks)
                    key = (sigma_flux, pair_block[p])
                    drop = dropped.get(key)
                    if drop is None:
                        drop = dropped[key] = dropped_terms(
                            method.block_set(points, pair_block[p]), selection, sigma_flux)
                    cut = res.terms if kept else drop
                    # a left-out target: P = 1, Q = R = 0 adds nothing to the sums
                    none = (1.0, 0.0, 0.0)
                    for k in range(3):
                        terms["selected"][k][run_i, i] = cut[k]
                        left = res.terms[k] if kept else none[k]
                        terms["selected_no_term"][k][run_i, i] = left
                        terms["selected_field"][k][run_i, i] = left
                    # d(1 - P_sel) = -dP_sel: the term -P_sel(g) has gradient -dP_sel =
                    # drop's Q and curvature -d2(-P_sel) = d2P_sel = -drop's R
                    field_q[run_i, i] = drop[1]
                    field_c[run_i, i] = -drop[2]
                    n_cut[run_i] += not kept
                if args.controls:
                    even, cov = res.values["moments"][:4], res.values["moments_cov"]
                    out = control[pair_block[p]].pqr(even, cov)
                    for k, arr in enumerate(terms["no_centroid_density"]):
                        arr[run_i, i] = out[k]
                    out = control[pair_block[p]].pqr(moments_at_true_centre(clean, obs,
                                                                           weight), cov)
                    for k, arr in enumerate(terms["true_centre"]):
                        arr[run_i, i] = out[k]
    cpu = time.process_time() - t0
    groups = [np.flatnonzero(pair_block == b) for b in range(K)] if K > 1 else \
        np.array_split(np.arange(n), GROUPS_PER_CHUNK)
    save = {"cpu_s": cpu, "n_used": np.percentile(n_used, [10, 50, 90]), "n_cut": n_cut,
            "blocks": K}
    fl, counts = np.unique(flags, return_counts=True)
    save["flag_values"], save["flag_counts"] = fl, counts
    sums = {v: pair_sums(P, Q, R, n) for v, (P, Q, R) in terms.items()}
    if selection is not None:
        sqp, scurv, k = sums["selected_field"]
        for run_i, idx in enumerate((1, 2)):
            sqp[run_i] += field_q[run_i, :, idx].reshape(n, 2, 2).sum(axis=1)
            scurv[run_i] += field_c[run_i, :, idx].reshape(n, 2, 2, 2).sum(axis=1)
    # every variant on the pairs usable in all, so that their differences are paired; a
    # set with a block of templates left out may lose a pair the others keep: it is left
    # out of that set's sums only
    common = np.logical_and.reduce([k for v, (_, _, k) in sums.items()
                                    if not v.startswith(TEMPLATE_GROUP)])
    for v, (sqp, scurv, own) in sums.items():
        keep = common & own if v.startswith(TEMPLATE_GROUP) else common
        save[f"{v}_qp"] = np.stack([sqp[:, g][:, keep[g]].sum(axis=1) for g in groups])
        save[f"{v}_curv"] = np.stack([scurv[:, g][:, keep[g]].sum(axis=1) for g in groups])
        save[f"{v}_kept"] = np.array([keep[g].sum() for g in groups])
    return save


def chunk_files(out_dir):
    """The run's finished chunks (``chunk_NNNN.npz``; a write cut short leaves only a
    temporary file, which is not one)."""
    return sorted(f for f in os.listdir(out_dir) if re.fullmatch(r"chunk_\d{4}\.npz", f))


def group_sums(data, key):
    """A run's per-group sums of ``key`` over its chunks: one group per template block
    (the chunks' block sums added) or ``GROUPS_PER_CHUNK`` per chunk."""
    arrays = [d[key] for d in data]
    if "blocks" in data[0] and int(data[0]["blocks"]) > 1:
        return np.sum(arrays, axis=0)
    return np.concatenate(arrays)


def jackknife(qp, curv, pair_stat=None):
    """m, c1, c2 and their delete-one-group jackknife errors from group sums."""
    stat = pair_stat or shear_stats
    tq, tc = qp.sum(axis=0), curv.sum(axis=0)
    full = stat(tq, tc)
    reps = np.array([stat(tq - qp[k], tc - curv[k]) for k in range(len(qp))])
    return full, np.sqrt(np.diag(jackknife_cov(reps)[0]))


def summarise(out_dir, variants):
    files = chunk_files(out_dir)
    data = [np.load(os.path.join(out_dir, f)) for f in files]
    summary = {"chunks": len(files), "cpu_s": float(sum(d["cpu_s"] for d in data))}
    for v in variants:
        if f"{v}_qp" not in data[0]:
            continue
        qp, curv = group_sums(data, f"{v}_qp"), group_sums(data, f"{v}_curv")
        full, err = jackknife(qp, curv)
        summary[v] = {"m": full[0], "m_err": err[0], "c1": full[1], "c1_err": err[1],
                      "c2": full[2], "c2_err": err[2],
                      "pairs_kept": int(sum(d[f"{v}_kept"].sum() for d in data))}
        if v != "main":
            # paired: the same groups and pairs
            mq, mc = group_sums(data, "main_qp"), group_sums(data, "main_curv")
            both = np.concatenate([qp, mq], axis=1)
            bothc = np.concatenate([curv, mc], axis=1)

            def diff(tq, tc):
                return np.array([shear_stats(tq[2:], tc[2:])[0] - shear_stats(tq[:2],
                                                                              tc[:2])[0]])

            d_full, d_err = jackknife(both, bothc, diff)
            summary[v]["main_minus_this"] = d_full[0]
            summary[v]["main_minus_this_err"] = d_err[0]
    if f"{TEMPLATE_GROUP}0_qp" in data[0] and "main" in summary:
        summary["main"].update(template_error(data))
    flags = {}
    for d in data:
        for f, c in zip(d["flag_values"], d["flag_counts"], strict=True):
            flags[int(f)] = flags.get(int(f), 0) + int(c)
    summary["flags"] = {str(k): v for k, v in sorted(flags.items())}
    summary["targets_cut"] = int(sum(d["n_cut"].sum() for d in data if "n_cut" in d))
    summary["n_templates_used_median"] = float(np.median([d["n_used"][1] for d in data]))
    return summary


def template_error(data):
    """The error of m, c1, c2 from the finite template set, the targets fixed: a
    delete-one-block jackknife over the templates (each block's variant summed over all
    chunks' kept pairs)."""
    K = sum(1 for k in data[0] if k.startswith(TEMPLATE_GROUP) and k.endswith("_qp"))
    reps = []
    for j in range(K):
        v = f"{TEMPLATE_GROUP}{j}"
        tq, tc = group_sums(data, f"{v}_qp").sum(axis=0), group_sums(data,
                                                                     f"{v}_curv").sum(axis=0)
        reps.append(shear_stats(tq, tc))
    err = np.sqrt(np.diag(jackknife_cov(np.array(reps))[0]))
    return {"template_groups": K, "m_err_templates": err[0], "c1_err_templates": err[1],
            "c2_err_templates": err[2]}


def paired_runs(dir_a, dir_b, variant="main"):
    """m of two runs on the same targets (the same seed and chunks: their common chunks)
    and ``m_b - m_a`` with one jackknife over the same groups."""
    common = sorted(set(chunk_files(dir_a)) & set(chunk_files(dir_b)))
    if not common:
        raise SystemExit(f"{dir_a} and {dir_b} have no chunk in common")
    data = [[np.load(os.path.join(d, f)) for f in common] for d in (dir_a, dir_b)]
    blocks = {int(run[0]["blocks"]) if "blocks" in run[0] else 1 for run in data}
    if len(blocks) > 1:
        raise SystemExit(f"{dir_a} and {dir_b} group their pairs differently (another "
                         "--template-blocks): they cannot be paired")
    qp = np.concatenate([group_sums(run, f"{variant}_qp") for run in data], axis=1)
    curv = np.concatenate([group_sums(run, f"{variant}_curv") for run in data], axis=1)

    def stat(tq, tc):
        a, b = shear_stats(tq[:2], tc[:2])[0], shear_stats(tq[2:], tc[2:])[0]
        return np.array([a, b, b - a])

    full, err = jackknife(qp, curv, stat)
    return {"chunks": len(common), "m_a": full[0], "m_a_err": err[0], "m_b": full[1],
            "m_b_err": err[1], "m_b_minus_a": full[2], "m_b_minus_a_err": err[2]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--snr", type=float, default=15.0)
    ap.add_argument("--chunks", type=int, default=10)
    ap.add_argument("--first-chunk", type=int, default=0,
                    help="start at this chunk (a second process on the same run measures "
                         "its later chunks; each skips the chunks already written)")
    ap.add_argument("--chunk-pairs", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--template-file", default=None)
    ap.add_argument("--sigma-cut", type=float, default=6.0)
    ap.add_argument("--controls", action="store_true")
    ap.add_argument("--population", default="exp", choices=POPULATIONS)
    ap.add_argument("--psf", default="moffat", choices=sorted(PSFS),
                    help="the targets' PSF (templates are PSF-free: any set serves; the "
                         "noise is the Moffat runs' at --snr)")
    ap.add_argument("--select-snr", type=float, default=None,
                    help="cut targets at flux moment M_F >= this times sigma_F")
    ap.add_argument("--flux-copies", type=int, default=1)
    ap.add_argument("--flux-spread", type=float, default=1.0)
    ap.add_argument("--flux-seed", type=int, default=9,
                    help="seed of the templates' fluxes (validate_moments.py: seed + 2)")
    ap.add_argument("--template-blocks", type=int, default=1, metavar="K",
                    help="sum each ring pair over one of K blocks of the template set "
                         "(pair i: block i mod K); the jackknife groups are the blocks, so "
                         "its error holds the template sample's")
    ap.add_argument("--template-groups", type=int, default=0, metavar="K",
                    help="also sum each target without each of K blocks of templates: the "
                         "summary's m_err_templates, the error from the finite set")
    ap.add_argument("--compare", default=None, metavar="OTHER",
                    help="print m of OUT and of OTHER on their common chunks and the paired "
                         "difference OTHER - OUT, then stop")
    args = ap.parse_args(argv)
    if args.compare:
        print(json.dumps(paired_runs(args.out, args.compare), indent=1))
        return 0
    if not args.template_file:
        ap.error("--template-file is needed to measure")
    if args.first_chunk < 0:
        ap.error("--first-chunk must be 0 or more")
    if args.template_groups < 0 or args.template_groups == 1:
        ap.error("--template-groups must be 0 (none) or at least 2")
    if args.flux_copies > 1 and (args.template_blocks > 1 or args.template_groups):
        # the copies of one galaxy would fall in different blocks, which are then not
        # independent samples of the population
        ap.error("--flux-copies > 1 cannot be split into template blocks or groups")
    # the templates first, so that a bad file is named before the run's directory exists;
    # the file holds unit-flux templates (validate_moments.py --build-only); each copy
    # gets a flux drawn from the population, as in validate_moments.py
    points = np.array([[0.0, 0.0], [SHEAR, 0.0], [-SHEAR, 0.0]])
    try:
        templates = with_fluxes(TemplateSet.read(args.template_file), args.flux_copies,
                                np.random.default_rng(args.flux_seed), args.flux_spread)
        templates.check_compatible(templates.weight, points)
        method = MomentMethod(templates, sigma_cut=args.sigma_cut, min_templates=100,
                              template_blocks=args.template_blocks)
    except PqrshearError as exc:
        raise SystemExit(f"moments_campaign.py: {exc}") from None
    os.makedirs(args.out, exist_ok=True)
    meta = {k: v for k, v in vars(args).items() if k not in ("out", "chunks", "first_chunk")}
    meta_path = os.path.join(args.out, "run.json")
    if os.path.exists(meta_path):
        with open(meta_path) as fh:
            old = json.load(fh)
        # settings added since the run started take their defaults
        old = {k: old.get(k, ap.get_default(k)) for k in meta}
        if old != meta:
            raise SystemExit(f"{args.out} holds a run with other settings: {old}")
    else:
        with open(meta_path, "w") as fh:
            json.dump(meta, fh, indent=1)
    sigma_n = noise_sigma(args.snr)
    control = None
    selection = None
    if args.select_snr is not None:
        # the cut in flux-moment units: the mean, round galaxy's sigma_F on a unit WCS
        jac = Jacobian.centred((STAMP, STAMP))
        probe = measure_moments(Observation(render(profile(1.6, 1.0, 0.0, 0.0), jac),
                                            weight=np.full((STAMP, STAMP), sigma_n ** -2),
                                            jacobian=jac, psf=psf_observation(jac)),
                                method.weight)
        selection = FluxSelection(f_min=args.select_snr * np.sqrt(probe.cov_even[0, 0]))
        meta["f_min"] = selection.f_min
    for chunk in range(args.first_chunk, args.chunks):
        path = os.path.join(args.out, f"chunk_{chunk:04d}.npz")
        if os.path.exists(path):
            continue
        if args.controls and control is None:
            # the method's sampler is built on its first target; the control shares its
            # reference covariance
            jac = Jacobian.centred((STAMP, STAMP))
            method.measure(Observation(render(profile(1.6, 1.0, 0.0, 0.0), jac),
                                       weight=np.full((STAMP, STAMP), sigma_n ** -2),
                                       jacobian=jac, psf=psf_observation(jac)), points)
            chol = method._sampler._chol
            # one control sampler per block: each pair's controls sum its own block
            K = args.template_blocks
            control = [TemplateSampler(method.block_set(points, b), chol @ chol.T,
                                       args.sigma_cut, centroid_density=False)
                       for b in range(K)]
        save = measure_chunk(chunk, args, method, control, sigma_n, points, selection)
        tmp = path + ".tmp.npz"
        np.savez(tmp, **save)
        os.replace(tmp, path)
        print(f"chunk {chunk}: {save['cpu_s']:.0f} s", flush=True)
    summary = summarise(args.out, VARIANTS + SELECTION_VARIANTS)
    summary.update(meta)
    text = json.dumps(summary, indent=1)
    with open(os.path.join(args.out, "summary.json"), "w") as fh:
        fh.write(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
