"""Building a template set for a command: usable stamps in, a checked file out.

:func:`build_templates` turns deep (noiseless or much deeper) stamps into a
:class:`~pqrshear.moments.TemplateSet`: stamps the moments cannot use (a PSF whose
transform is too small, too many masked pixels, a weight too narrow for the pixels) are
left out and counted by reason instead of stopping the build, and a set with fewer than
``n_min`` templates is refused saying how many are needed.  :func:`write_templates`
writes it with what it was built from (the header keys ``TB*``: source, galaxies, turns,
parity, and a hash of the settings that :func:`read_build_info` returns), atomically and
never over an existing file unless asked.  The data side (a MEDS or stamp file,
:mod:`pqrshear.data.templates`) and the simulation side (the campaign's population,
:mod:`pqrshear.campaign.templates`) supply the stamps.
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from .. import flags as F
from ..errors import ObservationError, OutputFileError, TemplateError
from .moments import KSigmaWeight, deconvolved_transform
from .templates import MIN_TEMPLATES, TemplateSet, _radius_factor, orientations

__all__ = ["BuildReport", "build_templates", "write_templates", "read_build_info"]


@dataclass
class BuildReport:
    """What :func:`build_templates` used and left out.

    Attributes
    ----------
    n_stamps : int
        Stamps offered.
    n_used : int
        Stamps made into templates (each gives ``copies`` templates).
    copies : int
        Templates per stamp (``rotations x (1 + parity)``).
    skipped : Counter
        Stamps left out, by reason (the moments' flag names, or the error).
    """

    n_stamps: int = 0
    n_used: int = 0
    copies: int = 1
    skipped: Counter = field(default_factory=Counter)

    @property
    def n_templates(self) -> int:
        return self.n_used * self.copies

    def summary(self) -> str:
        text = (f"{self.n_templates} templates from {self.n_used} of {self.n_stamps} stamps "
                f"({self.copies} per stamp)")
        if self.skipped:
            text += "; left out: " + ", ".join(f"{n} {why}" for why, n in
                                                self.skipped.most_common())
        return text


def _usable(obs, weight, radius_factor, cache) -> str:
    """'' when the moments can use ``obs`` as a template, else why not."""
    try:
        kd = deconvolved_transform(obs, weight, radius_factor=radius_factor, psf_cache=cache)
    except ObservationError as exc:
        return type(exc).__name__ + (": PSF" if "PSF" in str(exc) else "")
    return F.flags_to_string(int(kd.flags)) if kd.flags else ""


def build_templates(observations, weight: KSigmaWeight, points, n_rot: int = 1,
                    parity: bool = False, n_min: int = MIN_TEMPLATES,
                    limit: int | None = None) -> tuple[TemplateSet, BuildReport]:
    """A template set from deep stamps, leaving out those the moments cannot use.

    Parameters
    ----------
    observations : iterable of Observation or None
        Deep stamps with their PSFs (None: a stamp that could not be read, counted).
    weight : KSigmaWeight
    points : array (E, 2)
        Expansion points (the measurement's).
    n_rot, parity :
        Copies of each stamp (:meth:`TemplateSet.from_observations`).
    n_min : int
        Fewest templates (all copies counted).
    limit : int, optional
        Use at most this many stamps (the first usable ones).

    Raises
    ------
    TemplateError
        Fewer than ``n_min`` templates: the message says how many stamps were usable and
        how many templates are needed.
    """
    copies = len(orientations(n_rot, parity))
    points = np.asarray(points, dtype=np.float64)
    rf = _radius_factor(np.concatenate([points @ o.shear_map.T
                                        for o in orientations(n_rot, parity)]))
    report = BuildReport(copies=copies)
    used, cache = [], {}
    for obs in observations:
        if limit is not None and len(used) >= limit:
            break
        report.n_stamps += 1
        if obs is None:
            report.skipped["unreadable"] += 1
            continue
        if hasattr(obs, "__getitem__") and not hasattr(obs, "image"):  # several exposures
            obs = obs[0]
        why = _usable(obs, weight, rf, cache)
        if why:
            report.skipped[why] += 1
            continue
        used.append(obs)
    report.n_used = len(used)
    if report.n_templates < n_min:
        need = -(-n_min // copies)
        raise TemplateError(f"{report.summary()}: at least {n_min} templates are needed "
                            f"(moments.min_templates), i.e. {need} usable stamps at "
                            f"{copies} per stamp; give a larger deep sample (or more "
                            "--rotations)", report.n_templates)
    ts = TemplateSet.from_observations(used, weight, points, n_min=n_min, n_rot=n_rot,
                                       parity=parity)
    return ts, report


#: header keys of a template file that say what it was built from
_INFO_KEYS = {"source": ("TBSOURCE", "what the templates were built from"),
              "galaxies": ("TBNGAL", "stamps (galaxies) made into templates"),
              "rotations": ("TBNROT", "turns of each stamp"),
              "parity": ("TBPARITY", "each stamp also mirrored"),
              "settings": ("TBHASH", "hash of the settings the set was built with")}


def write_templates(templates: TemplateSet, path, info: dict | None = None,
                    overwrite: bool = False) -> None:
    """:meth:`TemplateSet.write` with what the set was built from (keys of ``info``:
    ``source``, ``galaxies``, ``rotations``, ``parity``, ``settings``), atomically.

    Raises
    ------
    OutputFileError
        ``path`` exists and not ``overwrite``, or cannot be written.
    """
    from astropy.io import fits

    path = os.path.abspath(os.fspath(path))
    if os.path.exists(path) and not overwrite:
        raise OutputFileError(f"{path} exists; give --overwrite to replace it", path)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        templates.write(tmp, overwrite=True)
        with fits.open(tmp, mode="update") as hdul:
            hdr = hdul[0].header
            for key, value in (info or {}).items():
                name, comment = _INFO_KEYS[key]
                hdr[name] = (str(value)[-68:] if isinstance(value, str) else value, comment)
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputFileError(f"cannot write {path}: {exc.strerror or exc}", path) from None
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def read_build_info(path) -> dict:
    """What :func:`write_templates` recorded (missing keys left out)."""
    from astropy.io import fits

    with fits.open(os.fspath(path)) as hdul:
        hdr = hdul[0].header
        return {k: hdr[name] for k, (name, _) in _INFO_KEYS.items() if name in hdr}
