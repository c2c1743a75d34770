"""Old configuration keys, and the layout in which configuration hashes are taken.

Two things outlive a change of the schema:

* **What users wrote.**  A key that was renamed keeps working: :func:`upgrade` moves it to
  its new place and warns (``FutureWarning``, shown by default) naming the new key.
* **What was committed.**  A campaign directory is identified by the hash of its science
  configuration, and a committed campaign must be resumable and extensible.  The hash is
  therefore taken of the configuration in the *format-1 layout* (:func:`hash_form`): keys
  added since are left out at the value that reproduces the format-1 results
  (:data:`HASH_NEUTRAL`), renamed values are written the old way, and removed keys are
  written with the value they always had.  Any other value changes the hash, as it changes
  the results.
"""

from __future__ import annotations

import copy
import warnings

from ..errors import ConfigError
from .schema import get_dotted, pop_dotted, set_dotted

__all__ = ["upgrade", "hash_form", "HASH_NEUTRAL", "RENAMED", "PqrshearFutureWarning"]


class PqrshearFutureWarning(FutureWarning):
    """A configuration key or value that will stop working; the message names the new one."""


#: keys added after campaigns were committed, with the value that reproduces those
#: campaigns: at that value a key is left out of the hash
HASH_NEUTRAL: dict[str, object] = {
    "fit.pixel_integration": 0,
    "estimate.center": "truth",
    "sim.paired_shear": False,
    "prior.size": "T",
    "sim.psf": "gauss",
    "sim.psf_beta": 3.5,
    "sim.psf_shape": [0.0, 0.0],
    "sim.psf_noise": 0.0,
    "fit.psf_fit": "em",
    "fit.psf_maxiter": None,
    "fit.psf_tol": None,
    "sim.n_epochs": 1,
    "sim.epoch_psf_T_scatter": 0.1,
    "sim.epoch_psf_shape_sd": 0.02,
    "sim.wcs_distortion": 0.0,
    "sim.mask_fraction": 0.0,
    "sim.bulge_fraction": 0.3,
    "fit.isample.shuffle": False,
    "fit.isample.boundary_width": None,
    "fit.merge_tol": None,
    "fit.isample.target": "likelihood",
    "method": "fit",
}

#: flags added after campaigns were committed (left out of ``estimate.drop_flags`` in the
#: hash: no campaign written before them could set them)
NEW_FLAGS = ("PSF_BAD_IMAGE", "BAD_WEIGHT", "EMPTY_IMAGE")

#: old key -> new key (moved unchanged), per command
RENAMED: dict[str, dict[str, str]] = {
    "measure": {
        "fit.n_samples": "fit.isample.n_samples",
        "fit.df": "fit.isample.df",
        "fit.scale": "fit.isample.scale",
        "fit.defensive": "fit.isample.defensive",
    },
    "campaign": {},
}


def _warn(message: str) -> None:
    warnings.warn(message, PqrshearFutureWarning, stacklevel=4)


def upgrade(data: dict | None, command: str) -> dict:
    """A copy of a user's nested configuration with old keys moved to their new names.

    Parameters
    ----------
    data : dict or None
        Parsed YAML or overrides, not yet validated.
    command : {"campaign", "measure"}

    Raises
    ------
    ConfigError
        ``run.measure`` set to a function: configuration files cannot name code.
    """
    data = copy.deepcopy(data) if isinstance(data, dict) else data
    if not isinstance(data, dict):
        return data
    for old, new in RENAMED.get(command, {}).items():
        sentinel = object()
        value = pop_dotted(data, old, sentinel)
        if value is sentinel:
            continue
        if get_dotted(data, new, sentinel) is not sentinel:
            raise ConfigError(f"config keys '{old}' (old name) and '{new}' are both given; "
                              f"keep '{new}'", value=value, key=old)
        _warn(f"config key '{old}' is now '{new}'")
        set_dotted(data, new, value)
    est = data.get("estimate")
    if command == "measure" and isinstance(est, dict) and isinstance(est.get("expand"),
                                                                     (list, tuple)):
        # measurements used estimate.expand for the stencil centre
        if "center" in est:
            raise ConfigError("config keys 'estimate.expand' (old name of the stencil centre) "
                              "and 'estimate.center' are both given; keep 'estimate.center'",
                              value=est["expand"], key="estimate.expand")
        _warn("config key 'estimate.expand' as the stencil centre [s1, s2] is now "
              "'estimate.center' (estimate.expand names the estimate reported)")
        est["center"] = est.pop("expand")
    run = data.get("run")
    if isinstance(run, dict) and "measure" in run:
        value = run.pop("measure")
        if value is not None:
            raise ConfigError("config key 'run.measure': a configuration file is data and "
                              "cannot name code; pass measure= to run_campaign(), or "
                              "--measure MODULE:FUNCTION on the command line",
                              value=value, key="run.measure")
    return data


def hash_form(science: dict) -> dict:
    """A campaign's science configuration in the format-1 layout, for its hash.

    Parameters
    ----------
    science : dict
        :meth:`~pqrshear.config.Config.science_dict`.  A ``prior`` section whose every
        key takes the simulated population's value (``sim``) is left out: format 1 had no
        ``prior`` section and always did so.
    """
    d = copy.deepcopy(science)
    if get_dotted(d, "estimate.expand") == "center":
        set_dotted(d, "estimate.expand", "truth")
    for key, value in HASH_NEUTRAL.items():
        if get_dotted(d, key, object()) == value:
            pop_dotted(d, key)
    drop = get_dotted(d, "estimate.drop_flags", None)
    if isinstance(drop, list):
        # flags added later were never set in a campaign written before them
        set_dotted(d, "estimate.drop_flags", [f for f in drop if f not in NEW_FLAGS])
    prior = d.get("prior")
    if isinstance(prior, dict) and all(v == "sim" for v in prior.values()):
        d.pop("prior")
    if isinstance(d.get("run"), dict):
        d["run"]["measure"] = None
    return d
