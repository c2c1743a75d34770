"""Tests of the BA14 shape prior and its shear derivatives P, Q, R."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from scipy import integrate, stats

from pqrshear.errors import PqrshearValueError, PriorError, ShapeRangeError
from pqrshear.priors import BAPrior, ShapePrior

SHEARS = [(0.0, 0.0), (0.1, 0.0), (0.05, -0.03), (-0.2, 0.15), (0.0, 0.3)]


def disk_points(rng, n=4000, rmax=0.95):
    """Random points on the disk, with a dense band at 0.85 < |g| < 0.95 and g = 0."""
    r = np.concatenate([rmax * np.sqrt(rng.random(n)), rng.uniform(0.85, rmax, n // 2), [0.0]])
    phi = rng.uniform(0.0, 2.0 * np.pi, r.size)
    return r * np.cos(phi), r * np.sin(phi)


def polar_rule(n=256):
    """Gauss-Legendre in |g| times trapezoid in angle: points and weights on the disk."""
    x, w = np.polynomial.legendre.leggauss(n)
    r = 0.5 * (x + 1.0)
    th = np.arange(n) * (2.0 * np.pi / n)
    rr, tt = np.meshgrid(r, th, indexing="ij")
    wt = (0.5 * w * r)[:, None] * np.full(n, 2.0 * np.pi / n)[None, :]
    return (rr * np.cos(tt)).ravel(), (rr * np.sin(tt)).ravel(), wt.ravel()


def scaled_errors(a, b):
    """Errors of (P, Q, R) ``a`` against reference ``b``, each on its sample's own scale.

    P relative to P; Q relative to ``|Q| + P`` (Q vanishes at g = 0, s0 = 0); every entry of
    R relative to the Frobenius norm of that sample's R, because single entries (R12 above
    all) cross zero and a per-entry relative error would be meaningless there.
    """
    (pa, qa, ra), (pb, qb, rb) = a, b
    ep = np.abs(pa - pb) / pb
    eq = np.linalg.norm(qa - qb, axis=-1) / (np.linalg.norm(qb, axis=-1) + pb)
    er = np.max(np.abs(ra - rb), axis=(-2, -1)) / np.linalg.norm(rb, axis=(-2, -1))
    return ep.max(), eq.max(), er.max()


# ---------------------------------------------------------------- analytic vs numerical


@pytest.mark.parametrize("s0", SHEARS)
def test_analytic_pqr_matches_finite_differences(s0):
    rng = np.random.default_rng(11)
    g1, g2 = disk_points(rng)
    prior = BAPrior(0.3)
    errs = scaled_errors(prior.pqr_numerical(g1, g2, *s0), prior.pqr(g1, g2, *s0))
    # measured: P <= 3e-14, Q <= 2.1e-7, R <= 1.4e-7 (truncation O(h^2), round-off O(eps/h^2))
    assert errs[0] < 1e-12
    assert errs[1] < 1e-6
    assert errs[2] < 1e-6


def test_fd_comparison_negative_control():
    """A prior with a 1 % different sigma must fail the same comparison."""
    rng = np.random.default_rng(12)
    g1, g2 = disk_points(rng, 500)
    errs = scaled_errors(BAPrior(0.303).pqr_numerical(g1, g2, 0.1, 0.0),
                         BAPrior(0.3).pqr(g1, g2, 0.1, 0.0))
    assert max(errs) > 1e-3


def test_fd_step_too_small_loses_accuracy():
    """FACTS: h = 1e-6 loses about 2e-3 of R to round-off; h = 1e-4 does not."""
    rng = np.random.default_rng(13)
    g1, g2 = disk_points(rng, 2000)
    prior = BAPrior(0.3)
    exact = prior.pqr(g1, g2, 0.05, -0.03)
    bad = scaled_errors(prior.pqr_numerical(g1, g2, 0.05, -0.03, h=1e-6), exact)
    good = scaled_errors(prior.pqr_numerical(g1, g2, 0.05, -0.03, h=1e-4), exact)
    assert bad[2] > 1e-4 > 1e-6 > good[2]


@pytest.mark.parametrize("sigma", [0.15, 0.3, 0.6])
def test_closed_forms_at_zero_shear(sigma):
    """FACTS.md: Q = g P0 (1 - G + 8 sigma^2)/sigma^2, R(g=0) = -(1 + 8 sigma^2)/sigma^2 I."""
    rng = np.random.default_rng(14)
    g1, g2 = disk_points(rng, 1000)
    prior = BAPrior(sigma)
    P, Q, R = prior.pqr(g1, g2)
    G = g1**2 + g2**2
    np.testing.assert_allclose(P, prior.density(g1, g2), rtol=1e-14, atol=0)
    fac = P * (1.0 - G + 8.0 * sigma**2) / sigma**2
    np.testing.assert_allclose(Q, np.stack([g1, g2], -1) * fac[:, None], rtol=1e-13, atol=1e-300)
    P0, _, R0 = prior.pqr([0.0], [0.0])
    assert P0[0] == 1.0
    np.testing.assert_allclose(R0[0], -(1 + 8 * sigma**2) / sigma**2 * np.eye(2), rtol=1e-14)


def test_r_is_symmetric_and_general_shapes():
    prior = BAPrior()
    g1 = np.linspace(-0.5, 0.5, 12).reshape(3, 4)
    g2 = 0.3 * g1[::-1]
    P, Q, R = prior.pqr(g1, g2, 0.02, 0.01)
    assert P.shape == (3, 4) and Q.shape == (3, 4, 2) and R.shape == (3, 4, 2, 2)
    np.testing.assert_array_equal(R[..., 0, 1], R[..., 1, 0])
    Pf, Qf, Rf = prior.pqr(g1.ravel(), g2.ravel(), 0.02, 0.01)
    np.testing.assert_array_equal(P.ravel(), Pf)
    Ps, Qs, Rs = prior.pqr(0.1, -0.2)
    assert Ps.shape == () and Qs.shape == (2,) and Rs.shape == (2, 2)


def test_outside_disk_is_zero():
    prior = BAPrior()
    g1 = np.array([1.0, 0.0, 0.8, 2.0, 0.3])
    g2 = np.array([0.0, -1.0, 0.6, 0.0, 0.2])
    for s0 in [(0.0, 0.0), (0.1, 0.05)]:
        P, Q, R = prior.pqr(g1, g2, *s0)
        assert np.all(P[:4] == 0) and np.all(Q[:4] == 0) and np.all(R[:4] == 0)
        assert P[4] > 0
    assert np.all(prior.density(g1, g2)[:4] == 0)
    assert np.all(np.isneginf(prior.log_density(g1, g2)[:4]))


# ---------------------------------------------------------------- normalisation, integrals


def test_normalisation_value_from_facts():
    assert BAPrior(0.3).normalisation() == pytest.approx(0.398413, abs=5e-7)


@pytest.mark.parametrize("sigma", [0.05, 0.3, 0.7, 1.0, 3.0])
def test_normalisation_closed_form_vs_numerical(sigma):
    prior = BAPrior(sigma)
    numeric = ShapePrior.normalisation(prior)
    radial = integrate.quad(lambda r: 2 * np.pi * r * (1 - r * r) ** 2
                            * np.exp(-r * r / (2 * sigma**2)), 0, 1, epsabs=0, epsrel=1e-13)[0]
    assert prior.normalisation() == pytest.approx(numeric, rel=1e-12)
    assert prior.normalisation() == pytest.approx(radial, rel=1e-12)
    g1, g2, w = polar_rule(128)
    assert w @ prior.density(g1, g2, normalised=True) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("s0", SHEARS + [(0.05, 0.6)])
def test_sheared_density_integrates_like_p0(s0):
    """P(g|s) is a density for every s: its integral is P0's, so those of Q and R vanish."""
    prior = BAPrior(0.3)
    g1, g2, w = polar_rule(256)
    P, Q, R = prior.pqr(g1, g2, *s0)
    assert w @ P == pytest.approx(prior.normalisation(), rel=1e-12)
    assert np.all(np.abs(w @ Q) < 1e-12)
    assert np.all(np.abs(np.tensordot(w, R, axes=1)) < 1e-11)
    # the direct form loses ~1e-10 relative to cancellation in 1 - |g0|^2 near the edge
    np.testing.assert_allclose(prior.sheared_density(g1, g2, *s0), P, rtol=0, atol=1e-12 * P.max())


