"""Importance-sampling proposals and the posterior target's two sets.

Internal to :mod:`pqrshear.fitting`: :func:`~pqrshear.fitting.sample_importance` draws
from these.  Every proposal is a normalised density (``draw`` and ``log_density``), so
that the weights ``L p / q`` of a set are unbiased.
"""

from __future__ import annotations

import functools

import numpy as np

from ..priors.nonshape import FlatPrior


def _valid(pars):
    return ((pars[:, 2] ** 2 + pars[:, 3] ** 2 < 1.0) & (pars[:, 4] > 0)
            & np.all(pars[:, 5:] > 0, axis=1) & np.all(np.isfinite(pars), axis=1))


def _widths(center, cov):
    err = np.sqrt(np.abs(np.diag(cov))) if cov is not None else np.full(center.size, np.nan)
    fallback = np.concatenate([[0.1, 0.1, 0.05, 0.05], 0.1 * np.abs(center[4:]) + 1e-3])
    return np.where(np.isfinite(err) & (err > 0), err, fallback)


def _regularised_cholesky(cov, center):
    cov = np.array(cov, dtype=float)
    if not np.all(np.isfinite(cov)):
        cov = np.diag(_widths(center, None) ** 2)
    cov = 0.5 * (cov + cov.T)
    vals, vecs = np.linalg.eigh(cov)
    floor = 1e-12 * max(vals.max(), 1e-300)
    vals = np.clip(vals, floor, None)
    return vecs * np.sqrt(vals), vals


def _others(ndim):
    """The indices of the parameters other than g: v, u, T and the flux(es)."""
    return np.r_[0, 1, 4:ndim]


class _DefensiveProposal:
    """Student-t around the LM fit, mixed with a component uniform in g on the unit disk.

    ``q = (1 - alpha) t_d(x; mu, S) + alpha t_{d-2}(x_other; mu_other, S_other) / pi``,
    with ``x_other = (v, u, T, flux ..)`` (``d = 6`` with one flux).  The second,
    "defensive" component (Hesterberg 1995) bounds the weights wherever the posterior in g
    is broader than the t: at low S/N the maximum-likelihood shape often sits at
    ``|g| -> 1`` with meaningless errors while the posterior spreads over much of the disk.
    Both components are normalised densities.
    """

    def __init__(self, center, cov, df, alpha):
        self.center = np.asarray(center, dtype=float)
        self.ndim = d = self.center.size
        self.others = _others(d)
        self.df = float(df)
        self.alpha = float(alpha)
        chol, vals = _regularised_cholesky(cov, self.center)
        self.chol = chol
        self.inv_chol = (chol / vals).T  # = Lambda^-1/2 V^T for chol = V Lambda^1/2
        self.log_norm = self._t_log_norm(d, 0.5 * np.sum(np.log(vals)))
        o = self.others
        sub = np.asarray(cov, dtype=float)[np.ix_(o, o)] \
            if np.all(np.isfinite(cov)) else chol[o] @ chol[o].T
        sub_chol, sub_vals = _regularised_cholesky(sub, self.center[o])
        self.sub_chol = sub_chol
        self.sub_inv_chol = (sub_chol / sub_vals).T
        self.sub_log_norm = (self._t_log_norm(d - 2, 0.5 * np.sum(np.log(sub_vals)))
                             - np.log(np.pi))

    def _t_log_norm(self, d, half_log_det):
        from math import lgamma, log, pi

        nu = self.df
        return lgamma(0.5 * (nu + d)) - lgamma(0.5 * nu) - 0.5 * d * log(nu * pi) - half_log_det

    def draw(self, n, rng):
        d, o = self.ndim, self.others
        x = np.empty((n, d))
        n_def = int(rng.binomial(n, self.alpha)) if self.alpha > 0 else 0
        z = rng.standard_normal((n - n_def, d)) / np.sqrt(
            rng.chisquare(self.df, n - n_def) / self.df)[:, None]
        x[: n - n_def] = self.center + z @ self.chol.T
        if n_def:
            zo = rng.standard_normal((n_def, d - 2)) / np.sqrt(
                rng.chisquare(self.df, n_def) / self.df)[:, None]
            xo = self.center[o] + zo @ self.sub_chol.T
            r = np.sqrt(rng.random(n_def))
            phi = 2 * np.pi * rng.random(n_def)
            x[n - n_def:, o] = xo
            x[n - n_def:, 2] = r * np.cos(phi)
            x[n - n_def:, 3] = r * np.sin(phi)
        return x

    def log_density(self, x):
        y = (x - self.center) @ self.inv_chol.T
        lq = self.log_norm - 0.5 * (self.df + self.ndim) * np.log1p(
            np.einsum("ij,ij->i", y, y) / self.df)
        if self.alpha <= 0:
            return lq
        o = self.others
        yo = (x[:, o] - self.center[o]) @ self.sub_inv_chol.T
        lq2 = self.sub_log_norm - 0.5 * (self.df + self.ndim - 2) * np.log1p(
            np.einsum("ij,ij->i", yo, yo) / self.df)
        lq2 = np.where(x[:, 2] ** 2 + x[:, 3] ** 2 < 1.0, lq2, -np.inf)
        return np.logaddexp(np.log1p(-self.alpha) + lq, np.log(self.alpha) + lq2)


