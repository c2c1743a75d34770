"""Tests of the BA14 estimator: per-galaxy terms, ensemble, iteration, resampling, m and c.

Measured by these tests (seeds fixed; reproduce by printing inside them):

- Noiseless ring test expanded about zero shear, 40,000 ring pairs from P0, shears
  0.01 ... 0.10 on g1: ``Delta g/g = a g^2 + b g^4`` with a = 1.8444 +- 0.0028 and
  b = 3.283 +- 0.007 (delete-a-group jackknife over pairs, 50 groups, refitting in each).
  The population value (quadrature over P0) is a = 1.8460, b = 3.284; a pure quadratic fit
  over the same range gives 1.872 (the paper's "1.9").  Delta g/g = 1.194e-2 at 0.08
  (FACTS: 1.2e-2).
- Expanding about the true shear: |m| ~ 1e-16, because the two members of a ring pair
  have exactly opposite scores at the truth.  Iterating from zero at 0.08: steps 8.1e-2,
  9.6e-4, 2.2e-7 (quadratic convergence), so 3 expansions reach tol 1e-6 and leave an
  error of ~1e-14.
- Noisy toy (likelihood width 0.1, 40,000 galaxies x 100 samples, jackknife-corrected
  terms, iterated from zero in 3 expansions): m = (9.2 +- 8.3)e-4, c2 = (-3.8 +- 6.0)e-5.
  The naive mean of the likelihood-sample means over valid shapes (|g| < 1) has
  m = (-1.10 +- 0.12)e-3; the mean of the unconstrained noisy shapes has
  m = (0.7 +- 4.0)e-6: with noise additive in g the naive mean is biased only by the
  |g| < 1 boundary.
- 60 repeats of 1,000 noisy ring pairs: jackknife error / scatter of the repeats = 1.09,
  0.87 (g1, g2); bootstrap 1.08, 0.88; the formal C gives 2.7, 2.2.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pqrshear.errors import PqrshearValueError, ShapeRangeError
from pqrshear.estimate import (
    GalaxyPQR,
    PQRSums,
    bias_linear,
    bias_single,
    bootstrap_shear,
    ensemble_sums,
    galaxy_pqr,
    iterate_shear,
    jackknife_shear,
    jackknife_sums,
    keep_mask,
    mean_ml_shape,
    mean_sample_means,
    pqr_terms,
    shear_from_pqr,
)
from pqrshear.priors import BAPrior
from pqrshear.shapes import shear_shape

PRIOR = BAPrior(0.3)
SHEAR = np.array([0.08, 0.0])


def ring_pairs(n_pairs, rng):
    """Intrinsic shapes of ring pairs (g, -g), interleaved; galaxy 2k, 2k+1 have id k."""
    a1, a2 = PRIOR.sample(n_pairs, rng)
    return (np.stack([a1, -a1], 1).ravel(), np.stack([a2, -a2], 1).ravel(),
            np.repeat(np.arange(n_pairs), 2))


def noisy_rings(n_units, n_samp, noise, shear, rng):
    """Shape-only toy with its noise mirrored: units of 8 galaxies.

    Each unit: a 4-fold ring (g, i g, -g, -i g: rotations by 0, 45, 90, 135 degrees),
    sheared, and each member observed twice with mirrored noise, d = g +- e.  The
    likelihood of each observation is the Gaussian of width ``noise`` around d, sampled
    with mirrored draws too (d + z and its partner -(e + z) about g).  The mirroring
    cancels every odd order of the noise in the unit sums (a variance reduction that keeps
    the even orders, where noise bias lives).  Returns observed d, samples, unit ids.
    """
    a1, a2 = PRIOR.sample(n_units, rng)
    g1, g2 = shear_shape(np.stack([a1, -a2, -a1, a2], 1).ravel(),
                         np.stack([a2, a1, -a2, -a1], 1).ravel(), *shear)
    e1 = noise * rng.normal(size=g1.size)
    e2 = noise * rng.normal(size=g1.size)
    z1 = noise * rng.normal(size=(g1.size, n_samp))
    z2 = noise * rng.normal(size=(g1.size, n_samp))
    d1 = np.stack([g1 + e1, g1 - e1], 1).ravel()
    d2 = np.stack([g2 + e2, g2 - e2], 1).ravel()
    s1 = np.stack([(g1 + e1)[:, None] + z1, (g1 - e1)[:, None] - z1], 1).reshape(-1, n_samp)
    s2 = np.stack([(g2 + e2)[:, None] + z2, (g2 - e2)[:, None] - z2], 1).reshape(-1, n_samp)
    return d1, d2, s1, s2, np.repeat(np.arange(n_units), 8)


def noisy_pairs(n_pairs, n_samp, noise, shear, rng):
    """Plain ring pairs with independent noise and likelihood samples."""
    g01, g02, ids = ring_pairs(n_pairs, rng)
    g1, g2 = shear_shape(g01, g02, *shear)
    d1 = g1 + noise * rng.normal(size=g1.size)
    d2 = g2 + noise * rng.normal(size=g1.size)
    s1 = d1[:, None] + noise * rng.normal(size=(g1.size, n_samp))
    s2 = d2[:, None] + noise * rng.normal(size=(g1.size, n_samp))
    return s1, s2, ids


# ---------------------------------------------------------------- noiseless ring tests


def test_noiseless_ring_quadratic_bias_about_zero():
    rng = np.random.default_rng(41)
    g01, g02, ids = ring_pairs(40000, rng)
    shears = np.linspace(0.01, 0.10, 10)
    est, reps = [], []
    for st in shears:
        g1, g2 = shear_shape(g01, g02, st, 0.0)
        jk = jackknife_shear(PRIOR.pqr(g1, g2), ids, n_groups=50)  # tuple: expanded at 0
        est.append(jk.shear[0])
        reps.append(jk.replicates[:, 0])
    est, reps = np.array(est), np.array(reps)

    def fit(values):
        A = np.stack([shears**2, shears**4], 1)
        return np.linalg.lstsq(A, values / shears - 1.0, rcond=None)[0]

    a, b = fit(est)
    rep_fits = np.array([fit(reps[:, k]) for k in range(reps.shape[1])])
    k = rep_fits.shape[0]
    a_err = math.sqrt((k - 1) / k * np.sum((rep_fits[:, 0] - rep_fits[:, 0].mean()) ** 2))
    assert a_err < 0.01
    # population value from quadrature over P0 (see module docstring): a = 1.8460
    assert abs(a - 1.8460) < 4 * a_err
    assert 1.80 < a < 1.90  # FACTS: about 1.85 (the paper: "1.9")
    assert 2.5 < b < 4.0
    frac_008 = est[7] / shears[7] - 1.0
    assert frac_008 == pytest.approx(1.2e-2, rel=0.03)  # FACTS: 1.2e-2 at g = 0.08
    # negative control: this is a real bias, far outside the errors of the estimate
    assert frac_008 > 50 * a_err * shears[7] ** 2


def test_noiseless_ring_expanded_about_truth_is_unbiased():
    rng = np.random.default_rng(42)
    g01, g02, ids = ring_pairs(20000, rng)
    shear = np.array([0.06, -0.05])
    g1, g2 = shear_shape(g01, g02, *shear)
    est, _ = shear_from_pqr(*PRIOR.pqr(g1, g2, *shear), expand=shear, pair_ids=ids)
    m = est / shear - 1.0
    assert np.all(np.abs(m) < 1e-6)
    # negative control: the same check fails for the expansion about zero
    est0, _ = shear_from_pqr(*PRIOR.pqr(g1, g2), pair_ids=ids)
    assert np.all(np.abs(est0 / shear - 1.0) > 1e-3)


def test_iteration_from_zero_converges_in_three_steps():
    rng = np.random.default_rng(43)
    g01, g02, ids = ring_pairs(20000, rng)
    g1, g2 = shear_shape(g01, g02, *SHEAR)
    calls = []

    def pqr_at(s0):
        calls.append(s0)
        return PRIOR.pqr(g1, g2, *s0)

    res = iterate_shear(pqr_at, tol=1e-6, pair_ids=ids)
    assert res.converged and res.n_iter <= 3 and len(calls) == res.n_iter
    # convergence is quadratic: steps 8.1e-2, 9.6e-4, 2.2e-7, then the error is ~1e-14
    assert np.all(np.abs(res.shear - SHEAR) < 1e-9 * SHEAR[0])
    assert res.history.shape == (res.n_iter + 1, 2)
    np.testing.assert_array_equal(res.history[0], [0.0, 0.0])
    assert res.sums.n_used == g1.size and res.sums.n_dropped == 0
    # a single step is not enough: the first estimate carries the 1.85 g^2 bias
    assert abs(res.history[1][0] / SHEAR[0] - 1.0) > 1e-2
    # max_iter reached is reported, not hidden
    short = iterate_shear(pqr_at, tol=1e-6, max_iter=1, pair_ids=ids)
    assert not short.converged and short.n_iter == 1 and "not converged" in short.message


# ---------------------------------------------------------------- noisy shape-only toy


def test_noisy_toy_recovers_shear_and_naive_mean_is_biased():
    rng = np.random.default_rng(51)
    d1, d2, s1, s2, ids = noisy_rings(5000, 100, 0.1, SHEAR, rng)
    last = {}

    def pqr_at(s0):
        last["gal"] = galaxy_pqr(PRIOR, s1, s2, expand=s0, correction="jackknife")
        return last["gal"]

    res = iterate_shear(pqr_at, tol=1e-6, pair_ids=ids)
    assert res.converged and res.n_iter <= 4
    jk = jackknife_shear(last["gal"], ids)
    bias = bias_single(res.shear, SHEAR, jk.cov)
    assert bias.m_err[0] <= 1e-3
    assert abs(bias.m[0]) < 3 * bias.m_err[0]
    assert abs(bias.c[1]) < 3 * bias.c_err[1]
    assert res.sums.n_dropped == jk.n_dropped

    # naive: mean of each galaxy's sample mean over valid shapes (|g| < 1, as any sampler
    # of the shape gives); the boundary shrinks high-|g| galaxies, so m < 0
    inside = (s1**2 + s2**2 < 1.0).astype(float)
    naive = mean_sample_means(s1, s2, weights=inside, pair_ids=ids)
    m_naive = naive.shear[0] / SHEAR[0] - 1.0
    m_naive_err = naive.err[0] / SHEAR[0]
    assert m_naive < -5 * m_naive_err  # the statistical check above fails for it
    # control: with additive noise the unconstrained observed shapes are unbiased
    plain = mean_ml_shape(d1, d2, ids)
    assert abs(plain.shear[0] / SHEAR[0] - 1.0) < 3 * plain.err[0] / SHEAR[0] + 1e-6


def test_jackknife_errors_match_scatter_of_repeats():
    shear = np.array([0.05, -0.03])
    m, jk_err, boot_err, formal_err = [], [], [], []
    for seed in range(60):
        rng = np.random.default_rng(1000 + seed)
        s1, s2, ids = noisy_pairs(1000, 10, 0.1, shear, rng)
        gal = galaxy_pqr(PRIOR, s1, s2, expand=shear)
        jk = jackknife_shear(gal, ids)
        boot = bootstrap_shear(gal, rng, ids, n_boot=100)
        m.append(jk.shear)
        jk_err.append(jk.err)
        boot_err.append(boot.err)
        formal_err.append(np.sqrt(np.diag(PQRSums.from_galaxies(gal, ids).shear()[1])))
    scatter = np.std(m, axis=0, ddof=1)
    # with 60 repeats the scatter is known to 9 %: accept ratios in [0.7, 1.4] (>3 sigma)
    for err in (jk_err, boot_err):
        ratio = np.mean(err, axis=0) / scatter
        assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio
    # negative control: the formal C ignores the ring cancellation and fails the check
    ratio_formal = np.mean(formal_err, axis=0) / scatter
    assert np.all(ratio_formal > 1.4), ratio_formal


def test_jackknife_removes_finite_sample_ratio_bias():
    """Per-galaxy jackknife against the O(1/n) bias of Q/P, on common data.

    Subsets of 30 samples from a pool of 300 per galaxy (likelihood width 0.3): the mean m
    over the subsets minus m of the whole (corrected) pool is the ratio bias, with the
    noise linear in the samples cancelled.  Measured here: -2.7e-2 +- 3.7e-3 plain,
    -1.7e-3 +- 3.5e-3 corrected (the benchmark, with more galaxies: 50 samples -1.7e-2 and
    -2.5e-3, 200 samples -5.1e-3 and -6.7e-4).
    """
    rng = np.random.default_rng(61)
    n_pool, n = 300, 30
    s1, s2, ids = noisy_pairs(6000, n_pool, 0.3, SHEAR, rng)
    gals = {"ref": galaxy_pqr(PRIOR, s1, s2, expand=SHEAR, correction="jackknife")}
    for k in range(n_pool // n):
        cols = slice(k * n, (k + 1) * n)
        for corr in (None, "jackknife", "delta"):
            gals[corr, k] = galaxy_pqr(PRIOR, s1[:, cols], s2[:, cols], expand=SHEAR,
                                       correction=corr)
    # the same galaxies must enter every estimate (P <= 0 in some subsample drops a pair)
    usable = np.all([g.usable for g in gals.values()], axis=0)
    keep = keep_mask(usable, ids)
    assert keep.mean() > 0.98
    n_groups = 40
    group = ids[keep] * n_groups // (ids.max() + 1)
    per_group = {}
    for key, g in gals.items():
        flat = np.concatenate([g.qp[keep], g.curv[keep].reshape(-1, 4)], axis=1)
        per_group[key] = np.zeros((n_groups, 6))
        np.add.at(per_group[key], group, flat)

    def m_of(t):
        return np.linalg.solve(t[2:].reshape(2, 2), t[:2])[0] / SHEAR[0]  # s0 cancels

    def stats(drop=None):
        tot = {key: v.sum(0) - (0 if drop is None else v[drop]) for key, v in per_group.items()}
        ref = m_of(tot["ref"])
        b = [np.mean([m_of(tot[corr, k]) for k in range(n_pool // n)]) - ref
             for corr in (None, "jackknife", "delta")]
        return np.array([b[0], b[1], b[1] - b[0], b[2], b[2] - b[0]])

    (b_plain, b_jk, gain, b_delta, gain_delta) = stats()
    dels = np.array([stats(j) for j in range(n_groups)])
    e_plain, e_jk, e_gain, e_delta, e_gain_delta = np.sqrt(
        (n_groups - 1) / n_groups * np.sum((dels - dels.mean(0)) ** 2, axis=0))
    assert b_plain < -4 * e_plain  # the plain estimate fails: negative control
    assert gain > 4 * e_gain  # the correction removes a significant part ...
    assert abs(b_jk) < 4 * e_jk + 2e-3  # ... leaving at most an O(1/n^2) rest
    # the delta method removes most of it too; at 30 samples its higher orders leave more
    # (measured here: b_delta about a quarter of b_plain)
    assert gain_delta > 4 * e_gain_delta
    assert abs(b_delta) < 4 * e_delta + 0.4 * abs(b_plain)


# ---------------------------------------------------------------- per-galaxy terms


def test_galaxy_pqr_means_and_weights():
    rng = np.random.default_rng(71)
    s1, s2, _ = noisy_pairs(10, 30, 0.2, SHEAR, rng)
    gal = galaxy_pqr(PRIOR, s1, s2, expand=SHEAR)
    P, Q, R = PRIOR.pqr(s1, s2, *SHEAR)
    np.testing.assert_allclose(gal.P, P.mean(1), rtol=1e-14)
    np.testing.assert_allclose(gal.Q, Q.mean(1), rtol=1e-13)
    np.testing.assert_allclose(gal.R, R.mean(1), rtol=1e-13)
    qp, curv, usable = pqr_terms(gal.P, gal.Q, gal.R)
    np.testing.assert_array_equal(gal.qp, qp)
    assert len(gal) == 20 and gal.correction is None
    # integer weights are duplicated samples
    w = rng.integers(1, 4, size=s1.shape).astype(float)
    gw = galaxy_pqr(PRIOR, s1, s2, weights=w, expand=SHEAR)
    for i in range(3):
        d1 = np.repeat(s1[i], w[i].astype(int))
        d2 = np.repeat(s2[i], w[i].astype(int))
        gd = galaxy_pqr(PRIOR, d1, d2, expand=SHEAR)
        np.testing.assert_allclose(gw.P[i], gd.P[0], rtol=1e-13)
        np.testing.assert_allclose(gw.R[i], gd.R[0], rtol=1e-12)
    # unit weights give the unweighted jackknife
    a = galaxy_pqr(PRIOR, s1, s2, expand=SHEAR, correction="jackknife", n_groups=5)
    b = galaxy_pqr(PRIOR, s1, s2, weights=np.ones_like(s1), expand=SHEAR,
                   correction="jackknife", n_groups=5)
    np.testing.assert_allclose(a.qp, b.qp, rtol=1e-12)
    np.testing.assert_allclose(a.curv, b.curv, rtol=1e-12)


def test_delta_correction_is_the_delete_one_jackknife_to_first_order():
    """The delta method's bias of each galaxy's terms against the delete-one jackknife's
    (the same first-order term, estimated otherwise), with weights; and nothing to
    correct for constant samples."""
    rng = np.random.default_rng(73)
    s1, s2, _ = noisy_pairs(500, 400, 0.4, SHEAR, rng)
    w = rng.gamma(2.0, 1.0, size=s1.shape)
    plain, jk, delta = (galaxy_pqr(PRIOR, s1, s2, weights=w, expand=SHEAR, correction=c,
                                   n_groups=400) for c in (None, "jackknife", "delta"))
    ok = plain.usable & jk.usable & delta.usable
    assert ok.mean() > 0.99
    for a, b, c in ((jk.qp, delta.qp, plain.qp), (jk.curv, delta.curv, plain.curv)):
        x = (a - c)[ok].reshape(ok.sum(), -1)
        y = (b - c)[ok].reshape(ok.sum(), -1)
        for j in range(x.shape[1]):
            # measured: correlations 0.63 to 0.97 (the jackknife carries higher orders
            # too), median ratios 0.95 to 0.97; a wrong sign or factor fails both
            assert np.corrcoef(x[:, j], y[:, j])[0, 1] > 0.5
            assert 0.85 < np.median(y[:, j] / x[:, j]) < 1.05
    # no weights is unit weights
    a = galaxy_pqr(PRIOR, s1[:50], s2[:50], expand=SHEAR, correction="delta")
    b = galaxy_pqr(PRIOR, s1[:50], s2[:50], weights=np.ones((50, s1.shape[1])),
                   expand=SHEAR, correction="delta")
    np.testing.assert_allclose(a.qp, b.qp, rtol=1e-12)
    np.testing.assert_allclose(a.curv, b.curv, rtol=1e-12)
    assert not np.allclose(a.curv, galaxy_pqr(PRIOR, s1[:50], s2[:50], expand=SHEAR).curv)
    s1c, s2c = np.full((3, 20), 0.2), np.full((3, 20), -0.1)
    const = galaxy_pqr(PRIOR, s1c, s2c, correction="delta")
    base = galaxy_pqr(PRIOR, s1c, s2c)
    np.testing.assert_allclose(const.qp, base.qp, rtol=1e-12)
    np.testing.assert_allclose(const.curv, base.curv, rtol=1e-12, atol=1e-15)


def test_jackknife_correction_is_exact_for_constant_samples():
    s1 = np.full((3, 20), 0.2)
    s2 = np.full((3, 20), -0.1)
    plain = galaxy_pqr(PRIOR, s1, s2)
    corr = galaxy_pqr(PRIOR, s1, s2, correction="jackknife", n_groups=7)
    np.testing.assert_allclose(corr.qp, plain.qp, rtol=1e-12)
    np.testing.assert_allclose(corr.curv, plain.curv, rtol=1e-12)
    np.testing.assert_array_equal(corr.P, plain.P)


def test_samples_outside_disk_contribute_nothing():
    inside1 = np.array([[0.1, 0.2, -0.3, 0.05]])
    inside2 = np.array([[0.0, 0.1, 0.2, -0.1]])
    with_out1 = np.concatenate([inside1, [[1.2, 0.0]]], axis=1)
    with_out2 = np.concatenate([inside2, [[0.0, -1.0]]], axis=1)
    a = galaxy_pqr(PRIOR, inside1, inside2)
    b = galaxy_pqr(PRIOR, with_out1, with_out2)
    np.testing.assert_allclose(b.P, a.P * 4 / 6, rtol=1e-14)
    np.testing.assert_allclose(b.qp, a.qp, rtol=1e-13)  # the factor cancels in the ratios
    np.testing.assert_allclose(b.curv, a.curv, rtol=1e-13)


# ---------------------------------------------------------------- ensemble sums


def _some_pqr(n, rng, s0=(0.0, 0.0)):
    s1, s2, ids = noisy_pairs(n // 2, 5, 0.1, (0.03, 0.02), rng)
    return galaxy_pqr(PRIOR, s1, s2, expand=s0), ids


def test_partial_sums_combine_exactly_and_round_trip():
    rng = np.random.default_rng(81)
    gal, ids = _some_pqr(3000, rng)
    total = PQRSums.from_galaxies(gal, ids)
    cuts = [0, 700, 1900, 3000]
    parts = [PQRSums.from_terms(gal.qp[a:b], gal.curv[a:b], gal.usable[a:b], gal.expand,
                                ids[a:b]) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    combined = parts[0] + parts[1] + parts[2]
    assert sum(parts).n_used == combined.n_used == total.n_used == 3000
    np.testing.assert_allclose(combined.sum_qp, total.sum_qp, rtol=1e-12)
    np.testing.assert_allclose(combined.sum_curv, total.sum_curv, rtol=1e-12)
    np.testing.assert_allclose(combined.shear()[0], total.shear()[0], rtol=1e-10)
    back = PQRSums.from_dict(json.loads(json.dumps(combined.to_dict())))
    np.testing.assert_array_equal(back.sum_qp, combined.sum_qp)
    np.testing.assert_array_equal(back.sum_curv, combined.sum_curv)
    assert (back.n_used, back.n_dropped) == (combined.n_used, combined.n_dropped)
    diff = combined - parts[2]
    assert diff.n_used == parts[0].n_used + parts[1].n_used
    # the ensemble functions agree with the sums
    shear, cov, sums = shear_from_pqr(gal.P, gal.Q, gal.R, pair_ids=ids, return_sums=True)
    np.testing.assert_allclose(shear, total.shear()[0], rtol=1e-12)
    np.testing.assert_allclose(cov, np.linalg.inv(total.sum_curv), rtol=1e-12)
    assert ensemble_sums(gal.P, gal.Q, gal.R).n_used == 3000
    # jackknife over the parts equals the delete-a-group jackknife with those groups
    jk_parts = jackknife_sums(parts)
    assert jk_parts.n_units == 3
    np.testing.assert_allclose(jk_parts.shear, total.shear()[0], rtol=1e-10)


def test_sums_at_different_expansion_do_not_add():
    a = PQRSums(np.ones(2), np.eye(2), 1, 0, (0.0, 0.0))
    b = PQRSums(np.ones(2), np.eye(2), 1, 0, (0.01, 0.0))
    with pytest.raises(PqrshearValueError):
        a + b
    with pytest.raises(TypeError):
        a + 1.0
    with pytest.raises(PqrshearValueError):
        PQRSums().shear()
    with pytest.raises(PqrshearValueError):
        PQRSums(np.ones(2), np.zeros((2, 2)), 3, 0).shear()
    with pytest.raises(PqrshearValueError):
        PQRSums.from_dict({"sum_qp": [0, 0]})


def test_nonpositive_p_drops_whole_pair():
    rng = np.random.default_rng(82)
    gal, ids = _some_pqr(20, rng)
    P, Q, R = gal.P.copy(), gal.Q.copy(), gal.R.copy()
    P[5] = 0.0  # galaxy 5 belongs to pair 2 (galaxies 4 and 5)
    P[8] = -1.0
    Q[11] = np.nan
    _, _, sums = shear_from_pqr(P, Q, R, pair_ids=ids, return_sums=True)
    assert (sums.n_used, sums.n_dropped) == (14, 6)
    _, _, alone = shear_from_pqr(P, Q, R, return_sums=True)
    assert (alone.n_used, alone.n_dropped) == (17, 3)
    keep = keep_mask(np.isfinite(Q[:, 0]) & (P > 0), ids)
    assert not keep[4] and not keep[9] and keep[6]
    jk = jackknife_shear((P, Q, R), ids)
    assert jk.n_units == 7 and jk.n_dropped == 6


def test_iteration_reports_leaving_the_disk():
    def pqr_at(s0):
        return PQRSums(np.array([5.0, 0.0]), np.eye(2), 10, 0, s0)

    res = iterate_shear(pqr_at)
    assert not res.converged and "unit disk" in res.message
    with pytest.raises(PqrshearValueError):
        iterate_shear(lambda s0: PQRSums(np.ones(2), np.eye(2), 1, 0, (0.5, 0.0)))


# ---------------------------------------------------------------- m and c


def test_bias_single_and_linear():
    b = bias_single([0.0808, 0.0001], [0.08, 0.0], np.diag([0.0008**2, 0.0002**2]))
    assert b.m[0] == pytest.approx(0.01) and b.m_err[0] == pytest.approx(0.01)
    assert math.isnan(b.m[1]) and b.c[1] == pytest.approx(1e-4) and b.c_err[1] == 2e-4
    assert b.m_within(3.0)
    assert not bias_single([0.09, 0.0], [0.08, 0.0], [1e-4, 1e-4]).m_within(3.0)

    true = np.stack([np.linspace(-0.05, 0.05, 7), np.linspace(0.02, 0.08, 7)], 1)
    est = 1.002 * true + np.array([1e-4, -2e-4])
    lin = bias_linear(est, true, errors=np.full_like(est, 1e-5))
    np.testing.assert_allclose(lin.m, [0.002, 0.002], atol=1e-12)
    np.testing.assert_allclose(lin.c, [1e-4, -2e-4], atol=1e-13)
    assert np.all(lin.m_err > 0) and lin.n_shears == 7
    rng = np.random.default_rng(91)
    noisy = est + 1e-5 * rng.normal(size=est.shape)
    unweighted = bias_linear(noisy, true)
    assert np.all(np.abs(unweighted.m - 0.002) < 5 * unweighted.m_err)
    one_comp = bias_linear(est, np.stack([true[:, 0], np.zeros(7)], 1), np.ones_like(est))
    assert math.isnan(one_comp.m[1])


# ---------------------------------------------------------------- bad input


def test_bad_inputs_raise_named_errors():
    rng = np.random.default_rng(99)
    s1, s2, ids = noisy_pairs(4, 10, 0.1, SHEAR, rng)
    with pytest.raises(ShapeRangeError):
        galaxy_pqr(PRIOR, s1, s2, expand=(1.0, 0.0))
    with pytest.raises(ShapeRangeError):
        iterate_shear(lambda s0: PRIOR.pqr(s1[:, 0], s2[:, 0], *s0), start=(0.9, 0.9))
    with pytest.raises(PqrshearValueError):
        galaxy_pqr(PRIOR, s1, s2[:, :5])
    with pytest.raises(PqrshearValueError):
        galaxy_pqr(PRIOR, s1, s2, correction="bootstrap")
    with pytest.raises(PqrshearValueError):
        galaxy_pqr(PRIOR, s1, s2, correction="jackknife", n_groups=11)
    with pytest.raises(PqrshearValueError):
        galaxy_pqr(PRIOR, s1, s2, weights=-np.ones_like(s1))
    with pytest.raises(PqrshearValueError):
        galaxy_pqr("BA", s1, s2)
    with pytest.raises(PqrshearValueError):
        shear_from_pqr(np.ones(3), np.ones((3, 2)), np.ones((2, 2, 2)))
    with pytest.raises(PqrshearValueError):
        shear_from_pqr(np.ones(3), np.ones((3, 2)), np.ones((3, 2, 2)), pair_ids=[0, 1])
    with pytest.raises(PqrshearValueError):
        shear_from_pqr(np.ones(3), np.ones((3, 2)), np.ones((3, 2, 2)), expand=(0.1,))
    gal = galaxy_pqr(PRIOR, s1, s2, expand=SHEAR)
    with pytest.raises(PqrshearValueError):
        bootstrap_shear(gal, 42, ids)
    with pytest.raises(PqrshearValueError):
        jackknife_shear(gal, ids, n_groups=1)
    with pytest.raises(PqrshearValueError):
        jackknife_shear(gal, ids, expand=(0.0, 0.0))
    with pytest.raises(PqrshearValueError):
        iterate_shear(lambda s0: gal, tol=-1.0)
    with pytest.raises(PqrshearValueError):
        iterate_shear("not callable")
    with pytest.raises(PqrshearValueError):
        bias_single([0.1], [0.1, 0.0], np.eye(2))
    with pytest.raises(PqrshearValueError):
        bias_linear(np.ones((2, 2)), np.ones((2, 2)))
    with pytest.raises(PqrshearValueError):
        mean_ml_shape([0.1, 0.2], [0.1])
    with pytest.raises(PqrshearValueError):
        GalaxyPQR.from_pqr(np.ones(2), np.ones((2, 3)), np.ones((2, 2, 2)))
