"""The built-in unit-pixel priors are refused, before anything is fitted, on data in other
units (0.26-0.27 arcsec pixels), and kept on unit pixels or when the user set the priors;
a T prior set by hand must state its size variable (``prior.size``), which ``fit-prior``
writes beside its T prior."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import BOX, PBOX, blob, meds_hdus, write
from pqrshear import Jacobian, Observation
from pqrshear.config import load_config, load_measure_config
from pqrshear.data import MEDSFile, measure_file, open_stamps, write_stamps
from pqrshear.data.cli import main_measure
from pqrshear.data.prior_units import data_scales, prior_units_problem, uses_default_T_prior
from pqrshear.errors import ConfigError


def _stamps(path, scale, psf_sigma_pix=1.4, n=3, psf_box=PBOX):
    """Blob stamps on a square Jacobian of ``scale`` per pixel (sigma in pixels)."""
    rng = np.random.default_rng(1)
    obs = []
    for _ in range(n):
        jac = Jacobian((BOX - 1) / 2, (BOX - 1) / 2, dvdrow=scale, dvdcol=0.0, dudrow=0.0,
                       dudcol=scale)
        c = (psf_box - 1) / 2
        psf_im = blob((psf_box, psf_box), c, c, psf_sigma_pix, 1.0)
        psf = Observation(psf_im, jacobian=jac.with_origin(c, c))
        im = blob((BOX, BOX), (BOX - 1) / 2, (BOX - 1) / 2, 2.0) + rng.normal(0, 0.1,
                                                                             (BOX, BOX))
        obs.append(Observation(im, np.full(im.shape, 100.0), jac, psf=psf))
    write_stamps(path, obs)
    return path


def test_the_data_scales_are_the_jacobian_and_the_psf_moments(tmp_path):
    with open_stamps(_stamps(tmp_path / "a.fits", 0.26)) as src:
        scale, psf_T, n = data_scales(src)
    # a Gaussian of sigma 1.4 pixels: T = 2 sigma^2, in arcsec^2 (truncated at 11x11)
    assert n == 3 and scale == pytest.approx(0.26)
    assert psf_T == pytest.approx(2 * (1.4 * 0.26) ** 2, rel=0.05)


def test_default_priors_on_arcsec_pixels_are_refused_before_fitting(tmp_path):
    meds = tmp_path / "t.meds.fits"
    write(meds_hdus(n=4), meds)
    cfg = load_measure_config(overrides={"run.progress": False})
    assert uses_default_T_prior(cfg)
    with MEDSFile(meds) as m:
        text = prior_units_problem(cfg, m, {"epochs": "single"})
    assert "for unit pixels" in text and "fit-prior" in text and "--config" in text
    with pytest.raises(ConfigError, match="default priors are for unit pixels") as err:
        measure_file(meds, tmp_path / "c.fits", cfg, workers=1)
    assert err.value.key == "prior.T_mean" and "\n" not in str(err.value)
    assert not (tmp_path / "c.fits").exists() and not (tmp_path / "c.fits.parts").exists()
    # priors set by the user, or off (a deep field for fit-prior): not this check's business
    with MEDSFile(meds) as m:
        for over in ({"prior.T_mean": 0.3, "prior.T_sd": 0.1, "prior.size": "det"},
                     {"prior.T_mean": None}):
            assert prior_units_problem(cfg.replace(over), m, {"epochs": "single"}) is None


def test_default_priors_on_unit_pixels_are_kept(tmp_path):
    cfg = load_measure_config()
    with open_stamps(_stamps(tmp_path / "u.fits", 1.0)) as src:
        assert prior_units_problem(cfg, src) is None
    # unit pixels, but a PSF far larger than the prior's T: 2 (5.5)^2 = 60.5 > 10 x 4
    with open_stamps(_stamps(tmp_path / "w.fits", 1.0, psf_sigma_pix=5.5, psf_box=45)) as src:
        assert "for unit pixels" in prior_units_problem(cfg, src)


HAND_T = {"prior.T_mean": 0.27, "prior.T_sd": 0.08}


def test_a_hand_set_T_prior_without_its_size_is_refused_in_one_line(tmp_path, capsys):
    with pytest.raises(ConfigError, match="prior.size: det or area") as err:
        load_measure_config(overrides=HAND_T)
    assert err.value.key == "prior.size" and "fit-prior" in str(err.value)
    assert "\n" not in str(err.value)
    # the command: exit 2 with that line, before the input is read or anything written
    meds = tmp_path / "t.meds.fits"
    write(meds_hdus(n=2), meds)
    args = [str(meds), "--out", str(tmp_path / "c.fits"), "--no-progress"]
    assert main_measure(args + [f"--set={k}={v}" for k, v in HAND_T.items()]) == 2
    msg = capsys.readouterr().err.strip()
    assert "prior.size" in msg and "fit-prior" in msg and len(msg.splitlines()) == 1
    assert not (tmp_path / "c.fits").exists() and not (tmp_path / "c.fits.parts").exists()
    # replace() validates too: no way around it from Python
    stated = load_measure_config(overrides={**HAND_T, "prior.size": "det"})
    with pytest.raises(ConfigError, match="prior.size"):
        stated.replace({"prior.size": None})


def test_the_size_fit_prior_wrote_stays_with_its_T_prior(tmp_path):
    prior = tmp_path / "prior.yaml"  # what fit-prior writes: the size beside the T prior
    prior.write_text("prior:\n  T_mean: 0.27\n  T_sd: 0.08\n  flux_mean: 90.0\n"
                     "  flux_sd: 30.0\n  shape_sigma: 0.25\n  size: det\n")
    cfg = load_measure_config(prior, overrides={"prior.T_mean": 0.3})
    assert cfg.size_variable == "det" and cfg.joint_prior().size_variable == "det"
    assert load_measure_config(prior).hash() != load_measure_config(
        prior, overrides={"prior.size": "area"}).hash()


def test_the_size_left_unset_is_area_where_no_T_prior_is_set_by_hand():
    default = load_measure_config()
    assert default.prior.size is None and default.size_variable == "area"
    assert default.joint_prior().size_variable == "area"
    # the same science, and hash, as the explicit area the default was before
    assert default.hash() == load_measure_config(overrides={"prior.size": "area"}).hash()
    assert load_measure_config(overrides={"prior.T_mean": None}).size_variable == "area"
    # a campaign states it (its default: sim, the simulation's own size variable)
    assert load_config().prior.size == "sim"
    with pytest.raises(ConfigError, match="must be stated in a campaign"):
        load_config(overrides={"prior.size": None})
