"""Selection on the flux moment, inside the likelihood (BA14's selection term).

A target is kept when its measured flux moment ``M_F`` lies in ``[f_min, f_max]``.  For a
template ``t`` sheared by ``g`` the measured ``M_F`` is normal about ``m_F,t(g)`` with the
target's variance ``sigma_F^2`` (the centroid density integrates to one over the
moments, ``docs/moments.md``), so

    P_sel(g) = sum_t w_t [Phi(b_max) - Phi(b_min)] / sum_t w_t,
    b = (f - m_F,t(g)) / sigma_F,

with, for each bound, ``d Phi(b) = -phi(b) dm_F / sigma_F`` and ``d2 Phi(b) = -b phi(b)
dm_F dm_F^T / sigma_F^2 - phi(b) d2m_F / sigma_F``.  With a fixed set of placed stamps the
likelihood is the product of the kept targets' densities (not renormalised by the cut)
and of ``1 - P_sel(g)`` for each dropped one; a dropped target's P, Q, R are therefore
those of ``1 - P_sel`` and enter the sums like any other's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from ..errors import TemplateError
from .templates import TemplateSet

__all__ = ["FluxSelection", "selection_probability", "dropped_terms"]

_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)


@dataclass(frozen=True)
class FluxSelection:
    """Keep targets whose flux moment ``M_F`` lies in ``[f_min, f_max]`` (sky units of
    the moments; either bound may be infinite)."""

    f_min: float = -np.inf
    f_max: float = np.inf

    def __post_init__(self):
        lo, hi = float(self.f_min), float(self.f_max)
        if np.isnan(lo) or np.isnan(hi) or not lo < hi:
            raise TemplateError(f"a flux selection needs f_min < f_max, got [{lo}, {hi}]",
                                (lo, hi))
        if np.isinf(lo) and np.isinf(hi):
            raise TemplateError("a flux selection needs at least one finite bound",
                                (lo, hi))
        object.__setattr__(self, "f_min", lo)
        object.__setattr__(self, "f_max", hi)

    def keeps(self, flux_moment: float) -> bool:
        """Whether a target with this measured ``M_F`` is kept."""
        return self.f_min <= flux_moment <= self.f_max

    def header(self) -> dict:
        """FITS header cards that say which cut a catalog was measured with."""
        def card(v):
            return repr(v) if np.isinf(v) else v
        return {"SELFMIN": (card(self.f_min), "kept: flux moment M_F >= this"),
                "SELFMAX": (card(self.f_max), "kept: flux moment M_F <= this")}


def selection_probability(templates: TemplateSet, selection: FluxSelection,
                          sigma_flux: float):
    """``P_sel`` (E,), its shear gradient (E, 2) and Hessian (E, 2, 2) at every expansion
    point, averaged over all templates with their population weights.

    Parameters
    ----------
    templates : TemplateSet
    selection : FluxSelection
    sigma_flux : float
        The targets' noise r.m.s. of ``M_F`` (``sqrt(C_FF)``).
    """
    if not sigma_flux > 0:
        raise TemplateError(f"sigma_flux must be positive, got {sigma_flux}", sigma_flux)
    w = np.exp(templates.log_weight)
    w = w / w.sum()
    mf = templates.m[..., 0]                 # (n, E)
    dmf = templates.dm[..., 0, :]            # (n, E, 2)
    d2mf = templates.d2m[..., 0, :, :]       # (n, E, 2, 2)
    P = np.zeros(mf.shape[1])
    Q = np.zeros(mf.shape[1:] + (2,))
    R = np.zeros(mf.shape[1:] + (2, 2))
    for bound, sign in ((selection.f_max, 1.0), (selection.f_min, -1.0)):
        if np.isinf(bound):
            # Phi(+inf) = 1 and Phi(-inf) = 0, with no shear derivatives
            P += sign * (1.0 if bound > 0 else 0.0)
            continue
        b = (bound - mf) / sigma_flux
        phi = _INV_SQRT_2PI * np.exp(-0.5 * b * b)
        P += sign * (w[:, None] * ndtr(b)).sum(axis=0)
        Q += sign * np.einsum("t,te,tei->ei", w, -phi / sigma_flux, dmf)
        R += sign * (np.einsum("t,te,tei,tej->eij", w, -b * phi / sigma_flux ** 2, dmf, dmf)
                     + np.einsum("t,te,teij->eij", w, -phi / sigma_flux, d2mf))
    return P, Q, R


def dropped_terms(templates: TemplateSet, selection: FluxSelection, sigma_flux: float):
    """P, Q, R of a dropped target: those of ``1 - P_sel``."""
    P, Q, R = selection_probability(templates, selection, sigma_flux)
    return 1.0 - P, -Q, -R
