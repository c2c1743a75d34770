"""pqrshear: Bayesian weak-lensing shear from galaxy images.

The method of Bernstein & Armstrong (2014) as implemented for pixelized images by
Sheldon (2014): Gaussian-mixture galaxy models convolved with a fitted PSF, likelihood
sampling of each galaxy, and the ensemble shear from the shape prior's P, Q and R.

The user's chain, in order::

    obs = Observation(image, weight, Jacobian(...), psf=Observation(psf_image))
    fit = fit_galaxy(obs, "exp", JointPrior.paper(), "isample", rng)    # flags, never raises
    terms = galaxy_pqr(BAPrior(0.3), fit.samples.g[:, 0], fit.samples.g[:, 1],
                       weights=fit.samples.weights, correction="jackknife")
    sums = PQRSums.from_galaxies(terms)                                 # add across galaxies
    shear, cov = sums.shear()

Subpackages: :mod:`.gmix` (mixtures, likelihood), :mod:`.priors`, :mod:`.fitting`,
:mod:`.estimate` (the BA14 estimator), :mod:`.sim` (ring-test simulations),
:mod:`.campaign` (simulation campaigns), :mod:`.data` (real data), :mod:`.config`,
:mod:`.runtime` (executors, resumable runs), :mod:`.io`.
"""

__version__ = "0.2.0"

from . import errors, flags  # noqa: E402  (light: no numpy)

#: public names and the submodule each comes from, imported on first use so that
#: ``pqrshear --help`` and ``--version`` do not load numba, scipy or astropy
_LAZY = {
    "GalaxyPQR": "estimate", "PQRSums": "estimate", "galaxy_pqr": "estimate",
    "iterate_shear": "estimate", "jackknife_shear": "estimate", "shear_from_pqr": "estimate",
    "GalaxyFit": "fitting", "fit_galaxy": "fitting", "fit_psf": "fitting",
    "GMix": "gmix",
    "Jacobian": "jacobian",
    "Observation": "observation", "ObservationList": "observation",
    "BAPrior": "priors", "CenterPrior": "priors", "FlatPrior": "priors",
    "JointPrior": "priors", "LogNormalPrior": "priors",
}
_SUBMODULES = {"campaign", "config", "data", "estimate", "fitting", "gmix", "io",
               "jacobian", "observation", "plots", "priors", "runtime", "shapes", "sim"}


def __getattr__(name):
    import importlib

    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    elif name in _SUBMODULES:  # ``import pqrshear; pqrshear.sim...`` as before
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | _SUBMODULES)


__all__ = [
    "Observation", "ObservationList", "Jacobian", "GMix",
    "fit_galaxy", "fit_psf", "GalaxyFit",
    "JointPrior", "BAPrior", "CenterPrior", "LogNormalPrior", "FlatPrior",
    "galaxy_pqr", "GalaxyPQR", "PQRSums", "shear_from_pqr", "iterate_shear",
    "jackknife_shear",
    "errors", "flags", "__version__",
]
