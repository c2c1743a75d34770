"""Templates' shear derivatives, P(M|g) and its normalisation, the template set, the method."""

import numpy as np
import pytest

from helpers import MOMENTS_GSPARAMS, MOMENTS_WEIGHT
from pqrshear import Jacobian, Observation, flags
from pqrshear.errors import InputFileError, OutputFileError, TemplateError
from pqrshear.moments import (
    KSigmaWeight,
    MomentMethod,
    TemplateSampler,
    TemplateSet,
    deconvolved_transform,
    measure_moments,
    moments_of,
    orientations,
    template_moments,
)

galsim = pytest.importorskip("galsim")

GSP = galsim.GSParams(**MOMENTS_GSPARAMS)
WEIGHT = KSigmaWeight(**MOMENTS_WEIGHT)
JAC = Jacobian(row0=23.5, col0=23.5, dudcol=0.78, dudrow=0.12, dvdcol=-0.05, dvdrow=0.81)
PSF = galsim.Moffat(beta=3.5, fwhm=2.4, gsparams=GSP)


def _obs(gal, jac=JAC, n=48):
    wcs = jac.to_galsim()
    img = galsim.Convolve([gal, PSF], gsparams=GSP).drawImage(nx=n, ny=n, wcs=wcs).array
    pimg = PSF.drawImage(nx=n, ny=n, wcs=wcs).array
    return Observation(img, jacobian=jac, psf=Observation(pimg, jacobian=jac))


def _population(rng, n, offset=False):
    out = []
    for _ in range(n):
        g = rng.normal(0.0, 0.2, 2)
        g *= min(1.0, 0.7 / np.hypot(*g))
        gal = galsim.Exponential(half_light_radius=rng.uniform(1.0, 2.0),
                                 flux=rng.lognormal(0.0, 0.3), gsparams=GSP)
        gal = gal.shear(g1=g[0], g2=g[1])
        if offset:
            gal = gal.shift(*rng.normal(0.0, 0.3, 2))
        out.append(gal)
    return out


def test_shear_derivatives_match_finite_differences_of_galsim_images():
    """Analytic d/dg and d2/dg2 of all six moments against 5-point finite differences
    (h = 0.02) of GalSim-sheared images, about a fixed origin, through a skewed WCS.

    First derivatives: relative error < 1e-4 (measured 5e-6: the 4th-order stencil leaves
    ~h^4, rendering errors / h).  Second derivatives: < 1e-3 (measured 2e-4, GalSim's
    rendering errors of ~1e-8 of M_F divided by h^2).  With N = 4 on this 48-pixel stamp
    the same first-derivative comparison gives 1.8e-3: the aliasing of the weight's kink
    (docs/moments.md), which N = 8 brings to 5e-7."""
    gal = (galsim.Exponential(half_light_radius=1.5, gsparams=GSP)
           .shear(g1=0.2, g2=-0.1).shift(0.3, -0.2))
    kd = deconvolved_transform(_obs(gal), WEIGHT, radius_factor=1.1)
    m0, dm, d2m = template_moments(kd, WEIGHT)
    np.testing.assert_allclose(m0, moments_of(deconvolved_transform(_obs(gal), WEIGHT), WEIGHT),
                               rtol=0, atol=1e-12 * m0[0])

    def moments(g1, g2):
        return moments_of(deconvolved_transform(_obs(gal.shear(g1=g1, g2=g2)), WEIGHT), WEIGHT)

    h = 0.02
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        f = [moments(*(s * e)) for s in (-2, -1, 1, 2)]
        fd = (f[0] - 8 * f[1] + 8 * f[2] - f[3]) / (12 * h)
        fd2 = (-f[0] + 16 * f[1] - 30 * m0 + 16 * f[2] - f[3]) / (12 * h * h)
        assert np.abs(fd - dm[:, i]).max() < 1e-4 * np.abs(dm[:, i]).max()
        assert np.abs(fd2 - d2m[:, i, i]).max() < 1e-3 * np.abs(d2m[:, i, i]).max()
    # the mixed derivative from the four diagonal points
    f = {(a, b): moments(a * h, b * h) for a in (-1, 1) for b in (-1, 1)}
    fd12 = (f[1, 1] - f[1, -1] - f[-1, 1] + f[-1, -1]) / (4 * h * h)
    # second-order stencil: error ~h^2 d4m ~ 1e-3 of d2m
    assert np.abs(fd12 - d2m[:, 0, 1]).max() < 3e-3 * np.abs(d2m[:, 0, 1]).max()
    np.testing.assert_allclose(d2m[:, 0, 1], d2m[:, 1, 0])


