import numpy as np
import pytest

from helpers import NSUB, stamp  # noqa: E402
from pqrshear import GMix, Jacobian, Observation
from pqrshear import flags as F
from pqrshear.errors import ObservationError, PqrshearValueError
from pqrshear.fitting import (
    LogPosterior,
    fit_galaxy,
    fit_lm,
    fit_psf,
    sample_emcee,
    sample_ensemble,
    sample_importance,
)
from pqrshear.gmix import Likelihood
from pqrshear.priors import CenterPrior, FlatPrior, GaussianPrior, JointPrior, LogNormalPrior


def test_psf_fit_recovers_T(skew_jacobian):
    pjac = skew_jacobian.with_origin(12.0, 12.0)
    im = GMix.gaussian(4.0, g1=0.05).render((25, 25), pjac, nsub=NSUB)
    res = fit_psf(Observation(im, jacobian=pjac))
    assert res.flags == 0
    # EM reproduces the pixelised moments: T + the pixel's (1/12 per axis, in sky units)
    pixel_T = (pjac.dvdrow**2 + pjac.dvdcol**2 + pjac.dudrow**2 + pjac.dudcol**2) / 12
    assert res.T == pytest.approx(4.0 + pixel_T, rel=2e-3)
    assert res.resid < 1e-3


def test_psf_fit_multi_gaussian():
    psf = GMix([[0.7, 0, 0, 1.5, 0, 1.5], [0.3, 0, 0, 6, 0.3, 6]])
    obs = Observation(psf.render((31, 31), nsub=NSUB))
    one, two = fit_psf(obs, 1), fit_psf(obs, 2)
    assert two.flags == 0 and two.resid < 1e-3 < one.resid
    assert fit_psf(Observation(np.zeros((5, 5)) - 1.0)).flags & F.PSF_FIT_FAILED


# tolerances: at noise 1e-3 the statistical errors are ~1e-5; what remains is the
# paper's approximation of the pixel by the fitted PSF (measured below 2e-3 in T and
# 3e-4 in g for these sizes)
@pytest.mark.parametrize("model", ["gauss", "exp", "dev"])
def test_lm_recovers_truth_high_s2n(model, skew_jacobian, rng):
    truth = np.array([0.3, -0.2, 0.2, -0.1, 6.0, 100.0])
    jac = skew_jacobian.with_origin(16.0, 16.2)
    obs = stamp(model, truth, jac, rng=rng)
    psf = fit_psf(obs.psf).gmix
    res = fit_lm(obs, psf, model)
    assert res.flags == 0, F.flags_to_string(res.flags)
    np.testing.assert_allclose(res.pars[:2], truth[:2], atol=2e-3)
    np.testing.assert_allclose(res.pars[2:4], truth[2:4], atol=1e-3)
    assert res.pars[4] == pytest.approx(truth[4], rel=1e-2)
    assert res.pars[5] == pytest.approx(truth[5], rel=3e-3)
    assert res.chi2 / res.dof < 2.0
    # the reference scipy MINPACK path lands on the same optimum
    ref = fit_lm(obs, psf, model, method="scipy")
    np.testing.assert_allclose(ref.pars, res.pars, rtol=1e-5, atol=1e-6)


def test_lm_with_priors_and_perturbed_tries(rng):
    truth = np.array([0.05, 0.02, 0.1, 0.3, 4.0, 80.0])
    obs = stamp("exp", truth, Jacobian.centred((25, 25)), shape=(25, 25), noise=0.5, rng=rng)
    psf = fit_psf(obs.psf).gmix
    prior = JointPrior.paper()
    res = fit_lm(obs, psf, "exp", prior)
    assert res.flags == 0
    assert np.all(np.isfinite(res.cov)) and np.all(res.pars_err > 0)
    # an invalid starting point (|g| > 1) fails and is retried from perturbed guesses
    bad = fit_lm(obs, psf, "exp", prior, guess=[0, 0, 1.2, 0.0, 4, 80], rng=rng)
    assert bad.ntry >= 2 and bad.flags == 0
    np.testing.assert_allclose(bad.pars, res.pars, rtol=1e-4, atol=1e-4)


def test_prior_residual_forms():
    ln = LogNormalPrior(4.0, 1.2)
    x = np.array([0.7, 2.0, 4.0, 9.0])
    np.testing.assert_allclose(-0.5 * ln.residual(x) ** 2,
                               ln.log_density(x) - ln.log_density(ln.mode), rtol=1e-10)
    h = 1e-6
    np.testing.assert_allclose(ln.dresidual(x), (ln.residual(x + h) - ln.residual(x - h))
                               / (2 * h), rtol=1e-5)
    g = GaussianPrior(1.0, 0.5)
    np.testing.assert_allclose(g.residual(2.0), 2.0)
    f = FlatPrior(0, 1)
    assert f.residual(0.5) == 0 and f.residual(2.0) > 0
    samples = ln.sample(200_000, np.random.default_rng(1))
    assert samples.mean() == pytest.approx(4.0, rel=0.01)
    assert samples.std() == pytest.approx(1.2, rel=0.02)
    jp = JointPrior(center=CenterPrior(0.1), T=ln)
    assert jp.log_density(np.array([0, 0, 0, 0, -1.0, 1])) == -np.inf


