"""The validation plan's settings: the S/N grid, the ring pairs of each family of runs and
the configuration overrides they share (:mod:`pqrshear.validation.plan` builds the runs
from them; ``scripts/validation_table.py`` reads some to label its tables)."""

from __future__ import annotations

S2N = (10, 15, 23, 35, 53, 81, 123, 187, 285, 433, 658, 1000)
FIG2_PAIRS = {10: 20000, 15: 16000, 23: 12000, 35: 10000, 53: 6000, 81: 4000}
FAST = {"fit.sampler": "isample", "sim.noise_cancel": True}
AREA = {"sim.size_under_shear": "area", "fit.pixel_integration": "box"}
#: the PSF shape of the GalSim rows (g1, g2)
PSF_SHAPE = (0.03, -0.02)
_GALSIM_PSF = {"sim.backend": "galsim", "sim.psf_shape": list(PSF_SHAPE)}
PSFS = {"moffat25": {**_GALSIM_PSF, "sim.psf": "moffat", "sim.psf_beta": 2.5},
        "moffat35": {**_GALSIM_PSF, "sim.psf": "moffat", "sim.psf_beta": 3.5},
        "moffat45": {**_GALSIM_PSF, "sim.psf": "moffat", "sim.psf_beta": 4.5},
        "kolmogorov": {**_GALSIM_PSF, "sim.psf": "kolmogorov"},
        # the control: the same galaxies through an elliptical Gaussian PSF (GalSim), to
        # separate the galaxy model's bias from the PSF model's
        "gauss": {**_GALSIM_PSF, "sim.psf": "gauss"}}
PSF_FIT = {"fit.psf_fit": "lm", "fit.psf_ngauss": 3, "fit.pixel_integration": "box"}
PAIR_WCS = {"sim.wcs_distortion": 0.05, "sim.epoch_psf_T_scatter": 0.0,
            "sim.epoch_psf_shape_sd": 0.0}
EPOCH_FIT = {"fit.psf_fit": "lm", "fit.psf_ngauss": 1, "fit.pixel_integration": "box"}
EPOCH_PAIRS = 8000
#: ring pairs of the moment method's campaign rows (sigma_m ~ 0.2 / sqrt(pairs) at S/N 30)
MOMENTS_PAIRS = 10000
PSF_MODELS = [("em", 2, 0), ("em", 3, 0), ("em", 5, 0), ("em", 3, "box"), ("lm", 2, "box"),
              ("lm", 3, "box"), ("lm", 5, "box"), ("lm", 3, 0), ("lm_free", 3, "box")]
AREA_PAIRS = {("exp", 15): 21000, ("exp", 23): 7000, ("exp", 53): 2000, ("exp", 1000): 2000,
              ("dev", 15): 210000, ("dev", 23): 15750, ("dev", 53): 3750, ("dev", 1000): 2000}
# sigma_m of Figure 1 is a shear error over g: more pairs at the smallest shears
FIG1PIX_PAIRS = {"001": 20000, "002": 8000}
# Figure 2 points repeated with the pixel's box response in the PSF (below S/N 23 the
# shift it makes, about +1e-3, is a fifth of sigma_m and the points are not repeated)
PIXEL_S2N = (23, 35, 53, 81, 123, 187, 285, 433, 658, 1000)
# more dev pairs between S/N 23 and 123, where the paper's fit left an offset
PIXEL_PAIRS = {("dev", 23): 40000, ("dev", 35): 36000, ("dev", 53): 20000, ("dev", 81): 8000,
               ("dev", 123): 6000}
# Figure 2 with pixel_integration "box": pairs for sigma_m = 1e-3 (at least 2000), from
# sigma_m sqrt(pairs) of the committed fig2pix-* points (fig2-* below S/N 23), rounded up
# to a multiple of 250; run in this order, the cheap points first
BOX_PAIRS = {
    ("exp", 10): 646250, ("exp", 15): 150750, ("exp", 23): 61750, ("exp", 35): 30250,
    ("exp", 53): 13500, ("exp", 81): 6250, ("exp", 123): 3500, ("exp", 187): 2000,
    ("exp", 285): 2000, ("exp", 433): 2000, ("exp", 658): 2000, ("exp", 1000): 2000,
    ("dev", 10): 3563250, ("dev", 15): 472000, ("dev", 23): 136250, ("dev", 35): 64750,
    ("dev", 53): 31250, ("dev", 81): 15000, ("dev", 123): 6250, ("dev", 187): 2500,
    ("dev", 285): 2000, ("dev", 433): 2000, ("dev", 658): 2000, ("dev", 1000): 2000,
}
BOX_ORDER = sorted(BOX_PAIRS, key=lambda k: (BOX_PAIRS[k] * (1.4 if k[0] == "dev" else 1.0),
                                             k))



#: the plan's rows that had not been run when ``fit.isample.shuffle`` came (2026-12-23)
UNRUN_BEFORE_SHUFFLE = frozenset({"fig2box-dev-s0010"})
#: the fit's keys added after campaigns were committed, with their old values.  In
#: plan(), every row built before the loop that applies this table keeps the old value
#: (and with it its hash), except the rows named here, not yet run when the key came;
#: rows appended after that loop take today's defaults
SAMPLER_KEYS_ADDED = {
    "fit.isample.shuffle": (False, UNRUN_BEFORE_SHUFFLE),
    "fit.isample.boundary_width": (None, UNRUN_BEFORE_SHUFFLE),
    "fit.merge_tol": (None, frozenset()),
    "fit.isample.target": ("likelihood", frozenset()),
}
#: the proposal's target of the runs made before fit.isample.target (and after the loop
#: that gives the earlier rows their old values)
LIKELIHOOD_TARGET = {"fit.isample.target": "likelihood"}
#: dev galaxies at S/N 10 (the fast sampler's worst case, Figure 2's box point): the LM
#: shape is at the boundary for about 60 % of them; the proposal there with the LM
#: covariance (lmcov) and with an isotropic shape width (iso), on the same galaxies
BOUNDARY_PAIRS = 80000
#: dev at S/N 10 with and without the merged model: paired draws, so a few thousand pairs
MERGE_PAIRS_S10 = 16000
#: fig2box-dev-s0010's pairs (those run so far) with the proposals aimed at the posterior
TARGET_PAIRS_S10 = 345000
#: the first pairs of fig2box-{exp,dev}-s0015 with the proposals aimed at the posterior
TARGET_PAIRS_S15 = {"exp": 120000, "dev": 100000}
#: exp at S/N 15 with the posterior target on galaxies of another seed
TARGET_PAIRS_S15_RESEED = 80000
#: issue 34: dev at S/N 15 on a fresh seed, planned for sigma_m = 7e-4 (1.68e-3 on 100,000
#: pairs of target-posterior-dev-s0015, scaled as 1/sqrt(n_pairs))
REPLICATE_PAIRS_S15 = {"dev": 580000, "exp": 235000}
REPLICATE_SEED_S15 = 2026
#: GalSim exp galaxies through a Moffat at S/N 15 with both targets (paired)
TARGET_PAIRS_REAL15 = 8000
