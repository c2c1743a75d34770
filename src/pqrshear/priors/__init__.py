"""Priors: the shape prior with its shear derivatives (P, Q, R) for BA14.

``ShapePrior`` is the interface any shape prior implements (generic finite-difference
P, Q, R); ``BAPrior`` is the BA14 prior with analytic, compiled P, Q, R.  The
non-shape priors (centre, size, flux) and their combination ``JointPrior`` live in
:mod:`.nonshape`; ``FullPrior`` (:mod:`.full`) is the prior of every parameter the shear
changes, the shape and the size, with its P, Q, R.
"""

from .full import SIZE_VARIABLES, FullPrior
from .nonshape import CenterPrior, FlatPrior, GaussianPrior, JointPrior, LogNormalPrior
from .shape import BAPrior, ShapePrior

__all__ = ["ShapePrior", "BAPrior", "FullPrior", "SIZE_VARIABLES", "CenterPrior", "FlatPrior",
           "GaussianPrior",
           "JointPrior", "LogNormalPrior"]
