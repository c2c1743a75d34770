"""Gaussian-mixture tables of the galaxy models (Hogg & Lang 2013, ngmix normalisation).

Component ``i`` of a model with flux ``F`` and size ``T`` has flux ``F p_i`` and size
``T f_i`` with the common shape.  ``sum(p) = 1`` and ``sum(p f) = 1``, so the mixture's
flux is ``F`` and its second moment ``T``.  The dev table is the one without ngmix's
historical 1.025 rescaling of ``f``.
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelError, UnknownModelError

__all__ = ["MODELS", "model_table", "bulge_disk_table", "bulge_disk_name", "BULGE_R50_RATIO",
           "T_OVER_R50_SQ", "NPARS", "merge_narrow", "merge_error"]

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
        raise UnknownModelError(
            f"unknown model {model!r}; choose one of {sorted(MODELS)} or 'bd:F' (a bulge "
            "fraction F)", model, known=tuple(MODELS)
        ) from None


def merge_error(table, k: int, size: float) -> float:
    """The error measure of merging the ``k`` narrowest components of ``table``.

    ``sum_i p_i (f_i - F)^2 size^2`` over them, with ``F`` their flux-weighted mean size
    factor and ``size`` the largest galaxy ``T`` considered over the smallest variance of
    the PSF (the smallest eigenvalue of its components' covariances).  Their flux
    fraction times the variance of their sizes ``T f_i``, over that variance squared: the
    fourth-moment change the merge makes after the convolution.  On noiseless fits of exp
    and dev galaxies of shape (0.3, 0.1) through a round Gaussian PSF with the pixel's box,
    with ``size`` from the galaxy's own ``T`` (1/4 to 3 times the PSF's), it bounds the
    shape error: ``|dg| / |g|`` was 0.15 to 0.97 times it (``tests/test_merge.py``).
    Below a quarter of the PSF's ``T`` it does not (2 times at 0.07, 5 times at 0.024,
    for dev); :func:`~pqrshear.fitting.galaxy.sampler_table` takes ``T`` at least 4 times
    the PSF's.
    """
    p, f = np.asarray(table[0]), np.asarray(table[1])
    idx = np.argsort(f, kind="stable")[:k]
    pk, fk = p[idx], f[idx]
    total = float(np.sum(pk))
    if not total > 0.0:
        return 0.0
    fbar = float(np.sum(pk * fk) / total)
    return float(np.sum(pk * (fk - fbar) ** 2)) * size * size


def merge_narrow(table, size: float, tol: float) -> np.ndarray:
    """``table`` with its narrowest components merged into one where the PSF hides them.

    The merged component keeps their flux and second moment (``sum p`` and ``sum p f``),
    so the model's flux and ``T`` are exact; what changes is the profile's inner shape
    below the PSF's scale, by :func:`merge_error`.  The most components are merged whose
    error is at most ``tol``; none if even two exceed it, or if ``tol`` is 0.  Components
    without flux are dropped first (they contribute nothing).

    Parameters
    ----------
    table : array (2, ncomp)
        A model table (:func:`model_table`).
    size : float
        The largest galaxy ``T`` the fit may reach over the PSF's smallest variance
        (both in sky units); the error grows as its square.
    tol : float
        Bound on :func:`merge_error`, >= 0.

    Returns
    -------
    array (2, m)
        The merged component first (if any), then the others in their order.
    """
    table = np.asarray(table, dtype=np.float64)
    table = table[:, table[0] != 0.0]  # components without flux (bd:0, bd:1): exactly nothing
    if not (np.isfinite(tol) and tol >= 0.0):
        raise ModelError(f"merge tolerance must be finite and >= 0, got {tol!r}", tol)
    if not (np.isfinite(size) and size > 0.0):
        raise ModelError(f"merge size must be finite and positive, got {size!r}", size)
    n = table.shape[1]
    k = 1
    while k < n - 1 and merge_error(table, k + 1, size) <= tol:
        k += 1
    if k < 2:
        return table
    order = np.argsort(table[1], kind="stable")
    merged, rest = order[:k], np.sort(order[k:])
    pm = float(np.sum(table[0, merged]))
    fm = float(np.sum(table[0, merged] * table[1, merged]) / pm)
    return _table(np.r_[pm, table[0, rest]], np.r_[fm, table[1, rest]])