@functools.lru_cache(maxsize=16)
def _shape_variances(shape):
    """A shape prior's second moments of g1 and g2, on a polar grid of the disk (midpoints;
    once per prior: the priors are hashable)."""
    r = (np.arange(128) + 0.5) / 128
    phi = (np.arange(64) + 0.5) * (2 * np.pi / 64)
    g1 = np.outer(r, np.cos(phi)).ravel()
    g2 = np.outer(r, np.sin(phi)).ravel()
    dens = shape.density(g1, g2) * np.repeat(r, phi.size)
    return float(dens @ g1**2 / dens.sum()), float(dens @ g2**2 / dens.sum())


class _PriorProposal:
    """The priors themselves as a proposal: centre, T and flux from their priors, g from
    the shape prior (normalised densities; one band, proper priors only)."""

    def __init__(self, prior):
        self.prior = prior

    @staticmethod
    def usable(prior, ndim) -> bool:
        """Whether ``prior`` can be drawn from and has a normalised density."""
        if prior is None or ndim != 6 or prior.shape is None or prior.center is None:
            return False
        for p in (prior.T, prior.flux):
            if p is None:
                return False
            if isinstance(p, FlatPrior) and not (np.isfinite(p.lo) and np.isfinite(p.hi)):
                return False
        return True

    def variances(self):
        """Per-parameter variances of the prior (the shape's per component)."""
        p = self.prior

        def var(q):
            return (q.hi - q.lo) ** 2 / 12.0 if isinstance(q, FlatPrior) else q.sigma**2

        try:
            shape = _shape_variances(p.shape)
        except TypeError:  # a shape prior that cannot be hashed
            shape = _shape_variances.__wrapped__(p.shape)
        return np.array([p.center.sigma**2, p.center.sigma**2, *shape, var(p.T),
                         var(p.flux)])

    def draw(self, n, rng):
        return self.prior.sample(n, rng)

    def log_density(self, x):
        p = self.prior
        with np.errstate(divide="ignore", invalid="ignore"):
            return (p.center.log_density(x[:, 0], x[:, 1]) + p.T.log_density(x[:, 4])
                    + p.flux.log_density(x[:, 5])
                    + p.shape.log_density(x[:, 2], x[:, 3], normalised=True))


class _Mixture:
    """A mixture of proposals with fixed fractions (drawn component by component)."""

    def __init__(self, components, fractions):
        self.components = [c for c, f in zip(components, fractions, strict=True) if f > 0]
        self.fractions = np.array([f for f in fractions if f > 0], dtype=float)
        self.fractions /= self.fractions.sum()

    def draw(self, n, rng):
        counts = rng.multinomial(n, self.fractions)
        return np.vstack([c.draw(int(k), rng)
                          for c, k in zip(self.components, counts, strict=True)])

    def log_density(self, x):
        return np.logaddexp.reduce([np.log(f) + c.log_density(x) for c, f in
                                    zip(self.components, self.fractions, strict=True)], axis=0)


#: the posterior target: the priors' fraction of the first proposal (at the boundary), the
#: weight, in effective samples, of the reference variances in the second's covariance,
#: the first proposal's share of the second (its defensive cover), the pilot's size as a
#: fraction of the samples, and the effective sample size, as a fraction of the pilot,
#: below which the first proposal is replaced
PRIOR_FRACTION = 0.2
PRIOR_SHRINK = 1.0
SECOND_COVER = 0.25
PILOT_FRACTION = 0.2
POOR_FIRST = 0.1


def _draw_and_evaluate(proposal, n, rng, logpost):
    x = proposal.draw(n, rng)
    ok = _valid(x)
    lp = np.full(n, -np.inf)
    if ok.any():
        lp[ok] = logpost(x[ok])
    return x, lp, int(ok.sum())


def _normalised_weights(logw):
    w = np.zeros(logw.size)
    finite = np.isfinite(logw)
    if finite.any():
        w[finite] = np.exp(logw[finite] - logw[finite].max())
    return w