# ---- samplers against a known Gaussian target ------------------------------------------

MEAN = np.array([0.1, -0.1, 0.2, -0.05, 4.0, 100.0])
SIG = np.array([0.05, 0.05, 0.1, 0.1, 0.4, 5.0])
CORR = np.eye(6)
CORR[2, 3] = CORR[3, 2] = 0.4
CORR[4, 5] = CORR[5, 4] = -0.5
COV = CORR * np.outer(SIG, SIG)


def _gauss_logpost(mean, cov):
    icov = np.linalg.inv(cov)

    def logpost(x):
        d = np.atleast_2d(x) - mean
        return -0.5 * np.einsum("ij,jk,ik->i", d, icov, d)

    return logpost


def _agrees(res, mean, cov, nsig=5.0):
    """Mean within nsig MC errors (sigma/sqrt(ESS)), variances within nsig sqrt(2/ESS)."""
    m = res.mean()
    c = res.cov()
    ess = res.ess
    sig = np.sqrt(np.diag(cov))
    ok_mean = np.all(np.abs(m - mean) < nsig * sig / np.sqrt(ess))
    ok_var = np.all(np.abs(np.diag(c) / np.diag(cov) - 1) < nsig * np.sqrt(2 / ess))
    return bool(ok_mean and ok_var)


@pytest.mark.parametrize("sampler", ["emcee", "isample"])
def test_samplers_reproduce_known_gaussian(sampler):
    rng = np.random.default_rng(7)
    logpost = _gauss_logpost(MEAN, COV)
    # start from a deliberately imperfect "LM" point and covariance
    start = MEAN + 0.5 * SIG
    if sampler == "emcee":
        res = sample_emcee(logpost, start, COV * 0.5, rng)
        assert 0.2 < res.diagnostics["acceptance"] < 0.8
    else:
        res = sample_importance(logpost, start, COV * 1.5, rng, n_samples=4000)
    assert res.flags == 0
    assert _agrees(res, MEAN, COV)
    # negative control: the same samples do not pass for a target shifted by 0.5 sigma
    shifted = MEAN + 0.5 * SIG
    assert not _agrees(res, shifted, COV)
    assert not _agrees(res, MEAN, COV * 1.5)


def test_importance_iterates_on_poor_proposal():
    rng = np.random.default_rng(3)
    logpost = _gauss_logpost(MEAN, COV)
    res = sample_importance(logpost, MEAN + 3 * SIG, COV * 0.2, rng, n_samples=2000,
                            defensive=0.0)
    hist = res.diagnostics["ess_history"]
    assert len(hist) == 2 and hist[1] > hist[0]
    assert _agrees(res, MEAN, COV)


def _far_share_per_tenth(res):
    """Per contiguous tenth of the samples, the number far from the target in g (> 6 sigma:
    all but never a Student-t draw, mostly the defensive component's)."""
    far = np.hypot(*((res.samples[:, 2:4] - MEAN[2:4]) / SIG[2:4]).T) > 6.0
    return np.array([c.sum() for c in np.array_split(far, 10)]), far.mean()


def test_importance_samples_come_in_random_order():
    """The defensive part is drawn last; the samples are returned in a random order, so
    each contiguous tenth (a jackknife group of galaxy_pqr) holds its share of it, within
    5 binomial sigma.  Control: ``shuffle=False`` keeps the order drawn and fails that."""
    logpost = _gauss_logpost(MEAN, COV)
    kw = dict(n_samples=4000, defensive=0.3)
    mixed = sample_importance(logpost, MEAN, COV, np.random.default_rng(5), **kw)
    drawn = sample_importance(logpost, MEAN, COV, np.random.default_rng(5), shuffle=False,
                              **kw)
    # the same draws and weights, in another order
    a, b = np.lexsort(mixed.samples.T), np.lexsort(drawn.samples.T)
    np.testing.assert_array_equal(mixed.samples[a], drawn.samples[b])
    np.testing.assert_array_equal(mixed.weights[a], drawn.weights[b])
    for res, alike in ((mixed, True), (drawn, False)):
        counts, share = _far_share_per_tenth(res)
        n = len(res.samples) / 10
        sigma = np.sqrt(n * share * (1 - share))
        assert 0.1 < share < 0.3
        assert bool(np.all(np.abs(counts - n * share) < 5 * sigma)) is alike


