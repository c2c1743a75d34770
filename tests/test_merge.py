"""Merging a model's narrowest Gaussians where the PSF hides them (``merge_tol``)."""

import numpy as np
import pytest

from pqrshear import Jacobian, Observation
from pqrshear.errors import ModelError
from pqrshear.fitting import fit_galaxy
from pqrshear.fitting.lm import fit_lm
from pqrshear.gmix import GMix, Likelihood
from pqrshear.gmix.models import bulge_disk_table, merge_error, merge_narrow, model_table
from pqrshear.priors import JointPrior

N = 33
JAC = Jacobian(16.0, 16.0, dvdrow=1.0, dvdcol=0.0, dudrow=0.0, dudcol=1.0)
PSF_T = 4.0 + 1.0 / 6.0  # a Gaussian PSF of T = 4 with the pixel's box variance
G = (0.3, 0.1)


@pytest.mark.parametrize("table", [model_table("exp"), model_table("dev"),
                                   bulge_disk_table(0.4)])
def test_merge_keeps_flux_and_size(table):
    for size, tol in ((1.0, 1e-6), (8.0, 1e-5), (30.0, 1e-3)):
        merged = merge_narrow(table, size, tol)
        assert merged.shape[1] <= table.shape[1]
        assert np.isclose(merged[0].sum(), table[0].sum(), rtol=1e-14)
        assert np.isclose(merged[0] @ merged[1], table[0] @ table[1], rtol=1e-14)
        k = table.shape[1] - merged.shape[1] + 1
        if k > 1:
            assert merge_error(table, k, size) <= tol
        if k < table.shape[1] - 1:
            assert merge_error(table, k + 1, size) > tol
        if merged.shape[1] < table.shape[1]:  # the narrowest were merged, in any order
            kept = np.sort(table[1])[k:]
            np.testing.assert_array_equal(np.sort(merged[1, 1:]), kept)
            assert merged[1, 0] <= kept.min()
    assert merge_narrow(table, 8.0, 0.0).shape == table.shape


@pytest.mark.parametrize("fraction,nonzero", [(0.0, 6), (1.0, 10)])
def test_merge_drops_components_without_flux(fraction, nonzero):
    """bd:0 and bd:1 (bdf's end points) carry one part at zero flux: dropped, exactly,
    and the rest merged as for its own model."""
    table = bulge_disk_table(fraction)
    assert np.sum(table[0] > 0) == nonzero
    merged = merge_narrow(table, 8.0, 1e-4)
    assert np.all(merged[0] > 0)
    assert merged.shape[1] < nonzero
    assert np.isclose(merged[0] @ merged[1], table[0] @ table[1], rtol=1e-14)
    assert merge_error(table[:, table[0] == 0], 3, 8.0) == 0.0


def test_merge_bad_inputs():
    for tol in (-1e-6, np.nan, np.inf):
        with pytest.raises(ModelError, match="tolerance"):
            merge_narrow(model_table("dev"), 8.0, tol)
    for size in (0.0, -1.0, np.nan):
        with pytest.raises(ModelError, match="size"):
            merge_narrow(model_table("dev"), size, 1e-5)
    obs = Observation(np.ones((5, 5)))
    with pytest.raises(ModelError, match="shape"):
        Likelihood("dev", obs, GMix.gaussian(4.0), table=np.ones((3, 2)))


def _shape_error(model, T, k):
    """|dg| / |g| of a noiseless LM fit, with the ``k`` narrowest Gaussians merged, of
    the exact model's image (Gaussian PSF, the pixel's box), started at the truth."""
    psf = GMix.gaussian(PSF_T)
    truth = np.array([0.1, -0.05, G[0], G[1], T, 100.0])
    obs = Observation(np.zeros((N, N)), np.ones((N, N)), JAC)
    image = Likelihood(model, obs, psf, box=True).model_pixels(truth).reshape(N, N)
    data = Observation(image, np.full((N, N), 1e4), JAC)
    table = model_table(model)
    p, f = table
    order = np.argsort(f)
    merged_idx, rest = order[:k], np.sort(order[k:])
    pm = p[merged_idx].sum()
    merged = np.array([np.r_[pm, p[rest]], np.r_[(p[merged_idx] @ f[merged_idx]) / pm,
                                                  f[rest]]])
    fit = fit_lm(data, psf, model, guess=truth, box=True, ntry=1, table=merged)
    return float(np.hypot(*(fit.pars[2:4] - truth[2:4])) / np.hypot(*G))