def effective_sample_size(w) -> float:
    """Kish's effective sample size ``(sum w)^2 / sum w^2`` of weights ``w`` (0 if their
    sum is not positive)."""
    total = float(w.sum())
    return total * total / float(np.sum(w * w)) if total > 0 else 0.0


def _weighted_moments(x, w):
    """The weighted mean and covariance of samples ``x`` (weights with a positive sum)."""
    wn = w / w.sum()
    mean = wn @ x
    d = x - mean
    return mean, (d * wn[:, None]).T @ d


def _adapted(x, w, ess, fallback_center, reference):
    """A proposal's centre and covariance (before ``scale``) from weighted samples: their
    moments, shrunk by :data:`PRIOR_SHRINK` effective samples toward ``reference``."""
    if not ess > 0:
        return fallback_center, reference
    center, cov = _weighted_moments(x, w)
    return center, (ess * cov + PRIOR_SHRINK * reference) / (ess + PRIOR_SHRINK)


def _sample_posterior_target(logpost, prop_center, prop_cov, alpha, broad, rng, n_samples,
                             df, scale, defensive, prior, max_iter):
    """Two sets aimed at the posterior with the shape prior (``target="posterior"``): the LM
    proposal (where ``broad``, mixed with the priors and first tried on a pilot set that
    is never kept, and replaced by a Student-t at the pilot's adapted moments where the
    pilot's effective sample size is below :data:`POOR_FIRST` of its size; up to
    ``max_iter - 1`` pilots); then a mixture of a Student-t adapted to the first set and
    the first set's proposal; each set weighted by its own proposal.  Returns the
    samples, their log-weights ``ln L p - ln q`` (not rescaled), the likelihood calls
    and the pilots' and the first set's effective sample sizes times the shape prior."""
    first = _DefensiveProposal(prop_center, prop_cov, df, alpha)
    # the adapted proposals' covariances are shrunk toward this diagonal: the first's
    # variances, capped at the priors' where they are known
    reference = np.diag(prop_cov).copy() / scale**2
    if _PriorProposal.usable(prior, prop_center.size):
        priors = _PriorProposal(prior)
        reference = np.minimum(reference, priors.variances())
        if broad:
            first = _Mixture([first, priors], [1.0 - PRIOR_FRACTION, PRIOR_FRACTION])
    reference = np.diag(reference)

    def draw(proposal, n):
        x, lp, n_ok = _draw_and_evaluate(proposal, n, rng, logpost)
        lq = proposal.log_density(x)
        wp = _normalised_weights(lp - lq + prior.shape.log_density(x[:, 2], x[:, 3]))
        return x, lp - lq, n_ok, wp, effective_sample_size(wp)

    nlike, history = 0, []
    # the pilot decides whether the LM proposal is kept.  It is never kept itself: a set
    # kept or dropped on its own weights is biased (kept sets lack the large weights that
    # make the effective sample size small), while the sets drawn after the pilot are
    # unbiased given it
    # (only where the LM fit is at the boundary or its shape errors are large, a choice
    # made before any sample is drawn)
    n_pilot = max(2, int(round(PILOT_FRACTION * n_samples)))
    for _ in range(max_iter - 1 if broad else 0):
        xp, _, n_ok, wp, ess_p = draw(first, n_pilot)
        nlike += n_ok
        history.append(ess_p)
        if ess_p >= POOR_FIRST * n_pilot:
            break
        center, cov = _adapted(xp, wp, ess_p, prop_center, reference)
        first = _DefensiveProposal(center, cov * scale**2, df, alpha)
    n1 = n_samples // 2
    x1, logw1, n_ok, w1, ess1 = draw(first, n1)
    nlike += n_ok
    history.append(ess1)
    center, cov = _adapted(x1, w1, ess1, prop_center, reference)
    # the first proposal is part of the second, so that no second-set weight exceeds
    # 1 / SECOND_COVER times what the first proposal would give it (an adapted t that is
    # too narrow otherwise gives a few samples all the weight).  Given the first set the
    # mixture is fixed, so its weights stay unbiased
    second = _Mixture([_DefensiveProposal(center, cov * scale**2, df, defensive), first],
                      [1.0 - SECOND_COVER, SECOND_COVER])
    x2, logw2, n_ok, _, _ = draw(second, n_samples - n1)
    nlike += n_ok
    # each set weighted by its own proposal: the second depends on the first set, so
    # weighting the first set by a mixture that includes the second would bias it (at
    # order 1/n)
    return np.vstack([x1, x2]), np.concatenate([logw1, logw2]), nlike, history
