"""Gaussian-mixture tables of the galaxy models (Hogg & Lang 2013, ngmix normalisation).

Component ``i`` of a model with flux ``F`` and size ``T`` has flux ``F p_i`` and size
``T f_i`` with the common shape.  ``sum(p) = 1`` and ``sum(p f) = 1``, so the mixture's
flux is ``F`` and its second moment ``T``.  The dev table is the one without ngmix's
historical 1.025 rescaling of ``f``.
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelError

__all__ = ["MODELS", "model_table", "bulge_disk_table", "bulge_disk_name", "BULGE_R50_RATIO",
           "T_OVER_R50_SQ", "NPARS"]

NPARS = 6  # (v, u, g1, g2, T, flux)

_EXP_P = [0.00061601229677880041, 0.0079461395724623237, 0.053280454055540001,
          0.21797364640726541, 0.45496740582554868, 0.26521634184240478]
_EXP_F = [0.002467115141477932, 0.018147435573256168, 0.07944063151366336,
          0.27137669897479122, 0.79782256866993773, 2.1623306025075739]

_DEV_P = [6.5288960012625658e-05, 0.00044199216814302695, 0.0020859587871659754,
          0.0075913681418996841, 0.02260266219257237, 0.056532254390212859,
          0.11939049233042602, 0.20969545753234975, 0.29254151133139222,
          0.28905301416582552]
_DEV_F = [2.9934935706271918e-07, 3.4651596338231207e-06, 2.4807910570562753e-05,
          1.4307404300535354e-04, 7.2753169298239500e-04, 3.4582464394427260e-03,
          1.6086645440719100e-02, 7.7006776775654429e-02, 4.1012562102501476e-01,
          2.9812509778548648e+00]


def _table(p, f):
    t = np.array([p, f], dtype=np.float64)
    t.setflags(write=False)
    return t


#: name -> array of shape (2, ncomp): row 0 the flux fractions p, row 1 the size factors f
MODELS: dict[str, np.ndarray] = {
    "gauss": _table([1.0], [1.0]),
    "exp": _table(_EXP_P, _EXP_F),
    "dev": _table(_DEV_P, _DEV_F),
}

#: T / r50^2 of the round mixtures (r50: half-light radius); see FACTS.md
T_OVER_R50_SQ = {"gauss": 1.4427, "exp": 2.0912, "dev": 6.3249}


#: the bulge's half-light radius over the disk's in the bulge + disk models
BULGE_R50_RATIO = 0.5


def bulge_disk_table(bulge_fraction: float) -> np.ndarray:
    """The (2, 16) table of a de Vaucouleurs bulge and an exponential disk of one shape,
    the bulge with flux fraction ``bulge_fraction`` and :data:`BULGE_R50_RATIO` times the
    disk's half-light radius; normalised like the others (``T`` the flux-weighted trace of
    the two, ``sum(p f) = 1``)."""
    fb = float(bulge_fraction)
    if not 0.0 <= fb <= 1.0:
        raise ModelError(f"bulge fraction must be in [0, 1], got {bulge_fraction!r}", fb)
    t_disk = T_OVER_R50_SQ["exp"]
    t_bulge = T_OVER_R50_SQ["dev"] * BULGE_R50_RATIO**2
    t_all = fb * t_bulge + (1.0 - fb) * t_disk  # T over the disk's r50^2
    exp, dev = MODELS["exp"], MODELS["dev"]
    p = np.concatenate([(1.0 - fb) * exp[0], fb * dev[0]])
    f = np.concatenate([exp[1] * t_disk / t_all, dev[1] * t_bulge / t_all])
    return _table(p, f)


def bulge_disk_name(fraction: float) -> str:
    """The model name of the bulge + disk of bulge fraction ``fraction`` (``"bd:F"``,
    which :func:`model_table` reads back exactly)."""
    return f"bd:{float(fraction)!r}"


def model_table(model: str) -> np.ndarray:
    """The (2, ncomp) table of ``model``; :class:`ModelError` for an unknown name.

    Besides :data:`MODELS`, ``"bd:F"`` is the bulge + disk of bulge fraction ``F``
    (:func:`bulge_disk_table`).
    """
    if isinstance(model, str) and model.startswith("bd:"):
        try:
            fraction = float(model[3:])
        except ValueError:
            raise ModelError(f"model {model!r}: 'bd:' must be followed by the bulge "
                             "fraction, e.g. 'bd:0.3'", model) from None
        try:
            return bulge_disk_table(fraction)
        except ModelError as exc:
            raise ModelError(f"model {model!r}: {exc}", model) from None
    try:
        return MODELS[model]
    except (KeyError, TypeError):
        raise ModelError(
            f"unknown model {model!r}; choose one of {sorted(MODELS)} or 'bd:F' (a bulge "
            "fraction F)", model
        ) from None