def test_defensive_proposal_is_normalised():
    """E_q[p / q] = 1 for a normalised target p inside the disk; a wrong norm fails."""
    from pqrshear.fitting.proposals import _DefensiveProposal

    rng = np.random.default_rng(11)
    mean = np.array([0.0, 0.0, 0.05, -0.02, 4.0, 100.0])
    sig = np.array([0.1, 0.1, 0.08, 0.08, 0.5, 5.0])
    cov = np.diag(sig**2)
    prop = _DefensiveProposal(mean + 0.3 * sig, cov * 1.5, df=4.0, alpha=0.5)
    x = prop.draw(200_000, rng)
    logp = (-0.5 * np.sum(((x - mean) / sig) ** 2, axis=1)
            - 3 * np.log(2 * np.pi) - np.sum(np.log(sig)))
    ratio = np.exp(logp - prop.log_density(x))
    err = ratio.std() / np.sqrt(ratio.size)
    assert abs(ratio.mean() - 1) < 5 * err
    assert abs(2 * ratio.mean() - 1) > 5 * err  # a density off by a factor 2 is caught


def _boundary_galaxy(prior):
    """The first low-S/N exp stamp (seeds 0, 1, ...) whose LM shape is at the boundary:
    (observation, PSF mixture, LM fit)."""
    for seed in range(200):
        obs = stamp("exp", np.array([0, 0, 0.1, 0.3, 3.5, 80]), Jacobian.centred((21, 21)),
                     shape=(21, 21), noise=2.2, rng=np.random.default_rng(seed))
        psf = fit_psf(obs.psf).gmix
        lm = fit_lm(obs, psf, "exp", prior)
        if lm.flags & F.LM_AT_BOUNDS:
            return obs, psf, lm
    raise AssertionError("no boundary galaxy in 200 seeds")


def test_importance_at_the_boundary_matches_mcmc(rng):
    """Low S/N, maximum likelihood at |g| -> 1 with meaningless errors: the moments of g
    agree with the compiled MCMC, with the isotropic shape width of the proposal there
    (the default) and with the LM covariance and the defensive component; with the LM
    covariance alone the sampler collapses onto a few samples."""
    prior = JointPrior.paper()
    obs, psf, lm = _boundary_galaxy(prior)
    logpost = LogPosterior(Likelihood("exp", obs, psf), prior)
    res = sample_importance(logpost, lm.pars, lm.cov, np.random.default_rng(1), n_samples=2000)
    lmcov = sample_importance(logpost, lm.pars, lm.cov, np.random.default_rng(1),
                              n_samples=2000, boundary_width=None)
    bare = sample_importance(logpost, lm.pars, lm.cov, np.random.default_rng(1), n_samples=2000,
                             defensive=0.0, defensive_broad=0.0, boundary_width=None)
    assert min(res.ess, lmcov.ess) > 200 and lmcov.ess > 10 * bare.ess
    # the first proposal does far better with the isotropic width (580 against 259)
    first = [r.diagnostics["ess_history"][0] for r in (res, lmcov)]
    assert first[0] > 1.5 * first[1], first
    mc = sample_ensemble(logpost, lm.pars, lm.cov, np.random.default_rng(2))
    for r in (res, lmcov):
        err = np.sqrt(np.diag(mc.cov())[2:4] / r.ess + np.diag(mc.cov())[2:4] / mc.ess)
        assert np.all(np.abs(r.mean()[2:4] - mc.mean()[2:4]) < 4 * err)


def _bright_gauss_posterior(rng):
    """LM fit and posterior of a high-S/N gauss galaxy (its posterior is the LM Gaussian)."""
    truth = np.array([0.1, -0.05, 0.1, 0.05, 6.0, 200.0])
    obs = stamp("gauss", truth, Jacobian.centred((25, 25)), shape=(25, 25), noise=0.02,
                 rng=rng)
    psf = fit_psf(obs.psf).gmix
    return fit_lm(obs, psf, "gauss"), LogPosterior(Likelihood("gauss", obs, psf))


def test_samplers_on_galaxy_match_lm_covariance(rng):
    """High-S/N single Gaussian: the posterior is close to the LM Gaussian."""
    lm, logpost = _bright_gauss_posterior(rng)
    for res in (sample_importance(logpost, lm.pars, lm.cov, np.random.default_rng(1),
                                  n_samples=4000),
                sample_emcee(logpost, lm.pars, lm.cov, np.random.default_rng(2),
                             burnin=200, nstep=200)):
        assert res.flags == 0
        assert _agrees(res, lm.pars, lm.cov, nsig=6.0), res.sampler
    assert logpost.ncalls > 0


