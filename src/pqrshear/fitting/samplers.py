"""Exploring a galaxy's likelihood surface: emcee at the paper's settings, the same
ensemble sampler compiled, and importance sampling from a Student-t proposal built on
the LM fit.

Both return a :class:`SampleResult`: samples of ``(v, u, g1, g2, T, flux)`` from the
likelihood times the non-shape priors (never the shape prior), with weights.

The order of the samples. The importance samples are drawn component by component (the
Student-t part, then the defensive part). With ``shuffle`` (the default) they are returned
in a random order, so that any contiguous group of them is a random subsample: the
per-galaxy jackknife correction of P, Q, R (:func:`~pqrshear.estimate.galaxy_pqr`,
``correction="jackknife"``) deletes contiguous groups, and groups that differ in kind
bias it (README, Validation: "The order of the importance samples"). ``shuffle=False``
keeps the order drawn, as in the campaigns committed before this option.

The boundary. When the LM shape sits at the boundary (``|g| > 0.9``), its covariance says
nothing about the posterior in g: it is degenerate (g1 and g2 correlated by +-1) and
correlated with the flux, and the first proposal built from it reached a median effective
sample size of 137 out of 1000 on dev galaxies at S/N 10 flagged ``LM_AT_BOUNDS``, so that
99 % of them needed the second proposal. With ``boundary_width`` (the default) the
proposal's g block is replaced by an isotropic width ``boundary_width`` (before the
proposal's ``scale``: 0.36 for the defaults), uncorrelated with the other parameters
(their block, from the LM fit, is kept): there the first proposal reached a median of 349
and 29 % needed the second, with the same final effective sample size (``python
benchmarks/bench_fit.py --worst 200``). ``None`` keeps the LM covariance, as in the
campaigns committed before this option.

The posterior target. ``target="posterior"`` of :func:`sample_importance` aims the
proposals at where P, Q and R get their weight: the likelihood times the priors *with* the
shape prior (``prior.shape``; the samples and their weights still describe the likelihood
times the non-shape priors, as BA14 needs). At low S/N the two differ most: on dev
galaxies at S/N 10 whose LM fit sits at the boundary, often with several times the prior's
size, the posterior lies at small ``|g|`` and the prior's size, where the LM proposal puts
almost nothing; there the effective sample size of the weights times the shape prior had a
median of 92 of 1000 and was below 20 for 4 % of them (``benchmarks/bench_target.py``).
Half the samples come from the first proposal above, mixed (a fraction
:data:`~pqrshear.fitting.proposals.PRIOR_FRACTION`) with the priors themselves where the
LM fit is at the boundary or its shape errors exceed 0.5 (when the priors are proper and
the object has one band); the other half from a mixture: a Student-t at the first set's
mean and covariance weighted by the shape prior, shrunk by
:data:`~pqrshear.fitting.proposals.PRIOR_SHRINK` effective samples toward the first
proposal's variances capped at the priors', with the defensive fraction ``defensive``, and
the first proposal itself (a fraction :data:`~pqrshear.fitting.proposals.SECOND_COVER`, so
that a t too narrow cannot give a few samples all the weight). Where the LM fit is at the
boundary or its shape errors exceed 0.5 (a choice made from the fit, before any sample), a
pilot set of :data:`~pqrshear.fitting.proposals.PILOT_FRACTION` of ``n_samples`` is drawn
from the first proposal and never kept; if its effective sample size times the shape prior
is below :data:`~pqrshear.fitting.proposals.POOR_FIRST` of its size (the LM covariance far
from the posterior), the first proposal is replaced by a Student-t at the pilot's weighted
moments (at most ``max_iter - 1`` pilots). The set that decides is never kept: a set kept
or dropped on its own weights is biased, since the sets kept lack the large weights that
make the effective sample size small. The sets kept are each weighted by their own
proposal (``L p / q1`` and ``L p / q2``: weighting the first set by a mixture that
includes ``q2``, built from it, biases the weights at order 1/n); ``min_ess_frac`` is not
used.
README, Validation, "dev at S/N 10".
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass, field

import numpy as np

from .. import flags as F
from ..errors import FitError, PqrshearValueError, UnknownChoiceError
from .proposals import (
    _DefensiveProposal,
    _draw_and_evaluate,
    _normalised_weights,
    _sample_posterior_target,
    _valid,
    _weighted_moments,
    _widths,
    effective_sample_size,
)

__all__ = ["SampleResult", "sample_emcee", "sample_ensemble", "sample_importance"]


@dataclass
class SampleResult:
    """Samples of one galaxy's posterior without the shape prior.

    Attributes
    ----------
    samples : ndarray (n, 6), or (n, 5 + bands) with several bands
        ``(v, u, g1, g2, T, flux)``.
    weights : ndarray (n,)
        Non-negative weights (ones for MCMC); zero for samples outside the support.
    ess : float
        Effective sample size: ``(sum w)^2 / sum w^2`` for importance samples; the number
        of samples over the integrated autocorrelation time of g for MCMC.
    nlike : int
        Likelihood evaluations.
    flags : int
        ``LOW_ACCEPTANCE``, ``LOW_ESS``, ``SAMPLER_FAILED`` bits, and ``NONFINITE`` where
        the importance sampler met a NaN log posterior (``diagnostics["n_nan"]``).
    sampler : str
        ``"emcee"``, ``"ensemble"`` or ``"isample"``.
    diagnostics : dict
        Acceptance rate and autocorrelation time (emcee), iterations and proposal (isample).
    """

    samples: np.ndarray
    weights: np.ndarray
    ess: float
    nlike: int
    flags: int
    sampler: str
    diagnostics: dict = field(default_factory=dict)

    @property
    def g(self) -> np.ndarray:
        """The shape samples, (n, 2)."""
        return self.samples[:, 2:4]

    def mean(self) -> np.ndarray:
        """Weighted mean of the samples (6,)."""
        w = self.weights
        return (w @ self.samples) / w.sum()

    def cov(self) -> np.ndarray:
        """Weighted covariance of the samples (6, 6)."""
        w = self.weights / self.weights.sum()
        d = self.samples - w @ self.samples
        return (d * w[:, None]).T @ d


MAX_G_WIDTH = 0.5
MAX_START_G = 0.9
#: shape width of the importance proposal when the LM shape is at the boundary
BOUNDARY_G_WIDTH = 0.3


def safe_start(center, cov):
    """Centre and covariance to start a sampler from, robust to LM fits at the boundary.

    At low S/N the LM shape can sit at ``|g| -> 1`` with enormous formal errors.  The
    shape of the start is pulled inside ``|g| <= 0.9`` and the shape errors are capped
    at 0.5 (scaling the covariance's g rows and columns, so correlations are kept); the
    samplers then find the surface themselves.
    """
    center = np.array(center, dtype=float)
    gmod = np.hypot(center[2], center[3])
    if gmod > MAX_START_G:
        center[2:4] *= MAX_START_G / gmod
    if cov is None or not np.all(np.isfinite(cov)):
        cov = np.diag(_widths(center, None) ** 2)
    cov = np.array(cov, dtype=float)
    scale = np.ones(center.size)
    for i in (2, 3):
        sd = np.sqrt(abs(cov[i, i]))
        if sd > MAX_G_WIDTH:
            scale[i] = MAX_G_WIDTH / sd
    return center, cov * np.outer(scale, scale)


def start_walkers(center, cov, nwalkers, rng: np.random.Generator, logpost=None,
                  max_rounds: int = 100):
    """Walkers from a Gaussian around ``center`` with the LM errors, truncated to valid values.

    Valid: ``T > 0``, ``flux > 0``, ``|g| < 1`` and (if ``logpost`` is given) a finite
    log-posterior.  Invalid draws are redrawn.  The start goes through
    :func:`safe_start` first.
    """
    center, cov = safe_start(center, cov)
    width = _widths(center, cov)
    p0 = np.empty((nwalkers, center.size))
    need = np.ones(nwalkers, dtype=bool)
    for _ in range(max_rounds):
        k = int(need.sum())
        if k == 0:
            break
        draw = center + width * rng.standard_normal((k, center.size))
        ok = _valid(draw)
        if logpost is not None and ok.any():
            lp = np.full(k, -np.inf)
            lp[ok] = logpost(draw[ok])
            ok &= np.isfinite(lp)
        idx = np.flatnonzero(need)[ok]
        p0[idx] = draw[ok]
        need[idx] = False
    if need.any():
        raise FitError("could not place the walkers at valid starting points", value=center)
    return p0


def sample_emcee(logpost, center, cov, rng: np.random.Generator, nwalkers: int = 80,
                 burnin: int = 400, nstep: int = 200, a: float = 2.0,
                 min_acceptance: float = 0.2) -> SampleResult:
    """Affine-invariant ensemble MCMC (emcee's stretch move), the paper's settings by default.

    Parameters
    ----------
    logpost : callable
        Vectorised log-posterior (n, 6) -> (n,); called with each half of the ensemble
        at once (emcee's stretch move updates the two halves in turn).
    center, cov : ndarray
        LM best fit and covariance; the walkers start around it (:func:`start_walkers`).
    rng : numpy.random.Generator
        The only source of randomness: emcee's own generator is seeded from it.
    nwalkers, burnin, nstep, a : int, int, int, float
        80 walkers, 400 burn-in steps, then 200 steps, stretch scale 2 (the paper).
    min_acceptance : float
        Below this mean acceptance rate the result is flagged ``LOW_ACCEPTANCE``.
    """
    import emcee

    p0 = start_walkers(np.asarray(center, float), cov, nwalkers, rng, logpost)
    sampler = emcee.EnsembleSampler(nwalkers, p0.shape[1], logpost, vectorize=True,
                                    moves=emcee.moves.StretchMove(a=a))
    seed = int(rng.integers(0, 2**32 - 1))
    sampler.random_state = np.random.RandomState(seed).get_state()
    state = sampler.run_mcmc(p0, burnin, progress=False) if burnin > 0 else p0
    sampler.reset()
    sampler.run_mcmc(state, nstep, progress=False)
    chain = sampler.get_chain()  # (nstep, nwalkers, ndim)
    acceptance = float(np.mean(sampler.acceptance_fraction))
    return _chain_result(chain, acceptance, nwalkers * (burnin + nstep) + nwalkers,
                         min_acceptance, "emcee",
                         dict(nwalkers=nwalkers, burnin=burnin, nstep=nstep, a=a))


def sample_ensemble(logpost, center, cov, rng: np.random.Generator, nwalkers: int = 80,
                    burnin: int = 400, nstep: int = 200, a: float = 2.0,
                    min_acceptance: float = 0.2) -> SampleResult:
    """The paper's affine-invariant MCMC, compiled: same moves and settings as emcee.

    Goodman & Weare's stretch move on two halves of the ensemble, as in emcee's
    ``StretchMove`` (random halves each step), with the whole chain in one compiled call
    and every random number drawn beforehand from ``rng``.  Draws differ from emcee's
    (different random streams) but sample the same distribution; the tests check both
    against known targets and against each other.

    Parameters
    ----------
    logpost : LogPosterior
        Must be a :class:`~pqrshear.fitting.LogPosterior` (its compiled parts are used).
    center, cov, rng, nwalkers, burnin, nstep, a, min_acceptance
        As for :func:`sample_emcee`.
    """
    from . import _kernels

    if nwalkers % 2 or nwalkers < 4:
        raise PqrshearValueError(f"nwalkers must be even and >= 4, got {nwalkers}",
                                 value=nwalkers)
    like = logpost.like
    p0 = start_walkers(np.asarray(center, float), cov, nwalkers, rng, logpost)
    lp0 = logpost(p0)
    nsteps = burnin + nstep
    perm = np.argsort(rng.random((nsteps, nwalkers)), axis=1)
    partner = rng.random((nsteps, nwalkers))
    uz = rng.random((nsteps, nwalkers))
    uacc = rng.random((nsteps, nwalkers))
    chain = np.empty((nstep, nwalkers, p0.shape[1]))
    chain_lp = np.empty((nstep, nwalkers))
    walkers = np.ascontiguousarray(p0)
    accepted = _kernels.stretch_ensemble(walkers, lp0, like.table, like._psf, like.layout,
                                         logpost._ptable, float(a), burnin, perm, partner,
                                         uz, uacc, chain, chain_lp)
    nlike = nwalkers * nsteps + nwalkers
    logpost.ncalls += nwalkers * nsteps
    acceptance = accepted / (nwalkers * nstep) if nstep else np.nan
    return _chain_result(chain, acceptance, nlike, min_acceptance, "ensemble",
                         dict(nwalkers=nwalkers, burnin=burnin, nstep=nstep, a=a))


def _chain_result(chain, acceptance, nlike, min_acceptance, name, diagnostics):
    """SampleResult of an ensemble chain (nstep, nwalkers, ndim)."""
    import emcee

    # 200 steps are shorter than emcee's 50 tau rule: the estimate is a rough guide
    emcee_log = logging.getLogger("emcee")
    level = emcee_log.level
    emcee_log.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tau_g = float(np.max(emcee.autocorr.integrated_time(chain[:, :, 2:4], quiet=True)))
    except Exception:  # too short a chain for any estimate
        tau_g = np.nan
    finally:
        emcee_log.setLevel(level)
    samples = chain.reshape(-1, chain.shape[2])
    n = samples.shape[0]
    ess = n / tau_g if np.isfinite(tau_g) and tau_g > 1 else float(n)
    flags = F.LOW_ACCEPTANCE if acceptance < min_acceptance else 0
    return SampleResult(samples=samples, weights=np.ones(n), ess=ess, nlike=nlike,
                        flags=flags, sampler=name,
                        diagnostics=dict(acceptance=acceptance, tau_g=tau_g, **diagnostics))


#: importance-sampler proposal targets (``fit.isample.target``)
TARGETS = ("likelihood", "posterior")


def check_target(target, prior) -> None:
    """Raise :class:`~pqrshear.errors.PqrshearValueError` unless ``target`` is one of
    :data:`TARGETS` and, for ``"posterior"``, ``prior`` has a shape prior."""
    if isinstance(target, bool) or target not in TARGETS:
        raise UnknownChoiceError(f"target must be one of {TARGETS}, got {target!r}",
                                 value=target, known=TARGETS)
    if target == "posterior" and getattr(prior, "shape", None) is None:
        raise PqrshearValueError("the importance sampler's target 'posterior' needs "
                                 "prior=JointPrior with a shape prior "
                                 "(JointPrior(shape=...))", value=prior)


def sample_importance(logpost, center, cov, rng: np.random.Generator, n_samples: int = 1000,
                      df: float = 4.0, scale: float = 1.2, defensive: float = 0.1,
                      defensive_broad: float = 0.5, min_ess_frac: float = 0.3,
                      max_iter: int = 2, low_ess: float = 50.0,
                      shuffle: bool = True,
                      boundary_width: float | None = BOUNDARY_G_WIDTH,
                      target: str = "likelihood", prior=None) -> SampleResult:
    """Importance sampling from a multivariate Student-t proposal around the LM fit.

    The proposal has ``df`` degrees of freedom, centre ``center`` and scale matrix
    ``scale^2 cov`` (heavier tails than the Gaussian), after :func:`safe_start`, mixed
    with a defensive component uniform in g over the unit disk (see
    :class:`_DefensiveProposal`) of weight ``defensive``, or ``defensive_broad`` when the
    LM shape errors exceed 0.5 or the LM shape sits at ``|g| > 0.9`` (the fit at the
    boundary: the posterior in g is broad).
    If the effective sample size falls below ``min_ess_frac * n_samples``, the proposal is
    rebuilt once from the weighted mean and covariance of the samples and a fresh set is
    drawn (``max_iter = 2`` proposals at most).

    ``shuffle`` (the default): the samples in a random order (module notes).

    ``boundary_width``: the proposal's g block where the LM shape sits at the boundary
    (module notes, "The boundary"); ``None`` keeps the LM covariance, as in the campaigns
    committed before this option.  ``target="posterior"`` aims the proposals at where P,
    Q and R get their weight (module notes, "The posterior target").
    ``"likelihood"`` (the default here, since it needs no prior; the configuration's
    default, ``fit.isample.target``, is ``"posterior"``): the proposals aim at the
    likelihood times the non-shape priors, as in the campaigns committed before the
    option.

    Parameters
    ----------
    target : {"likelihood", "posterior"}
        What the proposals aim at (above).
    prior : JointPrior, optional
        Needed by ``target="posterior"``: its shape prior, and its non-shape priors for
        the first proposal.

    Returns
    -------
    SampleResult
        Weights ``exp(ln posterior - ln proposal)`` scaled to a maximum of one; flagged
        ``LOW_ESS`` if the final effective sample size is below ``low_ess``.  With
        ``target="posterior"``, ``diagnostics["ess_posterior"]`` is the effective sample
        size of the weights times the shape prior, ``LOW_ESS`` is set when it (not the
        plain size: the likelihood's tails, where the shape prior is small, get few
        samples by design) is below ``low_ess``, and ``diagnostics["ess_history"]`` has it
        for each pilot drawn, the first set and the whole.  Samples whose log posterior
        is NaN at a valid point (a failure of the model's evaluation) get no weight; they
        are counted in ``diagnostics["n_nan"]``, over every set drawn (pilots and sets
        drawn again included), and flag the result ``NONFINITE``.
    """
    _check_importance_args(boundary_width, target, prior, max_iter, n_samples)
    center = np.asarray(center, dtype=float)
    prop_center, prop_cov, alpha, broad = _first_proposal(
        center, cov, scale, defensive, defensive_broad, boundary_width)
    # NaN log posteriors at valid points, in every set drawn (pilots and redrawn sets too)
    n_nan = [0]

    def counted(x):
        lp = logpost(x)
        n_nan[0] += int(np.count_nonzero(np.isnan(lp)))
        return lp

    if target == "posterior":
        x, logw, nlike, history = _sample_posterior_target(
            counted, prop_center, prop_cov, alpha, broad, rng, n_samples, df, scale,
            defensive, prior, max_iter)
        w = _normalised_weights(logw)
        history.append(effective_sample_size(w * prior.shape.density(x[:, 2], x[:, 3])))
        return _importance_result(x, w, effective_sample_size(w), nlike, low_ess, shuffle,
                                  rng, history, df, scale, alpha, ess_posterior=history[-1],
                                  n_nan=n_nan[0])
    got = _sample_likelihood_target(counted, prop_center, prop_cov, alpha, rng, n_samples, df,
                                    scale, min_ess_frac, max_iter)
    x, w, ess, nlike, history = got
    if x is None:  # every proposal gave zero weight
        return _failed(center.size, nlike, history, n_nan[0])
    return _importance_result(x, w, ess, nlike, low_ess, shuffle, rng, history, df, scale,
                              alpha, n_nan=n_nan[0])


def _check_importance_args(boundary_width, target, prior, max_iter, n_samples) -> None:
    if boundary_width is not None and not 0.0 < boundary_width <= 1.0:
        raise PqrshearValueError(f"boundary_width must be in (0, 1] or None, got "
                                 f"{boundary_width!r}", value=boundary_width)
    check_target(target, prior)
    if not (isinstance(max_iter, (int, np.integer)) and max_iter >= 1):
        raise PqrshearValueError(f"max_iter must be an integer >= 1, got {max_iter!r}",
                                 value=max_iter)
    if target == "posterior" and n_samples < 2:
        raise PqrshearValueError(f"target='posterior' needs n_samples >= 2 (two sets), got "
                                 f"{n_samples!r}", value=n_samples)


def _first_proposal(center, cov, scale, defensive, defensive_broad, boundary_width):
    """``(centre, covariance, defensive weight, broad)`` of the first proposal (module
    notes of :func:`sample_importance`: the LM fit made safe, the boundary's g block)."""
    g_err = np.sqrt(np.abs(np.diag(cov))[2:4]) if cov is not None else np.full(2, np.inf)
    at_edge = np.hypot(center[2], center[3]) > MAX_START_G
    broad = not np.all(np.isfinite(g_err)) or np.any(g_err > MAX_G_WIDTH) or at_edge
    alpha = defensive_broad if broad else defensive
    prop_center, prop_cov = safe_start(center, cov)
    if boundary_width is not None and at_edge:
        prop_cov[2:4, :] = 0.0
        prop_cov[:, 2:4] = 0.0
        prop_cov[2, 2] = prop_cov[3, 3] = boundary_width**2
    return prop_center, prop_cov * scale**2, alpha, broad


def _sample_likelihood_target(logpost, prop_center, prop_cov, alpha, rng, n_samples, df,
                              scale, min_ess_frac, max_iter):
    """Up to ``max_iter`` proposals, each refitted to the last one's weighted samples until
    the ESS reaches ``min_ess_frac * n_samples``: ``(x, w, ess, nlike, history)``, ``x``
    None when every proposal gave zero weight."""
    nlike = 0
    history = []
    for it in range(max_iter):
        proposal = _DefensiveProposal(prop_center, prop_cov, df, alpha)
        x, lp, n_ok = _draw_and_evaluate(proposal, n_samples, rng, logpost)
        nlike += n_ok
        w = _normalised_weights(lp - proposal.log_density(x))
        if not w.sum() > 0:
            history.append(0.0)
            continue
        ess = effective_sample_size(w)
        history.append(ess)
        if ess >= min_ess_frac * n_samples or it == max_iter - 1:
            return x, w, ess, nlike, history
        prop_center, prop_cov = _weighted_moments(x, w)
        prop_cov = prop_cov * scale**2
    return None, None, 0.0, nlike, history


def _nan_flag(n_nan) -> int:
    # a log posterior that is NaN at a valid point is a failure of the model's evaluation,
    # not a point of no probability: its sample gets no weight, and the object is flagged
    # NONFINITE (recorded, not dropped) with the count in the diagnostics
    return F.NONFINITE if n_nan else 0


def _failed(ndim, nlike, history, n_nan=0) -> SampleResult:
    """The result when every sample has zero weight."""
    return SampleResult(samples=np.full((1, ndim), np.nan), weights=np.zeros(1), ess=0.0,
                        nlike=nlike, flags=F.SAMPLER_FAILED | F.LOW_ESS | _nan_flag(n_nan),
                        sampler="isample", diagnostics=dict(ess_history=history, n_nan=n_nan))


def _importance_result(x, w, ess, nlike, low_ess, shuffle, rng, history, df, scale, alpha,
                       ess_posterior=None, n_nan=0):
    if not w.sum() > 0:
        return _failed(x.shape[1], nlike, history, n_nan)
    # P, Q, R rest on the weights times the shape prior: with the posterior target that
    # size is what counts (the likelihood's tails, where the shape prior is small, get few
    # samples by design)
    flags = F.LOW_ESS if (ess if ess_posterior is None else ess_posterior) < low_ess else 0
    flags |= _nan_flag(n_nan)
    extra = {} if ess_posterior is None else {"ess_posterior": ess_posterior}
    if shuffle:
        order = rng.permutation(x.shape[0])
        x, w = x[order], w[order]
    return SampleResult(samples=x, weights=w, ess=ess, nlike=nlike, flags=flags,
                        sampler="isample",
                        diagnostics=dict(ess_history=history, iterations=len(history),
                                         df=df, scale=scale, defensive=alpha, n_nan=n_nan,
                                         **extra))
