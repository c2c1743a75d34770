"""Priors: the shape prior with its shear derivatives (P, Q, R) for BA14.

``ShapePrior`` is the interface any shape prior implements (generic finite-difference
P, Q, R); ``BAPrior`` is the BA14 prior with analytic, compiled P, Q, R.
"""

from .shape import BAPrior, ShapePrior

# Non-shape priors (centre, size, flux: priors/nonshape.py) are added here by their
# author; keep this list of exports in sync with __all__.

__all__ = ["ShapePrior", "BAPrior"]