def test_compiled_ensemble_matches_known_gaussian_posterior(rng):
    """The compiled stretch-move sampler on a high-S/N gauss galaxy, whose posterior is
    the LM Gaussian; a shifted target is the negative control."""
    lm, logpost = _bright_gauss_posterior(rng)
    res = sample_ensemble(logpost, lm.pars, lm.cov, np.random.default_rng(9))
    assert res.flags == 0 and 0.3 < res.diagnostics["acceptance"] < 0.7
    assert _agrees(res, lm.pars, lm.cov, nsig=6.0)
    assert not _agrees(res, lm.pars + 0.5 * lm.pars_err, lm.cov, nsig=6.0)
    again = sample_ensemble(logpost, lm.pars, lm.cov, np.random.default_rng(9))
    np.testing.assert_array_equal(res.samples, again.samples)


def _moments_agree(a, b):
    """Mean g of two sets of independent chains agree within 4 sigma of their scatter."""
    ma = np.array([r.mean()[2:4] for r in a])
    mb = np.array([r.mean()[2:4] for r in b])
    err = np.sqrt(ma.var(axis=0, ddof=1) / len(a) + mb.var(axis=0, ddof=1) / len(b))
    return bool(np.all(np.abs(ma.mean(axis=0) - mb.mean(axis=0)) < 4 * err))


def test_compiled_ensemble_agrees_with_emcee_at_low_s2n(rng):
    """At S/N ~ 15 the posterior is far from Gaussian; emcee and the compiled sampler
    must give the same moments of g within their joint Monte-Carlo error (the scatter of
    8 independent chains each), and the comparison must see a galaxy 0.05 away in g."""
    jac = Jacobian.centred((21, 21))
    obs = stamp("exp", np.array([0, 0, 0.2, -0.1, 4, 100]), jac, shape=(21, 21),
                noise=1.0, rng=rng)
    other = obs.with_image(obs.image + stamp("exp", np.array([0, 0, 0.25, -0.1, 4, 100]),
                                             jac, shape=(21, 21), noise=1.0).image
                           - stamp("exp", np.array([0, 0, 0.2, -0.1, 4, 100]), jac,
                                   shape=(21, 21), noise=1.0).image)
    psf = fit_psf(obs.psf).gmix
    prior = JointPrior.paper()

    def chains(o, sampler, seed0, n=8):
        lm = fit_lm(o, psf, "exp", prior)
        logpost = LogPosterior(Likelihood("exp", o, psf), prior)
        return [sampler(logpost, lm.pars, lm.cov, np.random.default_rng(seed0 + k))
                for k in range(n)]

    ens, emc = chains(obs, sample_ensemble, 0), chains(obs, sample_emcee, 100)
    assert _moments_agree(ens, emc)
    sd_ens = np.mean([np.sqrt(np.diag(r.cov())[2:4]) for r in ens], axis=0)
    sd_emc = np.mean([np.sqrt(np.diag(r.cov())[2:4]) for r in emc], axis=0)
    np.testing.assert_allclose(sd_ens, sd_emc, rtol=0.1)
    # the negative control: the same noise, the galaxy's g1 0.05 larger
    assert not _moments_agree(chains(other, sample_ensemble, 200), emc)


@pytest.mark.parametrize("sampler", ["isample", "emcee", "ensemble"])
def test_fit_galaxy_seeded(sampler, rng):
    obs = stamp("exp", np.array([0, 0, 0.1, 0.0, 4, 100]), Jacobian.centred((21, 21)),
                 shape=(21, 21), noise=0.3, rng=rng)
    kw = dict(sampler_kw=dict(burnin=20, nstep=20)) if sampler in ("emcee", "ensemble") \
        else {}
    prior = JointPrior.paper()
    a = fit_galaxy(obs, "exp", prior, sampler, np.random.default_rng(5), **kw)
    b = fit_galaxy(obs, "exp", prior, sampler, np.random.default_rng(5), **kw)
    c = fit_galaxy(obs, "exp", prior, sampler, np.random.default_rng(6), **kw)
    assert a.flags == 0 and a.usable
    np.testing.assert_array_equal(a.samples.samples, b.samples.samples)
    np.testing.assert_array_equal(a.samples.weights, b.samples.weights)
    assert not np.array_equal(a.samples.samples, c.samples.samples)
    assert a.nlike > a.lm.nfev


