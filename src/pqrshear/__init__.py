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

from . import errors, flags  # noqa: E402
from .estimate import (  # noqa: E402
    GalaxyPQR,
    PQRSums,
    galaxy_pqr,
    iterate_shear,
    jackknife_shear,
    shear_from_pqr,
)
from .fitting import GalaxyFit, fit_galaxy, fit_psf  # noqa: E402
from .gmix import GMix  # noqa: E402
from .jacobian import Jacobian  # noqa: E402
from .observation import Observation, ObservationList  # noqa: E402
from .priors import BAPrior, CenterPrior, FlatPrior, JointPrior, LogNormalPrior  # noqa: E402

__all__ = [
    "Observation", "ObservationList", "Jacobian", "GMix",
    "fit_galaxy", "fit_psf", "GalaxyFit",
    "JointPrior", "BAPrior", "CenterPrior", "LogNormalPrior", "FlatPrior",
    "galaxy_pqr", "GalaxyPQR", "PQRSums", "shear_from_pqr", "iterate_shear",
    "jackknife_shear",
    "errors", "flags", "__version__",
]
