"""The BA14 fixed point from stencil sums: the polynomial fit, far-out maxima, and the
agreement with exact re-expansion that ``pqrshear.estimate.stencil`` documents."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import toy_samples
from pqrshear.estimate import (
    PQRSums,
    expansion_points,
    galaxy_pqr,
    iterate_shear,
    stencil_fixed_point,
)
from pqrshear.estimate.stencil import design_matrix, fit_coefficients, monomials
from pqrshear.priors import BAPrior

PRIOR = BAPrior(0.3)


def _stencil_sums(g1, g2, w, correction):
    points = expansion_points((0.0, 0.0), 0.02)
    qp = np.zeros((9, 2))
    curv = np.zeros((9, 2, 2))
    for k, p in enumerate(points[1:]):
        gal = galaxy_pqr(PRIOR, g1, g2, weights=w, expand=p, correction=correction)
        qp[k], curv[k] = gal.qp.sum(axis=0), gal.curv.sum(axis=0)
    return qp[None], curv[None]


def test_polynomial_fit_is_exact_for_degree_six():
    rng = np.random.default_rng(1)
    monos = monomials(6)
    assert len(monos) == 27 and np.linalg.matrix_rank(design_matrix(6)) == 27
    c = rng.normal(size=(1, 27))
    # gradient and Hessian of this polynomial at the stencil nodes, in shear units
    from pqrshear.estimate.points import STENCIL
    from pqrshear.estimate.stencil import grad_hess

    step = 0.02
    nodes = np.array(STENCIL, float)
    g, h = grad_hess(np.repeat(c, 9, axis=0), nodes)
    qp = (g / step)[None]
    curv = (-h / step**2)[None]
    np.testing.assert_allclose(fit_coefficients(qp, curv, step), c, rtol=1e-9, atol=1e-9)


def test_quadratic_likelihood_maximum_is_found_far_out():
    # L(s) = -(s - m)^T A (s - m) / 2: gradient A (m - s), curvature A
    a = np.array([[900.0, 120.0], [120.0, 700.0]])
    m = np.array([0.11, -0.07])
    pts = expansion_points((0.0, 0.0), 0.02)[1:]
    qp = ((m - pts) @ a)[None]
    curv = np.repeat(a[None], 9, axis=0)[None]
    res = stencil_fixed_point((0.0, 0.0), 0.02, qp, curv)
    np.testing.assert_allclose(res["shear"][0], m, atol=1e-12)
    np.testing.assert_allclose(res["cov_formal"][0], np.linalg.inv(a), rtol=1e-9)
    assert res["converged"][0] and res["reach"][0] == pytest.approx(5.5)


@pytest.mark.parametrize("shear,correction", [((0.03, -0.02), None), ((0.08, 0.0), None),
                                              ((0.05, 0.03), "jackknife")])
def test_stencil_iteration_equals_exact_reexpansion(shear, correction):
    rng = np.random.default_rng(3)
    g1, g2, w = toy_samples(rng, 1000, shear)
    exact = iterate_shear(lambda s0: galaxy_pqr(PRIOR, g1, g2, weights=w, expand=s0,
                                                correction=correction),
                          (0.0, 0.0), tol=1e-13, max_iter=30)
    sqp, scurv = _stencil_sums(g1, g2, w, correction)
    res = stencil_fixed_point((0.0, 0.0), 0.02, sqp, scurv)
    assert np.hypot(*(res["shear"][0] - exact.shear)) < 1e-7
    # against the single expansion about zero, which is off by ~|s|^3
    zero = PQRSums.from_galaxies(galaxy_pqr(PRIOR, g1, g2, weights=w)).shear()[0]
    assert np.hypot(*(zero - exact.shear)) > 1e-5