def test_templates_are_centred_at_each_point():
    rng = np.random.default_rng(5)
    points = np.array([[0.0, 0.0], [0.05, -0.03]])
    ts = TemplateSet.from_observations([_obs(g) for g in _population(rng, 3, offset=True)],
                                       WEIGHT, points, n_min=3)
    np.testing.assert_allclose(ts.m[..., 4:], 0.0, atol=1e-12 * ts.m[..., 0].max())
    jac = ts.centroid_jacobian
    assert np.all(np.linalg.det(jac) > 0) and np.all(jac[..., 0, 0] < 0)


@pytest.fixture(scope="module")
def template_set():
    """60 symmetric exp templates (centred, so that centring does not move with g) at
    zero and four points 1e-3 away."""
    rng = np.random.default_rng(11)
    h = 1e-3
    points = np.array([[0.0, 0.0], [h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
    obs = [_obs(g) for g in _population(rng, 60)]
    return TemplateSet.from_observations(obs, WEIGHT, points, n_min=50), obs


def _target_cov(ts, obs, snr=20.0):
    """The covariance of a stamp with noise for matched S/N ~ snr of a template."""
    img = obs.image
    sigma_n = np.sqrt((img ** 2).sum()) / snr
    weight = np.full(img.shape, 1.0 / sigma_n ** 2)
    noisy = Observation(img, weight=weight, jacobian=obs.jacobian, psf=obs.psf)
    return measure_moments(noisy, WEIGHT).cov_even


def test_q_and_r_are_the_derivatives_of_p(template_set):
    """Q, R at zero against central differences of P, Q over points 1e-3 away (each point's
    templates sheared exactly): relative error ~h^2 ~ 1e-6, allowed 1e-4."""
    ts, obs = template_set
    cov = _target_cov(ts, obs[0])
    sampler = TemplateSampler(ts, cov, sigma_cut=8.0)
    h = ts.points[1, 0]
    rng = np.random.default_rng(2)
    for t in (0, 7, 21):
        target = ts.m[t, 0, :4] + rng.multivariate_normal(np.zeros(4), cov)
        P, Q, R, n_used = sampler.pqr(target, cov, correction=None)
        assert n_used >= 1 and np.all(P > 0)
        q_fd = np.array([(P[1] - P[2]) / (2 * h), (P[3] - P[4]) / (2 * h)])
        print("Q/P", Q[0] / P[0], "rel err", np.abs(Q[0] - q_fd).max() / np.abs(Q[0]).max())
        np.testing.assert_allclose(Q[0], q_fd, rtol=1e-4, atol=1e-4 * np.abs(Q[0]).max())
        r_fd = np.array([(Q[1] - Q[2]) / (2 * h), (Q[3] - Q[4]) / (2 * h)])
        scale = np.abs(R[0]).max()
        np.testing.assert_allclose(R[0], r_fd, rtol=0, atol=1e-4 * scale)


def test_p_integrates_to_one_over_the_moments(template_set):
    """Monte Carlo integral of P(M|g) over the four even moments, importance-sampled from
    the templates' moments broadened by 2C (the proposal q is known exactly).

    Expected: 1 less the mass the sigma cut drops (chi^2_4 > 36: 1.2e-7), within the
    Monte Carlo error (4 standard errors)."""
    ts, obs = template_set
    cov = _target_cov(ts, obs[0], snr=10.0)
    sampler = TemplateSampler(ts, cov, sigma_cut=6.0)
    rng = np.random.default_rng(7)
    nmc = 4000
    prop_cov = 2.0 * cov
    pick = rng.integers(0, len(ts), nmc)
    draws = ts.m[pick, 0, :4] + rng.multivariate_normal(np.zeros(4), prop_cov, nmc)
    inv = np.linalg.inv(prop_cov)
    norm = 1.0 / ((2 * np.pi) ** 2 * np.sqrt(np.linalg.det(prop_cov)))
    ratios = np.empty(nmc)
    for i, x in enumerate(draws):
        d = x[None, :] - ts.m[:, 0, :4]
        q = norm * np.mean(np.exp(-0.5 * np.einsum("ta,ab,tb->t", d, inv, d)))
        ratios[i] = sampler.pqr(x, cov)[0][0] / q
    mean, err = ratios.mean(), ratios.std() / np.sqrt(nmc)
    print(f"MC integral of P: {mean:.4f} +- {err:.4f}")
    assert abs(mean - 1.0) < 4.0 * err, (mean, err)
    assert err < 0.02


def test_template_set_refuses_too_few_and_round_trips(tmp_path, template_set):
    ts, obs = template_set
    with pytest.raises(TemplateError, match="at least 100 are needed"):
        ts.require(100)
    with pytest.raises(TemplateError, match="at least 200 are needed"):
        TemplateSet.from_observations(obs[:2], WEIGHT, ts.points)
    path = tmp_path / "templates.fits"
    ts.write(path)
    with pytest.raises(OutputFileError, match="exists"):
        ts.write(path)
    back = TemplateSet.read(path)
    for name in ("points", "m", "dm", "d2m", "shift"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ts, name))
    assert (back.weight.sigma, back.weight.N) == (WEIGHT.sigma, WEIGHT.N)
    (tmp_path / "other.fits").write_bytes(b"not fits")
    with pytest.raises(InputFileError):
        TemplateSet.read(tmp_path / "other.fits")
    with pytest.raises(TemplateError, match="other expansion points"):
        ts.check_compatible(WEIGHT, ts.points + 0.01)
    with pytest.raises(TemplateError, match="sigma"):
        ts.check_compatible(KSigmaWeight(sigma=3.0, N=8), ts.points)


def test_moment_method_measures_and_flags(template_set):
    ts, obs = template_set
    method = MomentMethod(ts, min_templates=50)
    assert method.name == "moments"
    rng = np.random.default_rng(4)
    img = obs[3].image
    sigma_n = np.sqrt((img ** 2).sum()) / 30.0
    weight = np.full(img.shape, 1.0 / sigma_n ** 2)
    noisy = Observation(img + rng.normal(0, sigma_n, img.shape), weight=weight,
                        jacobian=obs[3].jacobian, psf=obs[3].psf)
    res = method.measure(noisy, ts.points, rng)
    assert res.flags == 0, res.message
    P, Q, R = res.terms
    assert P.shape == (5,) and Q.shape == (5, 2) and R.shape == (5, 2, 2) and np.all(P > 0)
    assert set(res.values) == {c.name for c in method.columns()}
    assert 1 <= res.values["n_templates"] <= len(ts)
    weight = weight.copy()
    weight[:12] = 0.0
    masked = Observation(noisy.image, weight=weight, jacobian=noisy.jacobian, psf=noisy.psf)
    res = method.measure(masked, ts.points, rng)
    assert res.flags & flags.MOMENTS_MASKED and res.terms is None
    with pytest.raises(TemplateError, match="other expansion points"):
        method.measure(noisy, ts.points + 0.01, rng)
    # some of the set's points (a paired-shear campaign's half): those points' terms, up
    # to the templates within the cut only at the points left out (measured 2.5e-8)
    part = method.measure(noisy, ts.points[[3, 0]], rng)
    np.testing.assert_allclose(part.terms[0], P[[3, 0]], rtol=1e-6)
    with pytest.raises(TemplateError, match="at least 500"):
        MomentMethod(ts, min_templates=500)
    # a PSF on another Jacobian is a flag, not an exception
    other = Observation(noisy.psf.image, jacobian=Jacobian.centred(noisy.shape, 0.5))
    res = method.measure(Observation(noisy.image, weight=noisy.weight, jacobian=noisy.jacobian,
                                     psf=other), ts.points, rng)
    assert res.flags & flags.PSF_BAD_IMAGE and "share the Jacobian" in res.message


def test_concatenated_sets_are_their_blocks(template_set):
    """Two sets joined: the blocks of the whole are the parts (a jackknife or block run
    over the joined set sees each part), and sets of other points are refused by index."""
    ts, _ = template_set
    a, b = ts.block(0, 2), ts.block(1, 2)
    joined = TemplateSet.concatenate([a, b])
    for k in ("m", "dm", "d2m", "shift", "log_weight"):
        np.testing.assert_array_equal(getattr(joined, k), getattr(ts, k))
    other = TemplateSet(ts.weight, ts.points + 0.01, ts.m, ts.dm, ts.d2m, ts.shift)
    with pytest.raises(TemplateError, match="template set 1 cannot join set 0"):
        TemplateSet.concatenate([ts, other])
    with pytest.raises(TemplateError, match="no template sets"):
        TemplateSet.concatenate([])


def test_template_blocks_sum_one_block_chosen_reproducibly(template_set):
    """With template_blocks = K a target's terms are those of a method on that block
    alone; the block comes from ``block``, else the rng, else the moments' hash (the same
    on a second call); a bad block or too small blocks are refused."""
    ts, obs = template_set
    K = 3
    method = MomentMethod(ts, min_templates=10, template_blocks=K)
    rng = np.random.default_rng(5)
    img = obs[8].image
    sigma_n = np.sqrt((img ** 2).sum()) / 15.0
    noisy = Observation(img + rng.normal(0, sigma_n, img.shape),
                        weight=np.full(img.shape, sigma_n ** -2), jacobian=obs[8].jacobian,
                        psf=obs[8].psf)
    whole = MomentMethod(ts, min_templates=10).measure(noisy, ts.points).terms
    parts = []
    for j in range(K):
        res = method.measure(noisy, ts.points, block=j)
        alone = MomentMethod(ts.block(j, K), min_templates=10).measure(noisy, ts.points)
        for a, b in zip(res.terms, alone.terms, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-300)
        assert res.values["n_templates"] == alone.values["n_templates"]
        parts.append(res.terms[0])
    # equal blocks of an unweighted set: their P average to the whole set's
    np.testing.assert_allclose(np.mean(parts, axis=0), whole[0], rtol=1e-10)
    by_hash = method.measure(noisy, ts.points).terms[0]
    np.testing.assert_array_equal(by_hash, method.measure(noisy, ts.points).terms[0])
    assert any(np.array_equal(by_hash, p) for p in parts)
    drawn = method.measure(noisy, ts.points, np.random.default_rng(1)).terms[0]
    j = int(np.random.default_rng(1).integers(K))
    np.testing.assert_array_equal(drawn, parts[j])
    with pytest.raises(TemplateError, match="block must be in"):
        method.measure(noisy, ts.points, block=K)
    with pytest.raises(TemplateError, match="template_blocks"):
        MomentMethod(ts, min_templates=50, template_blocks=2)


def test_moment_method_from_config(tmp_path, template_set):
    ts, _ = template_set
    path = tmp_path / "t.fits"
    ts.write(path)
    method = MomentMethod.from_config({"templates": str(path), "sigma_cut": 5.0,
                                       "min_templates": 50})
    assert method.sigma_cut == 5.0 and len(method.templates) == len(ts)
    assert method.header()["MNTEMPL"][0] == len(ts)
    with pytest.raises(TemplateError, match="unknown moments setting"):
        MomentMethod.from_config({"templates": ts, "sigmacut": 5.0})


def test_delta_correction_is_the_estimators_delta_method(template_set):
    """The sum-form correction equals pqrshear.estimate's delta method applied to the
    per-template terms (computed here in numpy, one target, every point)."""
    from pqrshear.estimate.pergalaxy import _delta_terms, pqr_terms

    ts, obs = template_set
    cov = _target_cov(ts, obs[0], snr=15.0)
    sampler = TemplateSampler(ts, cov, sigma_cut=50.0)   # every template
    target = ts.m[5, 0, :4] + np.random.default_rng(9).multivariate_normal(np.zeros(4), cov)
    P, Qc, Rc, n_used, (P0, Q0, R0) = sampler.pqr(target, cov, return_raw=True)
    assert n_used == len(ts)
    qp_c, curv_c, _ = pqr_terms(P, Qc, Rc)
    cinv = np.linalg.inv(cov)
    lw, dlw, d2lw = ts.centroid_log_density()
    for e in range(len(ts.points)):
        d = target - ts.m[:, e, :4]
        u = d @ cinv
        L = np.exp(-0.5 * np.einsum("ta,ta->t", u, d) + lw[:, e])
        a = np.einsum("ta,tai->ti", u, ts.dm[:, e, :4]) + dlw[:, e]
        b = np.einsum("tai,ab,tbj->tij", ts.dm[:, e, :4], cinv, ts.dm[:, e, :4])
        c = np.einsum("ta,taij->tij", u, ts.d2m[:, e, :4]) + d2lw[:, e]
        p = L[None]
        q = (L[:, None] * a)[None]
        r = (L[:, None, None] * (a[:, :, None] * a[:, None, :] - b + c))[None]
        qp, curv, _ = pqr_terms(p.sum(1), q.sum(1), r.sum(1))
        rp = r.sum(1) / p.sum(1)[:, None, None]
        want_qp, want_curv = _delta_terms(p, q, r, None, p.sum(1), qp, curv, rp)
        np.testing.assert_allclose(qp_c[e], want_qp[0], rtol=1e-8)
        np.testing.assert_allclose(curv_c[e], want_curv[0], rtol=1e-8)
        np.testing.assert_allclose(Q0[e] / P0[e], qp[0], rtol=1e-10)


def test_delete_group_terms_are_the_sums_of_the_smaller_sets(template_set):
    """Each delete-one-block result equals P, Q, R of a sampler built on the set without
    that block (to rounding), and the full result equals pqr(); a block renormalised as
    if its second-moment sums scaled like P (a wrong delta correction) would fail."""
    ts, obs = template_set
    cov = _target_cov(ts, obs[0], snr=15.0)
    sampler = TemplateSampler(ts, cov, sigma_cut=50.0)   # every template
    target = ts.m[3, 0, :4] + np.random.default_rng(4).multivariate_normal(np.zeros(4), cov)
    K = 6
    (P, Q, R, n_used), (dP, dQ, dR) = sampler.pqr_delete_groups(target, cov, K)
    want = sampler.pqr(target, cov)
    assert n_used == want[3] == len(ts)
    for a, b in zip((P, Q, R), want[:3], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14 * np.abs(b).max())
    group = sampler.group_of(K)
    assert np.array_equal(np.bincount(group), np.full(K, len(ts) // K))
    for j in range(K):
        keep = group != j
        assert np.array_equal(ts.block(j, K).m, ts.m[~keep])
        sub = TemplateSet(ts.weight, ts.points, ts.m[keep], ts.dm[keep], ts.d2m[keep],
                          ts.shift[keep])
        ref = TemplateSampler(sub, cov, sigma_cut=50.0).pqr(target, cov)
        for a, b in zip((dP[j], dQ[j], dR[j]), ref[:3], strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12 * np.abs(b).max())
    # a weighted set: each smaller set renormalised to its own mean weight
    lw = np.random.default_rng(6).normal(0.0, 0.5, len(ts))
    wts = TemplateSet(ts.weight, ts.points, ts.m, ts.dm, ts.d2m, ts.shift, log_weight=lw)
    _, (dP, dQ, dR) = TemplateSampler(wts, cov, sigma_cut=50.0).pqr_delete_groups(
        target, cov, K)
    for j in range(K):
        keep = group != j
        sub = TemplateSet(ts.weight, ts.points, ts.m[keep], ts.dm[keep], ts.d2m[keep],
                          ts.shift[keep], log_weight=lw[keep])
        ref = TemplateSampler(sub, cov, sigma_cut=50.0).pqr(target, cov)
        for a, b in zip((dP[j], dQ[j], dR[j]), ref[:3], strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12 * np.abs(b).max())
    with pytest.raises(TemplateError, match="n_groups"):
        sampler.pqr_delete_groups(target, cov, 1)


def _asymmetric_galaxy():
    """An offset, sheared disk plus an offset blob: no rotation or parity symmetry."""
    return (galsim.Exponential(half_light_radius=1.5, gsparams=GSP)
            .shear(g1=0.2, g2=-0.1).shift(0.3, -0.2)
            + galsim.Gaussian(sigma=0.8, flux=0.3, gsparams=GSP).shift(-0.9, 0.5))


def test_recentred_derivatives_follow_the_moving_centre():
    """For a template without inversion symmetry the centre that zeroes the odd moments
    moves with shear: the stored derivatives are those of the re-centred moments, checked
    against 5-point finite differences (h = 0.01) of templates re-centred at each shear
    (relative error < 1e-5 for the gradient, < 1e-4 for the Hessian's diagonal; measured
    7e-9 and 1.5e-8), while the fixed-origin derivatives miss by 9.6e-4 of the gradient
    (> 3e-4 asserted: the test's power); the shift derivative of the odd moments is the
    centroid Jacobian."""
    from pqrshear.moments.moments import centroid_jacobian
    from pqrshear.moments.templates import (
        _centre_template,
        _shear_matrices,
        _shift_derivatives,
        centred_derivatives,
    )

    kd = deconvolved_transform(_obs(_asymmetric_galaxy()), WEIGHT, radius_factor=1.2)
    g0 = np.array([0.01, -0.02])
    y0, ok = _centre_template(kd, WEIGHT, g0)
    assert ok
    m0, dm, d2m = centred_derivatives(kd, WEIGHT, g0, y0)
    _, dm_fixed, _ = template_moments(kd, WEIGHT, g0, y0)
    m_y = _shift_derivatives(kd, WEIGHT, g0, y0)[0]
    # y is the unsheared shift, y = B x for a shift x of the sheared image
    B = _shear_matrices(*g0)[0]
    np.testing.assert_allclose(m_y[4:] @ B, centroid_jacobian(m0[:4]), rtol=1e-8,
                               atol=1e-10 * m0[0])

    def centred(g):
        y, conv = _centre_template(kd, WEIGHT, g)
        assert conv
        return template_moments(kd, WEIGHT, g, y, derivatives=False)[0]

    h = 0.01
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        f = [centred(g0 + s * e) for s in (-2, -1, 1, 2)]
        fd = (f[0] - 8 * f[1] + 8 * f[2] - f[3]) / (12 * h)
        fd2 = (-f[0] + 16 * f[1] - 30 * m0 + 16 * f[2] - f[3]) / (12 * h * h)
        scale = np.abs(dm[:4, i]).max()
        assert np.abs(fd[:4] - dm[:4, i]).max() < 1e-5 * scale
        assert np.abs(fd2[:4] - d2m[:4, i, i]).max() < 1e-4 * np.abs(d2m[:4, i, i]).max()
        print("centred", np.abs(fd[:4] - dm[:4, i]).max() / scale, "fixed origin",
              np.abs(fd[:4] - dm_fixed[:4, i]).max() / scale, "hessian",
              np.abs(fd2[:4] - d2m[:4, i, i]).max() / np.abs(d2m[:4, i, i]).max())
        assert np.abs(fd[:4] - dm_fixed[:4, i]).max() > 3e-4 * scale
        np.testing.assert_allclose(dm[4:, i], 0.0, atol=1e-12 * scale)
    f = {(a, b): centred(g0 + h * np.array([a, b])) for a in (-1, 1) for b in (-1, 1)}
    fd12 = (f[1, 1] - f[1, -1] - f[-1, 1] + f[-1, -1]) / (4 * h * h)
    assert np.abs(fd12[:4] - d2m[:4, 0, 1]).max() < 3e-3 * np.abs(d2m[:4, 0, 1]).max()


def test_rotated_templates_match_galsim_rotated_images():
    """Each analytic copy (turns by 0, 60, 120 deg, each with and without the parity flip
    v -> -v) against the template built from the GalSim-turned (and flipped) image, at an
    unsheared and a sheared expansion point, through a skewed WCS.

    All moments, first and second derivatives agree to < 1e-6 of each array's largest
    entry (measured on this 96-pixel stamp: m 1e-8, dm 1.6e-7, d2m 4.2e-7); shifts to
    1e-6 px.  On a 48-pixel stamp the same comparison gives dm 3.5e-6, d2m 2.2e-5: the two
    renderings sample the weight on different k-grids (the aliasing of docs/moments.md),
    which N = 12 or a larger stamp reduce; the transformation itself is exact."""
    gal = _asymmetric_galaxy()
    points = np.array([[0.0, 0.0], [0.03, -0.02]])
    n = 96
    ts = TemplateSet.from_observations([_obs(gal, n=n)], WEIGHT, points, n_min=6, n_rot=3,
                                       parity=True)
    assert len(ts) == 6
    for k, o in enumerate(orientations(3, parity=True)):
        turned = gal.transform(1.0, 0.0, 0.0, -1.0) if o.parity else gal
        turned = turned.rotate(o.theta * galsim.radians)
        direct = TemplateSet.from_observations([_obs(turned, n=n)], WEIGHT, points, n_min=1)
        for name in ("m", "dm", "d2m"):
            got, want = getattr(ts, name)[k], getattr(direct, name)[0]
            err = np.abs(got - want).max() / np.abs(want).max()
            assert err < 1e-6, (o, name, err)
        np.testing.assert_allclose(ts.shift[k], direct.shift[0], rtol=0, atol=1e-6)
    # the copies are not all the same (the test could not pass with an identity map)
    assert np.abs(ts.m[1, 0, 2:4] - ts.m[0, 0, 2:4]).max() > 0.1 * np.abs(ts.m[0, 0, 2:4]).max()


def test_rotated_set_is_isotropic_and_stored_rotations_agree():
    """The spin-2 moments of the copies average to zero at g = 0, their responses
    d(M+, Mx)/d(g1, g2) average to a multiple of the identity; with_rotations on stored
    moments equals the built copies where the points map onto themselves, and refuses
    otherwise."""
    gal = _asymmetric_galaxy()
    points = np.array([[0.0, 0.0], [0.02, 0.0], [-0.02, 0.0]])
    base = TemplateSet.from_observations([_obs(gal)], WEIGHT, points, n_min=1)
    built = TemplateSet.from_observations([_obs(gal)], WEIGHT, points, n_min=1, n_rot=2,
                                          parity=True)
    stored = base.with_rotations(2, parity=True)
    for name in ("m", "dm", "d2m", "shift"):
        np.testing.assert_allclose(getattr(stored, name), getattr(built, name), rtol=0,
                                   atol=1e-12 * np.abs(getattr(built, name)).max())
    with pytest.raises(TemplateError, match="does not hold"):
        base.with_rotations(4)
    iso = TemplateSet.from_observations([_obs(gal)], WEIGHT, points[:1], n_min=1, n_rot=4,
                                        parity=True)
    scale = np.abs(iso.m[:, 0, 2:4]).max()
    assert np.abs(iso.m[:, 0, 2:4].mean(0)).max() < 1e-12 * scale
    resp = iso.dm[:, 0, 2:4].mean(0)
    assert abs(resp[0, 1]) < 1e-12 * abs(resp[0, 0]) and abs(resp[1, 0]) < 1e-12 * abs(resp[0, 0])
    np.testing.assert_allclose(resp[0, 0], resp[1, 1], rtol=1e-12)
    with pytest.raises(TemplateError, match="positive integer"):
        orientations(0)


def test_selection_probability_is_monte_carlo_and_its_derivatives_finite_differences(
        template_set):
    """P_sel of a flux window against the fraction of 400,000 Monte Carlo targets (template
    drawn by its weight, M_F with the targets' noise) kept, within 4 binomial standard
    errors; its gradient and Hessian at zero against central differences over the points
    1e-3 away (relative error ~h^2, allowed 1e-4); a dropped target's terms are those of
    1 - P_sel.  Random template weights check the weighting."""
    from dataclasses import replace

    from pqrshear.moments import FluxSelection, dropped_terms, selection_probability

    ts, _ = template_set
    rng = np.random.default_rng(5)
    ts = replace(ts, log_weight=rng.normal(0.0, 0.5, len(ts)))
    mf = ts.m[:, 0, 0]
    sigma = 0.1 * np.median(mf)
    sel = FluxSelection(np.percentile(mf, 30), np.percentile(mf, 90))
    P, Q, R = selection_probability(ts, sel, sigma)
    w = np.exp(ts.log_weight)
    n_mc = 400_000
    pick = rng.choice(len(ts), n_mc, p=w / w.sum())
    drawn = mf[pick] + rng.normal(0.0, sigma, n_mc)
    frac = np.mean((drawn >= sel.f_min) & (drawn <= sel.f_max))
    se = np.sqrt(frac * (1 - frac) / n_mc)
    print(f"P_sel {P[0]:.5f}, Monte Carlo {frac:.5f} +- {se:.5f}")
    assert abs(P[0] - frac) < 4 * se
    h = ts.points[1, 0]
    q_fd = np.array([(P[1] - P[2]) / (2 * h), (P[3] - P[4]) / (2 * h)])
    np.testing.assert_allclose(Q[0], q_fd, rtol=0, atol=1e-4 * np.abs(Q[0]).max())
    r_fd = np.array([(Q[1] - Q[2]) / (2 * h), (Q[3] - Q[4]) / (2 * h)])
    np.testing.assert_allclose(R[0], r_fd, rtol=0, atol=1e-4 * np.abs(R[0]).max())
    Pd, Qd, Rd = dropped_terms(ts, sel, sigma)
    np.testing.assert_allclose(Pd, 1 - P)
    np.testing.assert_allclose(Qd, -Q)
    # one-sided cuts: the open bound contributes 1 or 0 and nothing else
    lower = selection_probability(ts, FluxSelection(f_min=sel.f_min), sigma)
    upper = selection_probability(ts, FluxSelection(f_max=sel.f_max), sigma)
    np.testing.assert_allclose(lower[0] + upper[0] - 1.0, P, atol=1e-12)


def test_flux_selection_refuses_bad_bounds():
    from pqrshear.moments import FluxSelection

    for lo, hi in ((1.0, 1.0), (2.0, 1.0), (np.nan, 1.0), (-np.inf, np.inf)):
        with pytest.raises(TemplateError, match="flux selection"):
            FluxSelection(lo, hi)
    sel = FluxSelection(f_min=0.5)
    assert sel.keeps(0.5) and not sel.keeps(0.49)
    assert sel.header()["SELFMAX"][0] == "inf"


def test_moment_method_gives_dropped_targets_the_selection_terms(template_set):
    """A target whose flux moment fails the cut keeps its moments, gets NOT_SELECTED (not a
    drop flag) and the P, Q, R of 1 - P_sel at its flux noise; one that passes is
    measured as without a cut; the cut is in the header."""
    from pqrshear.moments import FluxSelection, dropped_terms

    ts, obs = template_set
    img = obs[3].image
    sigma_n = np.sqrt((img ** 2).sum()) / 30.0
    noisy = Observation(img + np.random.default_rng(4).normal(0, sigma_n, img.shape),
                        weight=np.full(img.shape, 1.0 / sigma_n ** 2),
                        jacobian=obs[3].jacobian, psf=obs[3].psf)
    plain = MomentMethod(ts, min_templates=50).measure(noisy, ts.points)
    mf = plain.values["moments"][0]
    below = MomentMethod(ts, min_templates=50, selection=FluxSelection(f_min=1.01 * mf))
    res = below.measure(noisy, ts.points)
    assert res.flags & flags.NOT_SELECTED and not res.flags & flags.DEFAULT_DROP_MASK
    sigma_flux = np.sqrt(res.values["moments_cov"][0, 0])
    for got, want in zip(res.terms, dropped_terms(ts, below.selection, sigma_flux),
                         strict=True):
        np.testing.assert_array_equal(got, want)
    assert below.header()["SELFMIN"][0] == pytest.approx(1.01 * mf)
    # with template blocks a dropped target's terms are those of its block
    blocked = MomentMethod(ts, min_templates=10, selection=below.selection,
                           template_blocks=3)
    res = blocked.measure(noisy, ts.points, block=2)
    for got, want in zip(res.terms, dropped_terms(ts.block(2, 3), below.selection,
                                                  sigma_flux), strict=True):
        np.testing.assert_array_equal(got, want)
    assert res.values["n_templates"] == len(ts.block(2, 3))
    above = MomentMethod(ts, min_templates=50, selection=FluxSelection(f_min=0.99 * mf))
    kept = above.measure(noisy, ts.points)
    assert not kept.flags & flags.NOT_SELECTED
    for got, want in zip(kept.terms, plain.terms, strict=True):
        np.testing.assert_array_equal(got, want)
    with pytest.raises(TemplateError, match="FluxSelection"):
        MomentMethod(ts, min_templates=50, selection=(0.0, 1.0))