def test_fit_galaxy_bad_inputs_become_flags(rng):
    shape = (21, 21)
    im = rng.normal(0, 1, shape)
    # no PSF
    res = fit_galaxy(Observation(im), "exp", sampler="isample", rng=rng)
    assert res.flags & F.NO_PSF and not res.usable
    # a PSF image with no flux
    psf_obs = Observation(np.zeros(shape), np.ones(shape))
    res = fit_galaxy(Observation(im, psf=psf_obs), "exp", sampler="isample", rng=rng)
    assert res.flags & F.PSF_FIT_FAILED and not res.usable
    # galaxy off the stamp: pure noise; what is measured is noise, and the shape is
    # not constrained (its posterior spreads over the disk); the same galaxy on the
    # stamp is measured as a galaxy
    prior = JointPrior.paper()
    for cen, is_noise in ((40.0, True), (0.0, False)):
        obs = stamp("exp", np.array([cen, cen, 0, 0, 4, 100]), Jacobian.centred(shape),
                    shape=shape, noise=1.0, rng=np.random.default_rng(8))
        res = fit_galaxy(obs, "exp", prior, "isample", np.random.default_rng(9))
        g_sd = np.sqrt(np.diag(res.samples.cov())[2:4]).min() if res.usable else np.inf
        assert (res.s2n < 5 and g_sd > 0.2) == is_noise, (cen, res.s2n, g_sd)
    # NaN pixels and zero weights are refused when the observation is built
    bad = np.ones(shape)
    bad[3, 3] = np.nan
    with pytest.raises(ObservationError, match="non-finite"):
        Observation(bad)
    with pytest.raises(ObservationError, match="zero everywhere"):
        Observation(np.ones(shape), np.zeros(shape))
    with pytest.raises(ValueError, match="sampler"):
        fit_galaxy(obs, "exp", sampler="metropolis", rng=rng)


def test_bdf_fits_the_bulge_fraction_and_the_shape():
    """``model="bdf"``: on a noiseless bulge + disk galaxy (the mixtures, 30 % bulge) the
    fitted bulge fraction and shape are the truth's, where the exp model is rounder by
    about 5 % (model bias); the samples use the fitted fraction."""
    from pqrshear.sim import SimSpec
    from pqrshear.sim.backends import get_backend

    spec = SimSpec(model="bd", bulge_fraction=0.3)
    be = get_backend(spec)
    psf = be.psf()
    pobs = Observation(psf, np.full(psf.shape, 1e10), spec.jacobian)
    im = be.galaxy(0.2, 0.0, 4.0, 100.0, 0.0, 0.0)
    obs = Observation(im, np.full(im.shape, 1e6), spec.jacobian, psf=pobs)
    bdf = fit_galaxy(obs, "bdf", sampler="isample", rng=np.random.default_rng(3),
                     pixel_integration="box", sampler_kw={"n_samples": 200})
    assert bdf.bulge_fraction == pytest.approx(0.3, abs=5e-3)
    assert bdf.pars[2] == pytest.approx(0.2, abs=2e-4) and bdf.usable
    assert bdf.lm.nfev > 3 * fit_galaxy(obs, "exp", sampler="none").lm.nfev  # the search
    exp = fit_galaxy(obs, "exp", sampler="none", pixel_integration="box")
    assert exp.pars[2] < 0.2 * (1 - 0.03) and np.isnan(exp.bulge_fraction)


def test_prior_proposal_is_normalised():
    """E_q[p / q] = 1 for a normalised target p inside the priors' support, for the priors
    as a proposal and for their mixture with the LM proposal; a wrong norm fails."""
    from pqrshear.fitting.proposals import _DefensiveProposal, _Mixture, _PriorProposal
    from pqrshear.priors import BAPrior

    prior = JointPrior.paper(shape=BAPrior(0.3))
    mean = np.array([0.0, 0.0, 0.05, -0.02, 4.0, 100.0])
    sig = np.array([0.1, 0.1, 0.15, 0.15, 1.0, 25.0])
    priors = _PriorProposal(prior)
    lm = _DefensiveProposal(mean, np.diag(sig**2), df=4.0, alpha=0.1)
    for prop in (priors, _Mixture([lm, priors], [0.8, 0.2])):
        x = prop.draw(200_000, np.random.default_rng(12))
        logp = (-0.5 * np.sum(((x - mean) / sig) ** 2, axis=1)
                - 3 * np.log(2 * np.pi) - np.sum(np.log(sig)))
        ratio = np.exp(logp - prop.log_density(x))
        err = ratio.std() / np.sqrt(ratio.size)
        assert abs(ratio.mean() - 1) < 5 * err
        assert abs(2 * ratio.mean() - 1) > 5 * err


def _pulled_gauss():
    """A Gaussian 'likelihood' whose shape sits far from the shape prior's centre."""
    from pqrshear.priors import BAPrior

    mean = np.array([0.02, -0.03, 0.55, 0.1, 4.2, 95.0])
    sig = np.array([0.08, 0.08, 0.25, 0.25, 1.0, 12.0])
    return mean, np.diag(sig**2), JointPrior.paper(shape=BAPrior(0.3))


