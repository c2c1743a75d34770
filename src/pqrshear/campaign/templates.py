"""A campaign's template set (``method: moments``): drawn, built and kept in its directory.

With ``moments.templates: auto`` a campaign draws its templates from the population it
simulates, independently of its targets: ``moments.n_templates`` galaxies from the stream
``SeedSequence(seed, spawn_key=TEMPLATE_SPAWN_KEY)`` (no pair's stream: those have
two-element keys, :mod:`pqrshear.campaign.plan`), each rendered without noise at zero
shear by the simulation's backend on its nominal PSF and pixel grid (drawn with the
pixel), and made
into ``moments.rotations x (1 + moments.parity)`` templates at the expansion points of
both halves of the campaign (the stencil about ``+shear`` and, with ``sim.paired_shear``,
about ``-shear``).  The set is built once, before the first task, into
``DIR/templates.fits`` (:data:`TEMPLATE_FILE`); every task, in any process, reads that
file (once per process: :func:`pqrshear.moments.method.load_templates`), and a resumed
or extended campaign reuses it.  The file records the hash of what it was built from
(:func:`build_key`); a file that does not match the campaign's configuration is refused by
name, never rebuilt over.

With a path instead of ``auto`` the campaign measures with that set, checked against its
points and weight before any task runs.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time

import numpy as np

from ..config import Config
from ..config.moments import AUTO, MOMENTS_METHOD
from ..errors import RunError
from ..observation import Observation

__all__ = ["TEMPLATE_FILE", "TEMPLATE_SPAWN_KEY", "template_rng", "campaign_points",
           "population_observations", "build_campaign_templates", "build_key",
           "campaign_method_context", "check_given_templates"]

#: the template set of a campaign with ``moments.templates: auto``, in its directory
TEMPLATE_FILE = "templates.fits"
#: the spawn key of the templates' stream (one element: no pair's key, which has two)
TEMPLATE_SPAWN_KEY = (2**40,)


def template_rng(seed: int) -> np.random.Generator:
    """The templates' generator: ``SeedSequence(seed, spawn_key=TEMPLATE_SPAWN_KEY)``."""
    return np.random.default_rng(np.random.SeedSequence(int(seed),
                                                        spawn_key=TEMPLATE_SPAWN_KEY))


def campaign_points(config: Config) -> np.ndarray:
    """Every expansion point a campaign measures at: the ``+shear`` half's stencil, then
    (``sim.paired_shear``) the ``-shear`` half's points it does not share
    (:meth:`pqrshear.config.Config.expansion_points`)."""
    return config.expansion_points()


def _template_spec(config: Config):
    """The simulation of the templates: the campaign's population, PSF and pixels, without
    noise, shear, masks or other exposures."""
    from .task import sim_spec

    return sim_spec(config).replace(s2n=math.inf, shear=(0.0, 0.0), psf_noise=0.0,
                                    mask_fraction=0.0, n_epochs=1, wcs_distortion=0.0)


def population_observations(config: Config, n: int, rng: np.random.Generator):
    """``n`` noiseless, unsheared galaxies of the campaign's population with their PSF
    (module notes), as Observations."""
    from ..shapes import g_to_e
    from ..sim.backends import get_backend
    from ..sim.noise import psf_observation, weight_sigma
    from ..sim.ring import sample_population

    spec = _template_spec(config)
    draws = sample_population(spec, n, rng)
    backend = get_backend(spec)
    psf = psf_observation(spec)
    weight = np.full(spec.shape, 1.0 / weight_sigma(spec) ** 2)
    for i in range(n):
        g1, g2 = float(draws["g1"][i]), float(draws["g2"][i])
        e1, e2 = g_to_e(g1, g2)
        T_round = float(draws["T"][i]) * math.sqrt(1.0 - float(e1 * e1 + e2 * e2))
        image = backend.galaxy(g1, g2, T_round, float(draws["flux"][i]),
                               float(draws["v"][i]), float(draws["u"][i]))
        yield Observation(image, weight, spec.jacobian, psf=psf)


def build_key(config: Config) -> str:
    """16 hex digits identifying what an ``auto`` template set is built from: the seed,
    the population's settings, the points and the ``moments`` build settings."""
    d = config.science_dict()
    what = {"seed": config.seed, "sim": d["sim"], "points": campaign_points(config).tolist(),
            "moments": config.moments.build_settings()}
    for key in ("n_pairs", "s2n", "shear", "paired_shear", "psf_noise", "mask_fraction",
                "n_epochs", "noise_cancel", "wcs_distortion", "epoch_psf_T_scatter",
                "epoch_psf_shape_sd"):
        what["sim"].pop(key, None)  # not part of the templates' simulation
    text = json.dumps(what, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def build_campaign_templates(config: Config, path, overwrite: bool = False):
    """Draw, build and write the ``auto`` template set of a campaign to ``path``.

    Returns
    -------
    (TemplateSet, BuildReport, float)
        The set, what went into it, and the seconds it took.
    """
    from ..moments.build import build_templates, write_templates

    m = config.moments
    t0 = time.perf_counter()
    obs = population_observations(config, m.n_templates, template_rng(config.seed))
    ts, report = build_templates(obs, m.weight(), campaign_points(config), n_rot=m.rotations,
                                 parity=m.parity, n_min=m.min_templates)
    write_templates(ts, path, {"source": "campaign population", "galaxies": report.n_used,
                               "rotations": m.rotations, "parity": m.parity,
                               "settings": build_key(config)}, overwrite=overwrite)
    return ts, report, time.perf_counter() - t0


def check_given_templates(config: Config) -> None:
    """With ``method: moments`` and a template file given (not ``auto``), its checks
    (count, weight, points) before a campaign directory is touched."""
    if config.method == MOMENTS_METHOD and config.moments.templates != AUTO:
        from ..moments.method import MomentMethod

        MomentMethod.from_config(config, templates=os.path.abspath(config.moments.templates))


def campaign_method_context(config: Config, path, notes: list | None = None,
                            say=None) -> dict:
    """What a campaign's tasks add to their configuration to build the method: for
    ``method: moments`` the template file (built here for ``templates: auto`` when the
    directory ``path`` has none; checked against the configuration otherwise).  ``notes``
    gets a line on what was built, ``say(text)`` one before the build starts.

    Raises
    ------
    RunError
        ``DIR/templates.fits`` was built from other settings (names them and the fix).
    TemplateError
        Too few templates, or a given set at other points or with another weight.
    """
    if config.method != MOMENTS_METHOD:
        return {}
    from ..moments.build import read_build_info
    from ..moments.method import MomentMethod

    m = config.moments
    if m.templates == AUTO:
        file = os.path.join(os.fspath(path), TEMPLATE_FILE)
        if os.path.exists(file):
            got = read_build_info(file).get("settings")
            if got != build_key(config):
                raise RunError(f"{file} was built from other settings (seed, sim.* of the "
                               "population, expansion points or moments.sigma, N, "
                               "n_templates, rotations, parity) than this configuration's; "
                               "run in a new directory (a template set is never rebuilt "
                               "over)", value=file)
        else:
            if say is not None:
                say(f"building the template set: {m.n_templates} galaxies x {m.rotations} "
                    f"turns{' x 2 (parity)' if m.parity else ''} into {file}")
            _, report, secs = build_campaign_templates(config, file)
            if notes is not None:
                notes.append(f"templates: {report.summary()} in {secs:.1f} s, written to "
                             f"{file}")
    else:
        file = os.path.abspath(m.templates)
    MomentMethod.from_config(config, templates=file)  # count, weight and points checked
    return {"templates": file}