def test_integral_check_negative_control():
    """A wrong Jacobian, |1 - conj(s) g|^-2 instead of ^-4, fails the integral check."""
    prior = BAPrior(0.3)
    g1, g2, w = polar_rule(256)
    s = complex(0.1, -0.05)
    g = g1 + 1j * g2
    den = 1 - np.conj(s) * g
    g0 = (g - s) / den
    wrong = prior.density(g0.real, g0.imag) * (1 - abs(s) ** 2) ** 2 / np.abs(den) ** 2
    assert abs(w @ wrong / prior.normalisation() - 1) > 1e-3


# ---------------------------------------------------------------- sampling


def radial_cdf(sigma):
    norm = BAPrior(sigma).normalisation()

    def cdf(r):
        f = lambda t: 2 * np.pi * t * (1 - t * t) ** 2 * np.exp(-t * t / (2 * sigma**2))  # noqa: E731
        return np.array([integrate.quad(f, 0, x)[0] for x in np.atleast_1d(r)]) / norm

    return cdf


def test_sample_radial_distribution_ks():
    rng = np.random.default_rng(21)
    g1, g2 = BAPrior(0.3).sample(20000, rng)
    r = np.hypot(g1, g2)
    assert r.max() < 1.0
    grid = np.linspace(0, 1, 401)
    cdf_grid = radial_cdf(0.3)(grid)
    p = stats.kstest(r, lambda x: np.interp(x, grid, cdf_grid)).pvalue
    assert p > 1e-3
    # negative control: the same test rejects samples with a 5 % larger sigma
    h1, h2 = BAPrior(0.315).sample(20000, rng)
    assert stats.kstest(np.hypot(h1, h2), lambda x: np.interp(x, grid, cdf_grid)).pvalue < 1e-4