def test_posterior_target_keeps_the_likelihood():
    """Aimed at the posterior with the shape prior, the weighted samples still describe
    the likelihood (times the non-shape priors, here none): the Gaussian's moments within
    5 Monte Carlo errors, and not a target shifted by half a sigma."""
    mean, cov, prior = _pulled_gauss()
    logpost = _gauss_logpost(mean, cov)
    inside = lambda x: np.where(np.hypot(x[:, 2], x[:, 3]) < 1, logpost(x), -np.inf)  # noqa
    res = sample_importance(inside, mean, cov, np.random.default_rng(3), n_samples=20000,
                            target="posterior", prior=prior)
    # the disk truncates the Gaussian in g: compare the other parameters' moments
    keep = [0, 1, 4, 5]
    sub = type(res)(samples=res.samples[:, keep], weights=res.weights, ess=res.ess,
                    nlike=res.nlike, flags=res.flags, sampler=res.sampler)
    assert res.flags == 0 and res.nlike <= 20000
    assert _agrees(sub, mean[keep], cov[np.ix_(keep, keep)])
    shifted = mean[keep] + 0.5 * np.sqrt(np.diag(cov))[keep]
    assert not _agrees(sub, shifted, cov[np.ix_(keep, keep)])


def test_posterior_target_weights_are_unbiased_at_small_n():
    """With a normalised target, E[sum of the raw weights] / n = 1 at n = 64 (mean of 1500
    draws, within 5 of its errors): each set weighted by its own proposal.  Control: the
    first set reweighted by the mixture with the second, which was adapted from it, is
    low (the bias that weighting had)."""
    from pqrshear.fitting.proposals import _DefensiveProposal, _sample_posterior_target

    mean, cov, prior = _pulled_gauss()
    mean, cov = mean.copy(), cov / 4
    mean[2:4] = (0.3, 0.0)  # well inside the disk: the normalised Gaussian's mass is 1
    sig = np.sqrt(np.diag(cov))

    def logpost(x):
        return (-0.5 * np.sum(((x - mean) / sig) ** 2, axis=1)
                - 3 * np.log(2 * np.pi) - np.sum(np.log(sig)))

    rng = np.random.default_rng(8)
    own, mixed = [], []
    for _ in range(1500):
        x, logw, _, _ = _sample_posterior_target(logpost, mean, cov * 1.44, 0.1, False, rng,
                                                 64, 4.0, 1.2, 0.1, prior, 1)
        own.append(np.exp(logw).mean())
        # the control: rebuild the second proposal as the sampler did and reweight the
        # first set by the mixture
        x1, lw1 = x[:32], logw[:32]
        lp1 = lw1 + _DefensiveProposal(mean, cov * 1.44, 4.0, 0.1).log_density(x1)
        w1 = np.exp(lp1 - lp1.max()) * prior.shape.density(x1[:, 2], x1[:, 3])
        wn = w1 / w1.sum()
        c2 = wn @ x1
        d = x1 - c2
        e1 = w1.sum() ** 2 / np.sum(w1 * w1)
        cov2 = (e1 * (d * wn[:, None]).T @ d + np.diag(np.minimum(np.diag(cov),
                                                                    np.inf))) / (e1 + 1)
        q2 = _DefensiveProposal(c2, cov2 * 1.44, 4.0, 0.1)
        lq = np.logaddexp(np.log(0.5) + _DefensiveProposal(mean, cov * 1.44, 4.0,
                                                             0.1).log_density(x1),
                          np.log(0.5) + q2.log_density(x1))
        mixed.append(np.exp(lp1 - lq).mean())
    own, mixed = np.array(own), np.array(mixed)
    err = own.std() / np.sqrt(own.size)
    assert abs(own.mean() - 1) < 5 * err, (own.mean(), err)
    assert mixed.mean() < 1 - 5 * mixed.std() / np.sqrt(mixed.size), mixed.mean()


def test_posterior_target_replaces_a_poor_first_proposal():
    """A first proposal far from the posterior (1.5 sigma off in T and flux, 3 times too
    narrow there) and an LM fit with large shape errors (so a pilot set is drawn first,
    as where the LM fit is at the boundary): the pilot's poor effective sample size
    replaces the proposal by one at the pilot's weighted moments, which gives at least 3
    times the effective samples of the weights times the shape prior of no pilot
    (``max_iter=1``), and the weighted samples keep the likelihood's moments in T and flux
    (within 5 errors; not a target shifted by half a sigma)."""
    mean, cov, prior = _pulled_gauss()
    mean = mean.copy()
    mean[2:4] = (0.1, 0.0)  # inside the shape prior: the posterior is close to Gaussian
    logpost = _gauss_logpost(mean, cov)
    sig = np.sqrt(np.diag(cov))
    start = mean + 1.5 * sig * np.array([0, 0, 0, 0, 1, 1])
    start_cov = cov / 9
    start_cov[2, 2] = start_cov[3, 3] = 0.6**2  # LM shape errors > 0.5: broad
    out = {}
    for max_iter in (1, 2):
        out[max_iter] = sample_importance(logpost, start, start_cov,
                                          np.random.default_rng(5), n_samples=4000,
                                          target="posterior", prior=prior,
                                          max_iter=max_iter)
    one, two = out[1], out[2]
    assert len(two.diagnostics["ess_history"]) == 3  # the pilot, the first set, the whole
    assert two.diagnostics["ess_posterior"] > 3 * one.diagnostics["ess_posterior"], (
        one.diagnostics, two.diagnostics)
    assert two.nlike <= 4800 and one.nlike <= 4000
    keep = [4, 5]
    sub = type(two)(samples=two.samples[:, keep], weights=two.weights, ess=two.ess,
                    nlike=two.nlike, flags=two.flags, sampler=two.sampler)
    assert _agrees(sub, mean[keep], cov[np.ix_(keep, keep)])
    assert not _agrees(sub, mean[keep] + 0.5 * sig[keep], cov[np.ix_(keep, keep)])