@pytest.mark.parametrize("model,T,ks", [("dev", 1.0, (7, 8)), ("dev", 4.0, (6, 7, 8)),
                                        ("dev", 12.0, (5, 6, 7)), ("exp", 1.0, (3, 4)),
                                        ("exp", 4.0, (2, 3, 4)), ("exp", 12.0, (2, 3))])
def test_merge_error_bounds_the_shape_error(model, T, ks):
    """The error measure at ``size = T / var_min`` bounds the noiseless shape error, and
    is within a factor 20 of it (so the bound is not vacuous: merging past the tolerance
    does show)."""
    var_min = PSF_T / 2.0
    for k in ks:
        bound = merge_error(model_table(model), k, T / var_min)
        err = _shape_error(model, T, k)
        assert err <= 1.2 * bound, (k, err, bound)
        assert err >= 0.05 * bound, (k, err, bound)


def _dev_obs(rng, T, s2n=30.0):
    psf_im = GMix.gaussian(4.0).render((25, 25), nsub=16)
    truth = (0.05, -0.05, 0.2, -0.1, T, 100.0)
    image = GMix.from_model("dev", truth).convolve(GMix.gaussian(4.0)).render((N, N),
                                                                             nsub=16)
    sigma = np.sqrt(np.sum(image**2)) / s2n
    noisy = image + rng.normal(0, sigma, image.shape)
    return Observation(noisy, np.full(image.shape, 1 / sigma**2), JAC,
                       psf=Observation(psf_im / psf_im.sum()))


def _both(obs, tol=1e-4):
    prior = JointPrior.paper()
    return [fit_galaxy(obs, "dev", prior, rng=np.random.default_rng(11),
                       pixel_integration="box", merge_tol=t) for t in (None, tol)]


def test_fit_galaxy_merge(rng):
    """The sampler takes the merged table; the LM fit, the flags and the sampler's
    draws are those without it, and the samples' mean agrees to far below its error."""
    exact, merged = _both(_dev_obs(rng, 4.0))
    assert exact.model_ngauss == 10
    assert 4 <= merged.model_ngauss < 10
    assert exact.flags == merged.flags == 0
    np.testing.assert_array_equal(exact.lm.pars, merged.lm.pars)
    # one proposal (the first set kept): the same draws, only the weights differ
    assert len(exact.samples.diagnostics["ess_history"]) == 1
    np.testing.assert_array_equal(exact.samples.g, merged.samples.g)
    dg = merged.samples.mean()[2:4] - exact.samples.mean()[2:4]
    err = np.sqrt(np.diag(exact.samples.cov())[2:4])
    assert np.all(np.abs(dg) < 1e-4 * err), dg / err


def test_fit_galaxy_merge_follows_the_size(rng):
    """The sampler's table is built for the LM fit's size: a larger galaxy gets fewer
    of its Gaussians merged; without a usable PSF variance nothing is merged."""
    from pqrshear.fitting.galaxy import sampler_table

    big = _both(_dev_obs(rng, 40.0, s2n=100.0))[1]
    small = _both(_dev_obs(rng, 4.0, s2n=100.0))[1]
    assert 10 > big.model_ngauss > small.model_ngauss
    degenerate = GMix(np.array([[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]]))  # irr icc = irc^2
    assert sampler_table("dev", 4.0, [degenerate], 1e-4).shape[1] == 10
    # a size that is not a positive number (a PSF of no positive T, a galaxy of T <= 0)
    odd = GMix(np.array([[1.0, 0.0, 0.0, 1.0, 0.0, 1.0], [-0.5, 0.0, 0.0, 2.0, 0.0, 2.0]]))
    assert sampler_table("dev", -1.0, [odd], 1e-4).shape[1] == 10