def test_sample_isotropic_and_quantiles():
    rng = np.random.default_rng(22)
    prior = BAPrior(0.3)
    n = 100000
    g1, g2 = prior.sample(n, rng)
    # rms per component; means and the spin-4 moment vanish within 5 sigma
    sd = np.sqrt(np.mean(g1**2))
    for v in (g1.mean(), g2.mean()):
        assert abs(v) < 5 * sd / math.sqrt(n)
    c4 = np.cos(4 * np.arctan2(g2, g1))
    assert abs(c4.mean()) < 5 / math.sqrt(2 * n)
    assert np.mean(g1**2) == pytest.approx(np.mean(g2**2), rel=0.03)
    q = np.array([0.1, 0.5, 0.9, 0.99])
    np.testing.assert_allclose(np.quantile(np.hypot(g1, g2), q), prior.modulus_quantile(q),
                               rtol=0.01)
    np.testing.assert_allclose(radial_cdf(0.3)(prior.modulus_quantile(q)), q, atol=1e-10)


def test_sample_reproducible_and_validated():
    prior = BAPrior()
    a = prior.sample(10, np.random.default_rng(5))
    b = prior.sample(10, np.random.default_rng(5))
    np.testing.assert_array_equal(a[0], b[0])
    assert prior.sample(0, np.random.default_rng(1))[0].shape == (0,)
    with pytest.raises(PqrshearValueError):
        prior.sample(10, 5)
    with pytest.raises(PqrshearValueError):
        prior.sample(10, np.random.RandomState(1))
    with pytest.raises(PqrshearValueError):
        prior.sample(-1, np.random.default_rng(1))
    with pytest.raises(PqrshearValueError):
        prior.sample(2.5, np.random.default_rng(1))


# ---------------------------------------------------------------- a plugged-in prior


class FlatEdgePrior(ShapePrior):
    """P0 = (1 - |g|^2)^2: the sigma -> infinity limit of BAPrior, through the base class."""

    def log_density(self, g1, g2, normalised=False):
        G = np.asarray(g1, float) ** 2 + np.asarray(g2, float) ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(G < 1, 2 * np.log1p(-np.minimum(G, 1)), -np.inf)
        return out - (math.log(math.pi / 3) if normalised else 0.0)


def test_generic_prior_uses_finite_differences():
    rng = np.random.default_rng(31)
    g1, g2 = disk_points(rng, 1000)
    generic = FlatEdgePrior().pqr(g1, g2, 0.05, -0.03)
    analytic = BAPrior(1e5).pqr(g1, g2, 0.05, -0.03)
    errs = scaled_errors(generic, analytic)
    assert errs[0] < 1e-9 and errs[1] < 1e-6 and errs[2] < 1e-6
    assert FlatEdgePrior().normalisation() == pytest.approx(math.pi / 3, rel=1e-12)
    with pytest.raises(NotImplementedError):
        FlatEdgePrior().sample(3, rng)


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize("sigma", [0.0, -0.3, np.nan, np.inf, "wide", None])
def test_bad_sigma(sigma):
    with pytest.raises(PriorError):
        BAPrior(sigma)


def test_prior_error_is_value_error_and_pickles():
    with pytest.raises(ValueError) as info:
        BAPrior(-1)
    err = pickle.loads(pickle.dumps(info.value))
    assert isinstance(err, PriorError) and err.value == -1.0
    prior = pickle.loads(pickle.dumps(BAPrior(0.25)))
    assert prior == BAPrior(0.25) and prior != BAPrior(0.3)


@pytest.mark.parametrize("s0", [(1.0, 0.0), (0.8, 0.7), (np.nan, 0.0), (0.0, -1.5)])
def test_bad_expansion_shear(s0):
    prior = BAPrior()
    with pytest.raises(ShapeRangeError):
        prior.pqr([0.1], [0.1], *s0)
    with pytest.raises(ShapeRangeError):
        prior.pqr_numerical([0.1], [0.1], *s0)


def test_fd_needs_room_for_its_step():
    with pytest.raises(ShapeRangeError):
        BAPrior().pqr_numerical([0.1], [0.1], 0.99995, 0.0)
    with pytest.raises(PqrshearValueError):
        BAPrior().pqr_numerical([0.1], [0.1], 0.0, 0.0, h=0.0)


def test_bad_shapes():
    prior = BAPrior()
    with pytest.raises(PqrshearValueError):
        prior.pqr(np.zeros(3), np.zeros(4))
    with pytest.raises(PqrshearValueError):
        prior.pqr(np.zeros((2, 3)), np.zeros(3))
    with pytest.raises(PqrshearValueError):
        prior.pqr([0.1, np.nan], [0.0, 0.0])
    with pytest.raises(PqrshearValueError):
        prior.density([0.1], [0.1, 0.2])
    with pytest.raises(PqrshearValueError):
        prior.pqr([0.1], [0.1], np.array([0.1, 0.2]), 0.0)
    with pytest.raises(PqrshearValueError):
        prior.modulus_quantile([0.5, 1.5])