def test_posterior_target_pilot_keeps_the_weights_unbiased():
    """With a poor first proposal and the pilot (n = 64, 1 sigma off in T and flux, the
    covariance 0.11 of the likelihood's), E[sum of the raw weights] / n of the sets kept
    is 1 (4000 draws, within 5 errors): the pilot that decides is never kept.  Control:
    judging the first set itself, kept if its effective sample size reaches the same
    threshold and redrawn otherwise, gives kept sets short of the large weights, and a
    mean far below 1 (a review measured 0.84 +- 0.01)."""
    from pqrshear.fitting.proposals import (
        POOR_FIRST,
        _adapted,
        _DefensiveProposal,
        _draw_and_evaluate,
        _normalised_weights,
        _sample_posterior_target,
        effective_sample_size,
    )

    _, _, prior = _pulled_gauss()
    mean = np.array([0.02, -0.03, 0.3, 0.0, 4.2, 95.0])
    sig = np.array([0.04, 0.04, 0.125, 0.125, 0.5, 6.0])

    def logpost(x):
        return (-0.5 * np.sum(((x - mean) / sig) ** 2, axis=1)
                - 3 * np.log(2 * np.pi) - np.sum(np.log(sig)))

    start = mean + sig * np.array([0, 0, 0, 0, 1, 1])
    start_cov = np.diag(sig**2) * 0.11 * 1.44
    rng = np.random.default_rng(11)
    pilot, judged = [], []
    for _ in range(4000):
        _, logw, _, _ = _sample_posterior_target(logpost, start, start_cov, 0.1, True, rng,
                                                 64, 4.0, 1.2, 0.1, prior, 2)
        pilot.append(np.exp(logw).mean())
        # the control: the first set (32 samples) judged on its own weights
        q = _DefensiveProposal(start, start_cov, 4.0, 0.1)
        x, lp, _ = _draw_and_evaluate(q, 32, rng, logpost)
        logw1 = lp - q.log_density(x)
        wp = _normalised_weights(logw1 + prior.shape.log_density(x[:, 2], x[:, 3]))
        ess = effective_sample_size(wp)
        if ess < POOR_FIRST * 32:
            center, cov = _adapted(x, wp, ess, start, np.diag(np.diag(start_cov)))
            q = _DefensiveProposal(center, cov, 4.0, 0.1)
            x, lp, _ = _draw_and_evaluate(q, 32, rng, logpost)
            logw1 = lp - q.log_density(x)
        judged.append(np.exp(logw1).mean())
    pilot, judged = np.array(pilot), np.array(judged)
    err = pilot.std() / np.sqrt(pilot.size)
    assert abs(pilot.mean() - 1) < 5 * err, (pilot.mean(), err)
    assert judged.mean() < 1 - 5 * judged.std() / np.sqrt(judged.size), judged.mean()


def test_posterior_target_puts_samples_where_the_shape_prior_weighs():
    """Against the likelihood target on the same galaxy: the same posterior mean of g with
    the shape prior (within 5 errors from each side's effective sample size), reached with
    at least 1.3 times the effective samples of the weights times the shape prior (1210
    against 827 here)."""
    mean, cov, prior = _pulled_gauss()
    logpost = _gauss_logpost(mean, cov)
    means, ess = [], []
    for target in ("likelihood", "posterior"):
        res = sample_importance(logpost, mean, cov, np.random.default_rng(4),
                                n_samples=4000, target=target, prior=prior)
        wp = res.weights * prior.shape.density(res.samples[:, 2], res.samples[:, 3])
        means.append(wp @ res.samples[:, 2:4] / wp.sum())
        ess.append(wp.sum() ** 2 / np.sum(wp * wp))
    assert ess[1] > 1.3 * ess[0], ess
    err = 0.2 * np.sqrt(1 / ess[0] + 1 / ess[1])  # the posterior's width in g is < 0.2
    assert np.all(np.abs(means[1] - means[0]) < 5 * err), (means, err)
    # the shape prior really pulls: the posterior mean is well inside the likelihood's
    assert means[1][0] < mean[2] - 0.2


