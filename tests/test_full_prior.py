"""The full BA14 prior (shape and size): closed-form P, Q, R against finite differences,
its limits, and on a shape-and-size toy the shear it gives where the size correlates with
the shape (with the shape-only prior as the negative control)."""

import numpy as np
import pytest

from helpers import toy_size_samples
from pqrshear.errors import PqrshearValueError, PriorError
from pqrshear.estimate.pergalaxy import galaxy_pqr, terms_at_points
from pqrshear.estimate.resample import jackknife_shear
from pqrshear.priors import BAPrior, FlatPrior, FullPrior, GaussianPrior, JointPrior, LogNormalPrior

SHEAR = (0.08, 0.0)


def _samples(n=1500, seed=3):
    rng = np.random.default_rng(seed)
    g1, g2 = BAPrior(0.3).sample(n, rng)
    T = np.exp(rng.normal(np.log(4.0), 0.4, n))
    return g1, g2, T


def _scaled_error(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize("variable", ["area", "det"])
@pytest.mark.parametrize("size", [LogNormalPrior(4.0, 1.2), GaussianPrior(4.0, 1.5), None,
                                  FlatPrior(0.5, 40.0)], ids=["lognormal", "gauss", "none",
                                                              "flat"])
@pytest.mark.parametrize("shear", [(0.0, 0.0), (0.05, -0.03)])
def test_closed_form_matches_finite_differences(variable, size, shear):
    g1, g2, T = _samples()
    prior = FullPrior(BAPrior(0.3), size, variable)
    P, Q, R = prior.pqr(g1, g2, T, *shear)
    Pn, Qn, Rn = prior.pqr_numerical(g1, g2, T, *shear, h=2e-5)
    # central differences: O(h^2) truncation (2e-5 of the scale at h = 1e-4 for the
    # Gaussian size prior, whose log-density is steep at large T), O(eps / h^2) round-off
    assert _scaled_error(P, Pn) < 1e-12
    assert _scaled_error(Q, Qn) < 1e-5
    assert _scaled_error(R, Rn) < 1e-4


def test_limits_of_the_size_variables():
    g1, g2, T = _samples()
    shape = BAPrior(0.3)
    size = LogNormalPrior(4.0, 1.2)
    Ps, Qs, Rs = shape.pqr(g1, g2, *SHEAR)
    # "T": the paper's shape-only terms, exactly
    for got, want in zip(FullPrior(shape, size, "T").pqr(g1, g2, T, *SHEAR), (Ps, Qs, Rs),
                         strict=True):
        assert np.array_equal(got, want)
    # "area" at s = 0: the intrinsic size is the observed one, the size factor is 1 ...
    area = FullPrior(shape, size, "area")
    P0, Q0, _ = area.pqr(g1, g2, T)
    assert np.allclose(P0, shape.pqr(g1, g2)[0], rtol=1e-13, atol=0)
    # ... but its shear derivative is not: the size carries shear information
    assert not np.allclose(Q0, shape.pqr(g1, g2)[1], rtol=1e-3)
    # "det": a shear-independent weight, so Q/P and R/P are the shape prior's
    Pd, Qd, Rd = FullPrior(shape, size, "det").pqr(g1, g2, T, *SHEAR)
    ok = Ps > 0
    assert np.allclose(Qd[ok] / Pd[ok, None], Qs[ok] / Ps[ok, None], rtol=1e-12, atol=1e-12)
    assert not np.allclose(Pd, Ps, rtol=1e-3)


def test_bad_inputs_are_named():
    with pytest.raises(PriorError, match="size variable"):
        FullPrior(BAPrior(0.3), LogNormalPrior(4, 1), "trace")
    with pytest.raises(PriorError, match="ShapePrior"):
        FullPrior("BA", None)
    with pytest.raises(PriorError, match="size must be"):
        FullPrior(BAPrior(0.3), 4.0)
    with pytest.raises(PriorError, match="size variable"):
        JointPrior(shape=BAPrior(0.3), size_variable="volume")
    prior = FullPrior(BAPrior(0.3), LogNormalPrior(4, 1), "area")
    with pytest.raises(PqrshearValueError, match="T must have"):
        prior.pqr([0.1, 0.2], [0.0, 0.0], [3.0])
    with pytest.raises(PqrshearValueError, match="give the T samples"):
        galaxy_pqr(prior, [0.1, 0.2], [0.0, 0.0])
    with pytest.raises(PqrshearValueError, match="no T samples"):
        terms_at_points(prior, [(np.zeros(3), np.zeros(3), None)], [[0.0, 0.0]])
    # sizes outside the support or T <= 0 get zero density, not an error
    P, _, _ = FullPrior(BAPrior(0.3), FlatPrior(1.0, 10.0), "area").pqr(
        [0.1, 0.1], [0.0, 0.0], [20.0, 4.0], 0.01, 0.0)
    assert P[0] == 0.0 and P[1] > 0.0


def _toy_m(population, variable, seed, n_pairs=6000):
    g1, g2, T, w, pairs = toy_size_samples(np.random.default_rng(seed), n_pairs, SHEAR,
                                           population)
    prior = FullPrior(BAPrior(0.3), LogNormalPrior(4.0, 1.2), variable)
    gal = galaxy_pqr(prior, g1, g2, weights=w, expand=SHEAR, correction="jackknife", T=T)
    res = jackknife_shear(gal, pairs, n_groups=100)
    return res.shear[0] / SHEAR[0] - 1.0, np.sqrt(res.cov[0, 0]) / SHEAR[0]


def test_full_prior_is_unbiased_where_the_shape_only_prior_is_not():
    """Intrinsic traces independent of the intrinsic shapes, area kept (lensing): the full
    prior recovers the shear; the paper's shape-only prior, on the same samples, does not
    (measured m = -0.061 +- 0.0014 over 8 x 4000 pairs of this toy)."""
    m, err = _toy_m("area", "area", seed=11)
    # jackknife error over 100 groups of pairs: about 5e-3 at 6000 pairs
    assert err < 8e-3
    assert abs(m) < 4.0 * err, (m, err)
    m_shape, err_shape = _toy_m("area", "T", seed=11)
    assert m_shape < -0.03 and abs(m_shape) > 6.0 * err_shape, (m_shape, err_shape)
    # and the full prior of a population it does not describe is biased as well: the
    # size variable matters (paper's population: the observed trace independent)
    m_wrong, err_wrong = _toy_m("T", "area", seed=12)
    assert abs(m_wrong) > 6.0 * err_wrong, (m_wrong, err_wrong)
