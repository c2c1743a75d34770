"""pqrshear: Bayesian weak-lensing shear from galaxy images.

The method of Bernstein & Armstrong (2014) as implemented for pixelized images by
Sheldon (2014): Gaussian-mixture galaxy models convolved with a fitted PSF, likelihood
sampling of each galaxy, and the ensemble shear from the shape prior's P, Q and R.
"""

from . import errors, flags
from .gmix import GMix
from .jacobian import Jacobian
from .observation import Observation

__version__ = "0.1.0"

__all__ = ["GMix", "Jacobian", "Observation", "errors", "flags", "__version__"]