def test_posterior_target_on_a_boundary_galaxy(rng):
    """Low S/N, LM shape at the boundary: the effective sample size of the weights times
    the shape prior is at least 1.2 times the likelihood target's (527 against 398 here),
    at no more likelihood calls, and the posterior means of g agree."""
    from pqrshear.priors import BAPrior

    prior = JointPrior.paper(shape=BAPrior(0.3))
    obs, psf, lm = _boundary_galaxy(prior)
    logpost = LogPosterior(Likelihood("exp", obs, psf), prior)
    out = {}
    for target in ("likelihood", "posterior"):
        res = sample_importance(logpost, lm.pars, lm.cov, np.random.default_rng(1),
                                n_samples=2000, target=target, prior=prior)
        wp = res.weights * prior.shape.density(res.samples[:, 2], res.samples[:, 3])
        out[target] = (wp @ res.samples[:, 2:4] / wp.sum(),
                       wp.sum() ** 2 / np.sum(wp * wp), res.nlike)
    (m0, e0, n0), (m1, e1, n1) = out["likelihood"], out["posterior"]
    assert e1 > 1.2 * e0 and n1 <= n0 + 100, out
    assert np.all(np.abs(m1 - m0) < 5 * 0.3 * np.sqrt(1 / e0 + 1 / e1)), out


def test_importance_target_is_checked():
    args = (lambda x: np.zeros(len(x)), np.array([0, 0, 0.1, 0, 4, 100.0]), np.eye(6),
            np.random.default_rng(0))
    with pytest.raises(PqrshearValueError, match="target"):
        sample_importance(*args, target="prior")
    with pytest.raises(PqrshearValueError, match="max_iter"):
        sample_importance(*args, max_iter=0)
    with pytest.raises(PqrshearValueError, match="shape prior"):
        sample_importance(*args, target="posterior", prior=JointPrior.paper())
    obs = stamp("gauss", np.array([0, 0, 0.1, 0.0, 4.0, 100]), Jacobian.centred((21, 21)),
                shape=(21, 21), noise=1.0, rng=np.random.default_rng(0))
    with pytest.raises(PqrshearValueError, match="shape prior"):
        fit_galaxy(obs, "gauss", rng=np.random.default_rng(0),
                   sampler_kw={"target": "posterior"})
    with pytest.raises(PqrshearValueError, match="target must be one of"):
        fit_galaxy(obs, "gauss", rng=np.random.default_rng(0), sampler_kw={"target": "prior"})
    with pytest.raises(PqrshearValueError, match="must not hold 'prior'"):
        fit_galaxy(obs, "gauss", rng=np.random.default_rng(0),
                   sampler_kw={"prior": JointPrior.paper()})


@pytest.mark.parametrize("target", ["likelihood", "posterior"])
def test_importance_nan_log_posterior_is_flagged_and_counted(target):
    """A log posterior that is NaN at valid points (here where g1 > 0.3) gives those samples
    no weight, counts them in ``n_nan`` and flags ``NONFINITE`` (recorded, not dropped);
    the same target without NaN flags nothing and counts 0."""
    mean, cov, prior = _pulled_gauss()
    good = _gauss_logpost(mean, cov)

    def with_nan(x):
        lp = good(x)
        lp[np.atleast_2d(x)[:, 2] > 0.3] = np.nan
        return lp

    for logpost, bad in ((with_nan, True), (good, False)):
        res = sample_importance(logpost, mean, cov, np.random.default_rng(2),
                                n_samples=1000, target=target, prior=prior)
        n_nan = res.diagnostics["n_nan"]
        assert bool(res.flags & F.NONFINITE) == bad and (n_nan > 0) == bad, res.diagnostics
        if bad:
            x = res.samples  # evaluated where |g| < 1 and T, flux > 0
            valid = (np.hypot(x[:, 2], x[:, 3]) < 1) & np.all(x[:, 4:] > 0, axis=1)
            nan_g1 = valid & (x[:, 2] > 0.3)
            # every set drawn counts (a redrawn set's too): at least those returned
            assert n_nan >= nan_g1.sum() > 0 and np.all(res.weights[nan_g1] == 0)
            assert not res.flags & F.SAMPLER_FAILED and res.weights.sum() > 0
    # all NaN: the sampler fails, and says why
    res = sample_importance(lambda x: np.full(len(x), np.nan), mean, cov,
                            np.random.default_rng(2), n_samples=200, target=target,
                            prior=prior)
    assert res.flags & F.SAMPLER_FAILED and res.flags & F.NONFINITE
    assert res.diagnostics["n_nan"] > 0


@pytest.mark.parametrize("width", [0.0, -0.1, 1.5])
def test_importance_boundary_width_out_of_range_is_named(width):
    with pytest.raises(PqrshearValueError, match="boundary_width"):
        sample_importance(lambda x: np.zeros(len(x)), np.array([0, 0, 0.95, 0, 4, 100.0]),
                          np.eye(6), np.random.default_rng(0), boundary_width=width)
