"""The validation plan: every validation campaign, its configuration file and its overrides.

A run is a dict ``name`` (its directory under ``results/validation``), ``path`` (a file
of ``configs/paper``), ``set`` (the overrides) and, for a run whose prior is fitted to a
deep run, ``prior_from``.  The order is the plan's (cheap rows first within a family);
``scripts/validate.py`` runs it, ``scripts/validation_table.py`` reads its sizes.
Every committed campaign's configuration resolves to its stored hash from this plan
(``tests/test_config.py``), so a row's settings never change once it has run.

Plan (sizes from a 400-pair pilot per S/N: sigma_m sqrt(n_pairs) is about 1.8 at S/N 10,
0.2 at S/N 35 and 0.006 at S/N 1000 for noise-cancelled exp pairs with the fast sampler):

- ``fig1-*``: zero noise, true shear 0.01 ... 0.20 (Figure 1); each run gives the
  expansions about zero, about the truth and iterated.  ``fig1ctl-nsub1-*``: the same
  with the truth drawn at pixel centres, where the fitted model is exact.
  ``fig1pix-*``: the same with ``fit.pixel_integration: 2``, the pixel's box response
  built into the PSF (:mod:`pqrshear.gmix.pixel`), so that the model is exact without
  changing the truth.
- ``fig2-{exp,dev}-sNNNN``: matched S/N 10 ... 1000, shear 0.08, noise-cancelled ring
  pairs, the fast sampler (isample) at the defaults of the time (Figure 2).
- ``fig2pix-{exp,dev}-sNNNN``: the Figure 2 points from S/N 23 up, again with
  ``fit.pixel_integration: 2`` (same seeds: their first pairs are those of ``fig2-*``).
- ``fig2box-{exp,dev}-sNNNN``: all 24 points with ``fit.pixel_integration: box`` (the box
  from its cumulants, 1.2 to 1.3 times the paper's cost), sized for sigma_m <= 1e-3.
- ``noisecancel-exp-s0035-independent``: the S/N 35 exp point with independent noise, to
  compare with ``fig2-exp-s0035`` (same m within errors; pairs needed).
- ``modelbias-{exp,dev}-sNNNN``: true Sersic profiles drawn by GalSim, fitted with the
  mixtures; ``modelbiaspix-{exp,dev}-s1000``: the same S/N 1000 galaxies with the pixel's
  box in the PSF.
- ``sampler-{ensemble,isample}-{exp,dev}-sNNNN``: the paper's MCMC (compiled, same moves
  and settings as emcee) beside the fast sampler on the same galaxies.
- ``size-{T,area}-exp-s0023``: the same galaxies with the drawn T as the sheared trace
  (the default) or kept area under the shear, both with the paper's shape-only P, Q, R
  (paired: the T prior mismatch).
- ``area-{exp,dev}-sNNNN``: area-preserving shear (``sim.size_under_shear: area``) with
  the full prior (``prior.size: area``, :mod:`pqrshear.priors.full`) and the box,
  S/N 15, 23, 53 and 1000; ``areactl-shapeonly-{exp,dev}-s0023``: the same galaxies and
  samples with the shape-only P, Q, R (the negative control, paired).
- ``psf-{moffat25,moffat35,moffat45,kolmogorov}-exp-{g002,g008,s0050}``: GalSim exp
  galaxies and PSFs with wings (elliptical, drawn with the pixel, seen by the fit only as
  an image), zero noise at shear 0.02 and 0.08 and S/N 50, with the PSF fit of
  ``measure`` (3 co-elliptical Gaussians by LM, without the pixel, and the box);
  ``psfmodel-*-moffat35-exp-g002``: the same galaxies with each PSF model (the table
  ``measure``'s default comes from); ``psf-moffat25ng5-*``: Moffat 2.5 with 5 Gaussians;
  ``psf-gauss-*`` and ``psf-gaussround-*``: the elliptical and the round Gaussian PSF
  (the galaxy model's part and the leakage of the PSF's ellipticity).
- ``paired-{exp-s0023,dev-s0053}``: paired-shear simulations (``sim.paired_shear``),
  with the single-shear estimate of the same galaxies in the summary.
- ``psf-{gauss,gaussround}-gaussgal-g002``: Gaussian galaxies (the exact model) through
  the elliptical and the round Gaussian PSF, for the leakage of the PSF's ellipticity.
- ``bigstamp-moffat35-exp-s0200``: 48-pixel stamps with ``measure``'s PSF fit and the
  box (the regression row of the box's bounded series); ``bigstamp-ctl-*``: the same
  galaxies on the default stamps.
- ``epochs-n4-exp-s0015``: 4 exposures per galaxy (``sim.n_epochs``) at S/N 15 each,
  fitted jointly; ``epochs-n1-exp-s0030``: the same galaxies in one stamp at S/N 30.
- ``wcs-moffat35-exp-{g002,g008}``: ``psf-moffat35-exp-*`` with a local WCS of its own per
  pair (random rotation, and shear and scale of r.m.s. 0.05: ``sim.wcs_distortion``).
- ``mask-moffat35-exp-{g002,g008}``: ``wcs-moffat35-exp-*`` with 5 % of each stamp's
  pixels and one column masked (``sim.mask_fraction``); ``{wcs,mask}-gauss-gaussgal-g008``:
  the same two with the exact model (Gaussian galaxies and PSF).
- ``undersampled-moffat35-exp-{g002,g008}``: ``psf-moffat35-exp-*`` with the PSF and the
  galaxies a quarter of the size in T (PSF FWHM 1.7 px, undersampled);
  ``undersampled-moffat35ng5-*``: the same with 5 Gaussians in the PSF fit.
- ``bd-moffat35-{exp,dev}-{g002,g008}``: ``psf-moffat35-exp-*`` with bulge + disk galaxies
  (``sim.model: bd``, 30 % bulge) fitted with exp or dev: the model bias of real profiles;
  ``bd10-moffat35-exp-*``: a 10 % bulge; ``bd-moffat35-bdf-*``: fitted with the bulge +
  disk model, its bulge fraction fitted (``fit.model: bdf``); ``bd-moffat35-{exp,bdf}-s0050``:
  the same galaxies at S/N 50 (the paper's size convention); ``exp-moffat35-bdf-*``: the
  exp galaxies of ``psf-moffat35-exp-*`` fitted with bdf; ``bdreal-moffat35-{exp,bdf}-g002``:
  the bulge + disk galaxies under area-preserving shear with a local WCS per pair;
  ``deep-bdreal-moffat35-{exp,bdf}``: a deep field of them (unsheared, zero noise, other
  draws), whose catalogs give a fitted prior (``prior.yaml``,
  :func:`~pqrshear.validation.runs.deep_prior`, as ``pqrshear fit-prior``);
  ``bd{true,deep}-moffat35-{exp,bdf}-s0050``: galaxies of the
  same population at S/N 50 and shear 0.08 (other draws) with the sim's true prior or
  the deep one (the same galaxies and noise in both; run the deep rows first);
  ``bddeep-moffat35-{exp,bdf}-g002``: the zero-noise galaxies of ``bdreal-*`` with the
  deep prior; ``-neg``: each of these, and ``bdreal-*``, under the opposite shear (the
  same galaxies and noise), which tells m from c1
  (:func:`pqrshear.campaign.opposite_shears`); ``*-bd30-*``: the same with the bulge
  fraction fixed at the truth (``fit.model: bd:0.3``), deep prior only.
- ``psf-{moffat25,moffat35,moffat45,kolmogorov}ng2-exp-{g002,g008}``: ``psf-*-exp-*``
  with 2 Gaussians in the PSF fit (the same draws); ``realpsf-{moffat25,moffat35,
  kolmogorov}-ng{2,3}-exp-g002[-neg]``: 2 against 3 Gaussians on GalSim exp galaxies
  under area-preserving shear with a WCS per pair, under +g and -g.
- ``epochs-galsim-moffat35-n4-exp-s0050``: the same with GalSim, area-preserving shear and
  an elliptical Moffat 3.5 PSF per exposure drawn with its pixel (measure's PSF fit), 4
  exposures at S/N 50; ``epochs-galsim-moffat35-n1-exp-s0100``: one stamp at S/N 100.
- ``diag-ensemble-dev-s0053``: the compiled MCMC on the first 2000 pairs of
  ``fig2-dev-s0053``, to test whether the fast sampler causes the dev offset there;
  ``diag-n4000-dev-s{0023,0035,0053}``: the first 8000, 10,000 or 9750 pairs of
  ``fig2-dev-s0023``, ``-s0035`` and ``-s0053`` with 4000 importance samples per galaxy.
- ``target-posterior-{dev,exp}-s0010``: the first pairs of ``fig2box-{dev,exp}-s0010`` with
  the importance proposals aimed at the posterior with the shape prior
  (``fit.isample.target: posterior``); ``target-posterior-{dev,exp}-s0015``: the same
  for the first pairs of ``fig2box-{dev,exp}-s0015`` (their proposal at the boundary),
  and ``target-posterior-exp-s0015-seed1901`` the exp one on galaxies of another seed;
  ``target-posterior-realpsf-moffat35-exp-g002``:
  ``merge-tol-realpsf-moffat35-exp-g002`` with that target (GalSim, zero noise);
  ``target-{likelihood,posterior}-realpsf-moffat35-exp-s0015-g008``: the same set-up at
  S/N 15 and shear 0.08 with each target, on the same galaxies and noise.
- ``nsamples-exp-s0015-nNNNN-{plain,jackknife}``: the ratio bias against importance
  samples per galaxy on images, with and without the per-galaxy correction (same
  galaxies in every run).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from .runs import deep_prior, prior_overrides
from .settings import (
    AREA,
    AREA_PAIRS,
    BOUNDARY_PAIRS,
    BOX_ORDER,
    BOX_PAIRS,
    EPOCH_FIT,
    EPOCH_PAIRS,
    FAST,
    FIG1PIX_PAIRS,
    FIG2_PAIRS,
    LIKELIHOOD_TARGET,
    MERGE_PAIRS_S10,
    MOMENTS_PAIRS,
    PAIR_WCS,
    PIXEL_PAIRS,
    PIXEL_S2N,
    PSF_FIT,
    PSF_MODELS,
    PSFS,
    REPLICATE_PAIRS_S15,
    REPLICATE_SEED_S15,
    S2N,
    SAMPLER_KEYS_ADDED,
    TARGET_PAIRS_REAL15,
    TARGET_PAIRS_S10,
    TARGET_PAIRS_S15,
    TARGET_PAIRS_S15_RESEED,
)

__all__ = ["PlanFiles", "plan_runs"]

@dataclass(frozen=True)
class PlanFiles:
    """Where the plan's configuration files (``paper``: ``configs/paper``) and its runs
    (``out``: ``results/validation``; the deep runs' fitted priors are read there) are."""

    paper: str
    out: str

    def fig1(self, g: str) -> str:
        """The Figure 1 configuration of true shear ``0.g``."""
        return os.path.join(self.paper, "fig1", f"exp-g{g}.yaml")

    def fig2(self, model: str, s2n: int) -> str:
        """The Figure 2 configuration of ``model`` at S/N ``s2n``."""
        return os.path.join(self.paper, "fig2", f"{model}-s2n{s2n:04d}.yaml")


def plan_runs(paper: str, out: str) -> list[dict]:
    """Every validation run, in the plan's order.

    Parameters
    ----------
    paper : str
        The directory of the paper's configurations (``configs/paper``).
    out : str
        The directory of the runs (``results/validation``): the deep runs' fitted priors
        (``prior.yaml``) there set the runs that use them.

    Returns
    -------
    list of dict
        ``name``, ``path``, ``set`` (and ``prior_from``) of every run.

    Raises
    ------
    RunError
        A deep run's prior was fitted to fewer pairs than the run has now.
    """
    files = PlanFiles(paper, out)
    runs = []
    for family in _BEFORE_SAMPLER_KEYS:
        runs += family(files)
    # the runs above were committed before the sampler's later keys: they keep the old
    # values, and with them their hashes; those not yet run take today's defaults
    for r in runs:
        for key, (old, unrun) in SAMPLER_KEYS_ADDED.items():
            if r["name"] not in unrun:
                r["set"].setdefault(key, old)
    for family in _AFTER_SAMPLER_KEYS:
        runs += family(files)
    return runs



def _figure1_runs(files: PlanFiles) -> list[dict]:
    """Figure 1 (zero noise): the paper's fit, the truth at pixel centres, and the
    pixel's box in the PSF."""
    runs = []
    fig1 = os.path.join(files.paper, "fig1")
    for name in sorted(os.listdir(fig1)):
        if name.endswith(".yaml"):
            runs.append(dict(name=f"fig1-{name[:-5]}", path=os.path.join(fig1, name),
                             set={"fit.sampler": "isample", "sim.n_pairs": 500,
                                  "run.pairs_per_task": 100}))
    for g in ("001", "004", "010", "020"):
        # the control: truth rendered at pixel centres (nsub = 1), so that the fitted
        # model (PSF fit absorbing the pixel) is exact; isolates the pixel approximation
        runs.append(dict(name=f"fig1ctl-nsub1-exp-g{g}",
                         path=os.path.join(fig1, f"exp-g{g}.yaml"),
                         set={"fit.sampler": "isample", "sim.n_pairs": 500, "sim.nsub": 1,
                              "run.pairs_per_task": 100}))
    for name in sorted(os.listdir(fig1)):
        # Figure 1 again with the pixel's box response in the PSF: no pixel approximation
        if name.endswith(".yaml"):
            runs.append(dict(name=f"fig1pix-{name[:-5]}", path=os.path.join(fig1, name),
                             set={"fit.sampler": "isample", "fit.pixel_integration": 2,
                                  "sim.n_pairs": FIG1PIX_PAIRS.get(name[5:8], 2000),
                                  "run.pairs_per_task": 100}))
    return runs


def _figure2_runs(files: PlanFiles) -> list[dict]:
    """Figure 2: the paper's fit, the box from its cumulants, the box in the PSF,
    and one point with independent noise."""
    runs = []
    for model in ("exp", "dev"):
        for s2n in S2N:
            n = FIG2_PAIRS.get(s2n, 2000)
            runs.append(dict(name=f"fig2-{model}-s{s2n:04d}", path=files.fig2(model, s2n),
                             set={**FAST, "sim.n_pairs": n, "run.pairs_per_task": 250}))
    for model, s2n in BOX_ORDER:
        # Figure 2 with the box from its cumulants, sized for sigma_m <= 1e-3 from the
        # sigma_m sqrt(pairs) of fig2pix-* (or fig2-* below S/N 23)
        runs.append(dict(name=f"fig2box-{model}-s{s2n:04d}", path=files.fig2(model, s2n),
                         set={**FAST, "fit.pixel_integration": "box",
                              "sim.n_pairs": BOX_PAIRS[(model, s2n)],
                              "run.pairs_per_task": 250}))
    for model in ("exp", "dev"):
        for s2n in PIXEL_S2N:
            runs.append(dict(name=f"fig2pix-{model}-s{s2n:04d}", path=files.fig2(model, s2n),
                             set={**FAST, "fit.pixel_integration": 2,
                                  "sim.n_pairs": PIXEL_PAIRS.get(
                                      (model, s2n), FIG2_PAIRS.get(s2n, 2000)),
                                  "run.pairs_per_task": 250}))
    runs.append(dict(name="noisecancel-exp-s0035-independent", path=files.fig2("exp", 35),
                     set={**FAST, "sim.noise_cancel": False, "sim.n_pairs": 10000,
                          "run.pairs_per_task": 250}))
    return runs


def _model_and_sampler_runs(files: PlanFiles) -> list[dict]:
    """True Sersic profiles drawn by GalSim, and the compiled MCMC beside
    the fast sampler."""
    runs = []
    for model in ("exp", "dev"):
        for s2n, n in ((35, 10000), (1000, 2000)):
            runs.append(dict(name=f"modelbias-{model}-s{s2n:04d}", path=files.fig2(model, s2n),
                             set={**FAST, "sim.backend": "galsim", "sim.n_pairs": n,
                                  "run.pairs_per_task": 250}))
    for model in ("exp", "dev"):
        # the same galaxies as modelbias-*-s1000, with the pixel's box in the PSF
        runs.append(dict(name=f"modelbiaspix-{model}-s1000", path=files.fig2(model, 1000),
                         set={**FAST, "sim.backend": "galsim", "fit.pixel_integration": 2,
                              "sim.n_pairs": 2000, "run.pairs_per_task": 250}))
    for model in ("exp", "dev"):
        for s2n in (10, 35, 1000):
            for sampler in ("isample", "ensemble"):
                runs.append(dict(name=f"sampler-{sampler}-{model}-s{s2n:04d}",
                                 path=files.fig2(model, s2n),
                                 set={**FAST, "fit.sampler": sampler, "sim.n_pairs": 300,
                                      "run.pairs_per_task": 50}))
    return runs


def _size_runs(files: PlanFiles) -> list[dict]:
    """The size under an area-preserving shear: shape-only and full priors."""
    runs = []
    # the size prior under an area-preserving shear: the same galaxies, sized two ways,
    # both with the paper's shape-only P, Q, R (prior.size: T)
    for size in ("T", "area"):
        runs.append(dict(name=f"size-{size}-exp-s0023", path=files.fig2("exp", 23),
                         set={**FAST, "sim.size_under_shear": size, "sim.n_pairs": 4000,
                              "prior.size": "T",
                              "run.pairs_per_task": 250}))
    # area-preserving shear with the full prior (prior.size: sim = area), sized for
    # sigma_m <= 3e-3 (1.5e-3 at S/N 1000) from the sigma_m sqrt(pairs) of fig2-*
    for (model, s2n), n in AREA_PAIRS.items():
        runs.append(dict(name=f"area-{model}-s{s2n:04d}", path=files.fig2(model, s2n),
                         set={**FAST, **AREA, "sim.n_pairs": n, "run.pairs_per_task": 250}))
    for model in ("exp", "dev"):
        # the negative control: the same galaxies, noise and samples as area-*-s0023 with
        # the shape-only P, Q, R
        runs.append(dict(name=f"areactl-shapeonly-{model}-s0023", path=files.fig2(model, 23),
                         set={**FAST, **AREA, "prior.size": "T",
                              "sim.n_pairs": AREA_PAIRS[(model, 23)],
                              "run.pairs_per_task": 250}))
    return runs


def _psf_runs(files: PlanFiles) -> list[dict]:
    """GalSim PSFs with wings, with 3 and 2 Gaussians in the PSF fit, and under
    nature's conditions."""
    runs = []
    # real PSFs (GalSim, drawn with the pixel, elliptical): zero-noise ring tests and one
    # S/N 50 row per PSF, with the default PSF fit of measure (3 co-elliptical Gaussians
    # by LM, fitted without the pixel, and the box)
    for tag, psf in PSFS.items():
        for g, n in ((0.02, 450), (0.08, 100)):
            runs.append(dict(name=f"psf-{tag}-exp-g{round(g * 100):03d}",
                             path=files.fig1("002"),
                             set={**FAST, **psf, **PSF_FIT, "sim.shear": [g, 0.0],
                                  "sim.n_pairs": n, "run.pairs_per_task": 50}))
        runs.append(dict(name=f"psf-{tag}-exp-s0050", path=files.fig2("exp", 53),
                         set={**FAST, **psf, **PSF_FIT, "sim.s2n": 50.0, "sim.n_pairs": 2200,
                              "run.pairs_per_task": 250}))
    # 2 Gaussians in the PSF fit, a third fewer convolved Gaussians than 3: the same draws
    # as psf-*-exp-*, to choose measure's default by the bias on each PSF
    for tag in ("moffat25", "moffat35", "moffat45", "kolmogorov"):
        for g, n in ((0.02, 450), (0.08, 100)):
            runs.append(dict(name=f"psf-{tag}ng2-exp-g{round(g * 100):03d}",
                             path=files.fig1("002"),
                             set={**FAST, **PSFS[tag], **PSF_FIT, "fit.psf_ngauss": 2,
                                  "sim.shear": [g, 0.0], "sim.n_pairs": n,
                                  "run.pairs_per_task": 50}))
    # the same choice under nature's conditions: area-preserving shear and a WCS per pair,
    # 2 and 3 Gaussians on the same galaxies, each under +g and -g (m told from c)
    for tag in ("moffat25", "moffat35", "kolmogorov"):
        for ngauss in (2, 3):
            for g, suffix in ((0.02, ""), (-0.02, "-neg")):
                runs.append(dict(name=f"realpsf-{tag}-ng{ngauss}-exp-g002{suffix}",
                                 path=files.fig1("002"),
                                 set={**FAST, **PSFS[tag], **PSF_FIT, **AREA, **PAIR_WCS,
                                      "fit.psf_ngauss": ngauss, "sim.shear": [g, 0.0],
                                      "sim.n_pairs": 450, "run.pairs_per_task": 50}))
    return runs


def _pixel_grid_runs(files: PlanFiles) -> list[dict]:
    """A WCS per pair, masks, the exact model through both, an undersampled
    PSF."""
    runs = []
    # a local WCS per pair (rotated, sheared and scaled by sim.wcs_distortion), the same
    # galaxies and PSF (in sky coordinates) as psf-moffat35-exp-*: the pixel grid alone
    for g, n in ((0.02, 900), (0.08, 400)):
        runs.append(dict(name=f"wcs-moffat35-exp-g{round(g * 100):03d}",
                         path=files.fig1("002"),
                         set={**FAST, **PSFS["moffat35"], **PSF_FIT, **PAIR_WCS,
                              "sim.shear": [g, 0.0], "sim.n_pairs": n,
                              "run.pairs_per_task": 50}))
    # the same with masks (5 % of the pixels and a bad column per pair, garbage in them):
    # the same galaxies, grids and PSFs as wcs-moffat35-exp-*
    for g, n in ((0.02, 900), (0.08, 400)):
        runs.append(dict(name=f"mask-moffat35-exp-g{round(g * 100):03d}",
                         path=files.fig1("002"),
                         set={**FAST, **PSFS["moffat35"], **PSF_FIT, **PAIR_WCS,
                              "sim.mask_fraction": 0.05, "sim.shear": [g, 0.0],
                              "sim.n_pairs": n, "run.pairs_per_task": 50}))
    # both with the exact model (GalSim Gaussian galaxies, an elliptical Gaussian PSF): what
    # the masks change in the exp rows is the exp model's bias, weighted by other pixels
    for tag, extra in (("wcs", {}), ("mask", {"sim.mask_fraction": 0.05})):
        runs.append(dict(name=f"{tag}-gauss-gaussgal-g008", path=files.fig1("002"),
                         set={**FAST, **PSFS["gauss"], **PSF_FIT, **PAIR_WCS, **extra,
                              "sim.model": "gauss", "sim.shear": [0.08, 0.0],
                              "sim.n_pairs": 400, "run.pairs_per_task": 50}))
    # an undersampled PSF (FWHM 1.7 px, below Nyquist): psf-moffat35-exp-* with every size
    # a quarter (the pixel twice as large against the galaxies and the PSF)
    for tag, ngauss in (("", 3), ("ng5", 5)):
        for g, n in ((0.02, 450), (0.08, 100)):
            runs.append(dict(name=f"undersampled-moffat35{tag}-exp-g{round(g * 100):03d}",
                             path=files.fig1("002"),
                             set={**FAST, **PSFS["moffat35"], **PSF_FIT,
                                  "fit.psf_ngauss": ngauss, "sim.psf_T": 1.0,
                                  "sim.T_mean": 1.0, "sim.shear": [g, 0.0],
                                  "sim.n_pairs": n, "run.pairs_per_task": 50}))
    return runs


def _deep_prior_runs(files: PlanFiles) -> list[dict]:
    """Bulge + disk galaxies under nature's conditions, and the priors fitted to a
    deep field of them."""
    runs = []
    # galaxies as nature makes them, which no fitted model is: a bulge (30 % of the flux,
    # half the radius) and a disk, fitted with exp; the same draws as psf-moffat35-exp-*
    # the same bulge + disk galaxies as nature gives them: area-preserving shear and a
    # local WCS per pair, exp against bdf on the same galaxies
    # (-neg: under the opposite shear, the same galaxies, which tells m from c1)
    for fit_model in ("exp", "bdf"):
        for g, suffix in ((0.02, ""), (-0.02, "-neg")):
            runs.append(dict(name=f"bdreal-moffat35-{fit_model}-g002{suffix}",
                             path=files.fig1("002"),
                             set={**FAST, **PSFS["moffat35"], **PSF_FIT, **AREA, **PAIR_WCS,
                                  "sim.model": "bd", "sim.bulge_fraction": 0.3,
                                  "fit.model": fit_model, "sim.shear": [g, 0.0],
                                  "sim.n_pairs": 450, "run.pairs_per_task": 50}))
    # the priors as a survey gets them: `pqrshear fit-prior` on the maximum-likelihood
    # fits of a deep field (bdreal's population unsheared, at zero noise, other draws,
    # fitted with the same model), then that population at S/N 50 with that prior
    # (bddeep-*) and, on the same galaxies and noise, with the sim's true one (bdtrue-*)
    # bd30: the bulge + disk model with its fraction fixed at the truth (0.3), the control
    # for bdf's fraction held at a noisy LM value (deep prior only)
    for tag, fit_model in (("exp", "exp"), ("bdf", "bdf"), ("bd30", "bd:0.3")):
        real = {**FAST, **PSFS["moffat35"], **PSF_FIT, **AREA, **PAIR_WCS, "sim.model": "bd",
                "sim.bulge_fraction": 0.3, "fit.model": fit_model}
        deep = f"deep-bdreal-moffat35-{tag}"
        runs.append(dict(name=deep, path=files.fig1("002"),
                         set={**real, "seed": 3001, "sim.shear": [0.0, 0.0],
                              "sim.n_pairs": 2000, "run.pairs_per_task": 100}))
        # each also under the opposite shear (-neg: the same galaxies and noise), which
        # tells m from c1: m from the difference of the two shears, c from their mean
        for prior in ("true", "deep") if tag != "bd30" else ("deep",):
            fitted = (deep_prior(os.path.join(files.out, deep), fit_missing=False)
                      if prior == "deep" else {})
            for sign, suffix in ((1.0, ""), (-1.0, "-neg")):
                runs.append(dict(name=f"bd{prior}-moffat35-{tag}-s0050{suffix}",
                                 path=files.fig2("exp", 53),
                                 prior_from=deep if prior == "deep" else None,
                                 set={**real, "sim.s2n": 50.0, "sim.n_pairs": 2000,
                                      "run.pairs_per_task": 100,
                                      **({"sim.shear": [-0.08, 0.0]} if sign < 0 else {}),
                                      **prior_overrides(fitted)}))
        # the deep prior on the zero-noise galaxies of bdreal-moffat35-*-g002 (same draws)
        fitted = deep_prior(os.path.join(files.out, deep), fit_missing=False)
        for g, suffix in ((0.02, ""), (-0.02, "-neg")):
            runs.append(dict(name=f"bddeep-moffat35-{tag}-g002{suffix}",
                             path=files.fig1("002"), prior_from=deep,
                             set={**real, "sim.shear": [g, 0.0], "sim.n_pairs": 450,
                                  "run.pairs_per_task": 50,
                                  **prior_overrides(fitted)}))
    return runs


def _bulge_disk_runs(files: PlanFiles) -> list[dict]:
    """Bulge + disk galaxies fitted with exp, dev and bdf; bdf on exponentials."""
    runs = []
    # bdf on pure exponentials: is the bulge + disk model safe where exp is right?
    for g, n in ((0.02, 450), (0.08, 100)):
        runs.append(dict(name=f"exp-moffat35-bdf-g{round(g * 100):03d}",
                         path=files.fig1("002"),
                         set={**FAST, **PSFS["moffat35"], **PSF_FIT, "fit.model": "bdf",
                              "sim.shear": [g, 0.0], "sim.n_pairs": n,
                              "run.pairs_per_task": 50}))
    # with noise (S/N 50), in the paper's size convention: the sim's T prior describes the
    # true bulge + disk T, not the T an exp or bdf fit finds, and with the size in P, Q, R
    # (area-preserving shear) that mismatch would be measured too
    for fit_model in ("exp", "bdf"):
        runs.append(dict(name=f"bd-moffat35-{fit_model}-s0050", path=files.fig2("exp", 53),
                         set={**FAST, **PSFS["moffat35"], **PSF_FIT, "sim.model": "bd",
                              "sim.bulge_fraction": 0.3, "fit.model": fit_model,
                              "sim.s2n": 50.0, "sim.n_pairs": 2000, "run.pairs_per_task": 100}))
    for tag, fraction, fit_model in (("bd", 0.3, "exp"), ("bd", 0.3, "dev"),
                                     ("bd10", 0.1, "exp"), ("bd", 0.3, "bdf")):
        for g, n in ((0.02, 450), (0.08, 100)):
            runs.append(dict(name=f"{tag}-moffat35-{fit_model}-g{round(g * 100):03d}",
                             path=files.fig1("002"),
                             set={**FAST, **PSFS["moffat35"], **PSF_FIT, "sim.model": "bd",
                                  "sim.bulge_fraction": fraction, "fit.model": fit_model,
                                  "sim.shear": [g, 0.0], "sim.n_pairs": n,
                                  "run.pairs_per_task": 50}))
    return runs


def _psf_model_runs(files: PlanFiles) -> list[dict]:
    """Moffat 2.5 with 5 Gaussians, big stamps, round PSFs, Gaussian galaxies and
    the PSF models measure chooses from."""
    runs = []
    # the heaviest wings with 5 Gaussians: is what Moffat 2.5 leaves the PSF model's?
    for g, n in ((0.02, 450), (0.08, 100)):
        runs.append(dict(name=f"psf-moffat25ng5-exp-g{round(g * 100):03d}",
                         path=files.fig1("002"),
                         set={**FAST, **PSFS["moffat25"], **PSF_FIT, "fit.psf_ngauss": 5,
                              "sim.shear": [g, 0.0], "sim.n_pairs": n,
                              "run.pairs_per_task": 50}))
    # MEDS-sized stamps (48 px) with measure's PSF fit and the box: the box's series once
    # grew without bound far from each Gaussian (m = +0.36 here before the fix)
    runs.append(dict(name="bigstamp-moffat35-exp-s0200", path=files.fig2("exp", 187),
                     set={**FAST, **PSFS["moffat35"], **PSF_FIT, "sim.s2n": 200.0,
                          "sim.psf_T": 2.0, "sim.T_mean": 2.0, "sim.stamp_size": 48,
                          "sim.n_pairs": 1000, "run.pairs_per_task": 100}))
    # its control: the same galaxies on the default stamps (25 px), for a paired comparison
    runs.append(dict(name="bigstamp-ctl-moffat35-exp-s0200", path=files.fig2("exp", 187),
                     set={**FAST, **PSFS["moffat35"], **PSF_FIT, "sim.s2n": 200.0,
                          "sim.psf_T": 2.0, "sim.T_mean": 2.0,
                          "sim.n_pairs": 1000, "run.pairs_per_task": 100}))
    # the round Gaussian PSF: is the c2 of every elliptical PSF the PSF's ellipticity?
    for g, n in ((0.02, 450), (0.08, 100)):
        runs.append(dict(name=f"psf-gaussround-exp-g{round(g * 100):03d}",
                         path=files.fig1("002"),
                         set={**FAST, **PSFS["gauss"], **PSF_FIT, "sim.psf_shape": [0.0, 0.0],
                              "sim.shear": [g, 0.0], "sim.n_pairs": n,
                              "run.pairs_per_task": 50}))
    # the leakage of the PSF's ellipticity with an exact galaxy model (GalSim Gaussians
    # fitted with one Gaussian): is it the exp mixture's?
    for tag in ("gauss", "gaussround"):
        psf = {**PSFS["gauss"], **({"sim.psf_shape": [0.0, 0.0]} if tag == "gaussround"
                                   else {})}
        runs.append(dict(name=f"psf-{tag}-gaussgal-g002", path=files.fig1("002"),
                         set={**FAST, **psf, **PSF_FIT, "sim.model": "gauss",
                              "sim.shear": [0.02, 0.0], "sim.n_pairs": 450,
                              "run.pairs_per_task": 50}))
    # the PSF models measure chooses from: Moffat 3.5 at zero noise, shear 0.02, the same
    # galaxies for each
    for method, ngauss, pix in PSF_MODELS:
        runs.append(dict(name=f"psfmodel-{method}{ngauss}-pix{pix}-moffat35-exp-g002",
                         path=files.fig1("002"),
                         set={**FAST, **PSFS["moffat35"], "fit.psf_fit": method,
                              "fit.psf_ngauss": ngauss, "fit.pixel_integration": pix,
                              "sim.shear": [0.02, 0.0], "sim.n_pairs": 300,
                              "run.pairs_per_task": 50}))
    return runs


def _paired_and_epoch_runs(files: PlanFiles) -> list[dict]:
    """Paired shears, multi-epoch, and the diagnostics of the fast
    sampler."""
    runs = []
    # paired-shear simulations: each pair rendered under +shear and -shear (same galaxies
    # and noise); the summary also gives the +shear half alone (single_shear)
    for model, s2n in (("exp", 23), ("dev", 53)):
        runs.append(dict(name=f"paired-{model}-s{s2n:04d}", path=files.fig2(model, s2n),
                         set={**FAST, "sim.paired_shear": True, "fit.pixel_integration": "box",
                              "sim.n_pairs": 2000, "run.pairs_per_task": 250}))
    # the same with independent noise in the two members of a ring pair
    runs.append(dict(name="paired-indep-exp-s0023", path=files.fig2("exp", 23),
                     set={**FAST, "sim.paired_shear": True, "fit.pixel_integration": "box",
                          "sim.noise_cancel": False, "sim.n_pairs": 2000,
                          "run.pairs_per_task": 250}))
    # multi-epoch: 4 exposures per galaxy at S/N 15 each (rotated pixel grids, their own
    # PSFs and noise), against one stamp of the same galaxies at S/N 30 = 15 sqrt(4)
    runs.append(dict(name="epochs-n4-exp-s0015", path=files.fig2("exp", 15),
                     set={**FAST, **EPOCH_FIT, "sim.n_epochs": 4,
                          "sim.n_pairs": EPOCH_PAIRS, "run.pairs_per_task": 100}))
    runs.append(dict(name="epochs-n1-exp-s0030", path=files.fig2("exp", 15),
                     set={**FAST, **EPOCH_FIT, "sim.s2n": 30.0,
                          "sim.n_pairs": EPOCH_PAIRS, "run.pairs_per_task": 100}))
    # multi-epoch as surveys take it: GalSim exp galaxies under area-preserving shear,
    # each exposure with its own elliptical Moffat 3.5 PSF drawn with its pixel and its
    # own rotated pixel grid, measure's PSF fit (3 Gaussians by LM) and the box; against
    # one stamp of the same galaxies at the same total S/N
    runs.append(dict(name="epochs-galsim-moffat35-n4-exp-s0050", path=files.fig2("exp", 53),
                     set={**FAST, **PSFS["moffat35"], **PSF_FIT, **AREA, "sim.n_epochs": 4,
                          "sim.s2n": 50.0, "sim.n_pairs": 5000, "run.pairs_per_task": 50}))
    runs.append(dict(name="epochs-galsim-moffat35-n1-exp-s0100", path=files.fig2("exp", 53),
                     set={**FAST, **PSFS["moffat35"], **PSF_FIT, **AREA, "sim.s2n": 100.0,
                          "sim.n_pairs": 5000, "run.pairs_per_task": 50}))
    # the dev bias between S/N 23 and 123: the compiled MCMC on the first 2000 pairs of
    # the S/N 53 point (same galaxies: compare with compare_campaigns)
    runs.append(dict(name="diag-ensemble-dev-s0053", path=files.fig2("dev", 53),
                     set={**FAST, "fit.sampler": "ensemble", "sim.n_pairs": 2000,
                          "run.pairs_per_task": 250}))
    # the same with 4 times the importance samples
    for s2n, n in ((23, 8000), (35, 10000), (53, 9750)):
        runs.append(dict(name=f"diag-n4000-dev-s{s2n:04d}", path=files.fig2("dev", s2n),
                         set={**FAST, "fit.isample.n_samples": 4000, "sim.n_pairs": n,
                              "run.pairs_per_task": 250}))
    for n_samples in (100, 300, 1000):
        for corr in ("plain", "jackknife"):
            runs.append(dict(name=f"nsamples-exp-s0015-n{n_samples:04d}-{corr}",
                             path=files.fig2("exp", 15),
                             set={**FAST, "fit.isample.n_samples": n_samples,
                                  "estimate.correction": None if corr == "plain" else corr,
                                  "sim.n_pairs": 8000, "run.pairs_per_task": 250}))
    return runs


def _boundary_and_merge_runs(files: PlanFiles) -> list[dict]:
    """The proposal at the LM boundary and the merged model, paired
    (today's sampler keys)."""
    runs = []
    # the proposal at the LM boundary, paired (the same galaxies and noise)
    for tag, width in (("lmcov", None), ("iso", 0.3)):
        runs.append(dict(name=f"boundary-{tag}-dev-s0010", path=files.fig2("dev", 10),
                         set={**FAST, **LIKELIHOOD_TARGET, "fit.pixel_integration": "box",
                              "fit.isample.boundary_width": width, "fit.merge_tol": None,
                              "sim.n_pairs": BOUNDARY_PAIRS, "run.pairs_per_task": 250}))
    # the sampler's model with its narrowest Gaussians merged (fit.merge_tol), paired
    # against the model's own table: the same galaxies, noise and sampler draws
    for tag, tol in (("exact", None), ("tol", 1e-4)):
        merge = {**FAST, **LIKELIHOOD_TARGET, "fit.pixel_integration": "box",
                 "fit.merge_tol": tol}
        for model in ("exp", "dev"):
            runs.append(dict(name=f"merge-{tag}-{model}-g002", path=files.fig1("002"),
                             set={**merge, "sim.model": model, "sim.n_pairs": 450,
                                  "run.pairs_per_task": 50}))
        runs.append(dict(name=f"merge-{tag}-moffat35-exp-g002", path=files.fig1("002"),
                         set={**merge, **PSFS["moffat35"], **PSF_FIT, "sim.n_pairs": 450,
                              "run.pairs_per_task": 50}))
        # under nature's conditions: area-preserving shear and a WCS per pair
        runs.append(dict(name=f"merge-{tag}-realpsf-moffat35-exp-g002",
                         path=files.fig1("002"),
                         set={**merge, **PSFS["moffat35"], **PSF_FIT, **AREA, **PAIR_WCS,
                              "sim.n_pairs": 450, "run.pairs_per_task": 50}))
        runs.append(dict(name=f"merge-{tag}-dev-s0010", path=files.fig2("dev", 10),
                         set={**merge, "sim.n_pairs": MERGE_PAIRS_S10,
                              "run.pairs_per_task": 250}))
    return runs


def _target_runs(files: PlanFiles) -> list[dict]:
    """The proposals aimed at the posterior, the S/N 15 replications on a fresh
    seed, and both targets on GalSim galaxies."""
    runs = []
    # dev at S/N 10 (fig2box-dev-s0010, low by 1e-2) with the importance proposals aimed at
    # the posterior with the shape prior (fit.isample.target): the same galaxies and noise;
    # and exp at S/N 10, the control (fig2box-exp-s0010's galaxies and its proposal at the
    # boundary; the samples shuffled, as the posterior target's jackknife needs)
    def posterior_box(width, n_pairs):  # fig2box's settings, the posterior target
        return {**FAST, "fit.pixel_integration": "box", "fit.merge_tol": None,
                "fit.isample.shuffle": True, "fit.isample.boundary_width": width,
                "fit.isample.target": "posterior", "sim.n_pairs": n_pairs,
                "run.pairs_per_task": 250}

    for model, width in (("dev", 0.3), ("exp", None)):
        runs.append(dict(name=f"target-posterior-{model}-s0010", path=files.fig2(model, 10),
                         set=posterior_box(width, TARGET_PAIRS_S10)))
    # and at S/N 15 (fig2box-{exp,dev}-s0015, both high with the samples in the order
    # drawn: README): fig2box's settings with the posterior target and the
    # samples shuffled (which that target needs), on the same galaxies and noise
    for model in ("exp", "dev"):
        runs.append(dict(name=f"target-posterior-{model}-s0015", path=files.fig2(model, 15),
                         set=posterior_box(None, TARGET_PAIRS_S15[model])))
    # and exp at S/N 15 with those settings on other galaxies and noise (another seed):
    # whether the point is high on these pairs only
    runs.append(dict(name="target-posterior-exp-s0015-seed1901", path=files.fig2("exp", 15),
                     set={**posterior_box(None, TARGET_PAIRS_S15_RESEED), "seed": 1901}))
    # issue 34: independent replications at S/N 15 with today's settings on a fresh seed,
    # each planned for sigma_m = 7e-4
    for model in ("dev", "exp"):
        runs.append(dict(name=f"replicate-{model}-s0015-seed{REPLICATE_SEED_S15}",
                         path=files.fig2(model, 15),
                         set={**posterior_box(None, REPLICATE_PAIRS_S15[model]),
                              "seed": REPLICATE_SEED_S15}))
    # and on GalSim galaxies under nature's conditions (zero noise): merge-tol-realpsf-*
    # with the proposals aimed at the posterior
    runs.append(dict(name="target-posterior-realpsf-moffat35-exp-g002",
                     path=files.fig1("002"),
                     set={**FAST, "fit.pixel_integration": "box", "fit.merge_tol": 1e-4,
                          **PSFS["moffat35"], **PSF_FIT, **AREA, **PAIR_WCS,
                          "fit.isample.target": "posterior", "sim.n_pairs": 450,
                          "run.pairs_per_task": 50}))
    # and at low S/N on those GalSim galaxies, both targets on the same galaxies and noise
    # (shear 0.08 for a smaller sigma_m than at 0.02)
    for g in ("008",):
        for target in ("likelihood", "posterior"):
            runs.append(dict(name=f"target-{target}-realpsf-moffat35-exp-s0015-g{g}",
                             path=files.fig1(g),
                             set={**FAST, "fit.pixel_integration": "box",
                                  "fit.merge_tol": 1e-4, **PSFS["moffat35"], **PSF_FIT,
                                  **AREA, **PAIR_WCS, "fit.isample.target": target,
                                  "sim.s2n": 15.0, "sim.n_pairs": TARGET_PAIRS_REAL15,
                                  "run.pairs_per_task": 250}))
    return runs


def _moments_runs(files: PlanFiles) -> list[dict]:
    """The Fourier-moment method through the campaign path (``pqrshear run``): GalSim exp
    and dev galaxies, a Moffat 3.5 PSF with its pixel, a WCS per pair, area-preserving
    paired shear (+-0.02), templates drawn from the population (``auto``: 10,000 galaxies
    x 4 turns, each target summed over one of 4 blocks)."""
    runs = []
    for model in ("exp", "dev"):
        runs.append(dict(name=f"moments-{model}-s0030", path=files.fig2(model, 23),
                         set={"method": "moments", **PSFS["moffat35"], **AREA, **PAIR_WCS,
                              "sim.s2n": 30.0, "sim.shear": [0.02, 0.0],
                              "sim.paired_shear": True, "sim.stamp_size": 48,
                              "moments.templates": "auto", "moments.n_templates": 10000,
                              "moments.rotations": 4, "moments.template_blocks": 4,
                              "sim.n_pairs": MOMENTS_PAIRS, "run.pairs_per_task": 250}))
    return runs


#: the families of runs committed before the sampler's later keys (SAMPLER_KEYS_ADDED)
_BEFORE_SAMPLER_KEYS = (_figure1_runs, _figure2_runs, _model_and_sampler_runs, _size_runs,
                        _psf_runs, _pixel_grid_runs, _deep_prior_runs, _bulge_disk_runs,
                        _psf_model_runs, _paired_and_epoch_runs)
#: and those run after it, with today's defaults
_AFTER_SAMPLER_KEYS = (_boundary_and_merge_runs, _target_runs, _moments_runs)
