"""The Fourier-moment measurement method (registry name ``"moments"``).

It measures a stamp's moments (:func:`~pqrshear.moments.measure_moments`) and turns them
into P, Q, R at the expansion points with a template set
(:class:`~pqrshear.moments.pqr.TemplateSampler`); it returns them directly as the
result's ``terms``.  The seam (``pqrshear.methods``) owns :class:`MethodResult`.

A configuration selects it with ``method: moments`` and sets it up in its ``moments``
section (:mod:`pqrshear.config.moments`); :meth:`MomentMethod.from_config` reads the
template file once per process (:func:`load_templates`), so that process-pool and Dask
workers share one copy per file instead of receiving it with every task.  A set built at
more expansion points than a measurement asks for (a paired-shear campaign's two
stencils) serves each request with the points asked for (:meth:`MomentMethod.measure`).
"""

from __future__ import annotations

import hashlib
import os
import zlib
from typing import ClassVar

import numpy as np

from .. import flags as F
from ..errors import ObservationError, TemplateError
from ..io.columns import Column
from ..methods.base import MethodResult
from ._kernels import within_cut
from .moments import KSigmaWeight, measure_moments
from .pqr import TemplateSampler
from .selection import FluxSelection, dropped_terms
from .templates import MIN_TEMPLATES, TemplateSet

__all__ = ["MomentMethod", "config_points", "CORRECTIONS", "DEFAULT_SIGMA_CUT", "DEFAULT_MIN_USED",
           "load_templates", "points_index", "templates_at", "templates_digest"]

#: the finite-template corrections of the ratios (None: plain)
CORRECTIONS = ("delta", None)
#: templates farther than this many sigma at every expansion point are not summed
DEFAULT_SIGMA_CUT = 6.0
#: a target summing fewer templates is flagged FEW_TEMPLATES
DEFAULT_MIN_USED = 5

_CACHE: dict = {}
_CACHE_SIZE = 2


def load_templates(path) -> TemplateSet:
    """The template set of a file written by :meth:`TemplateSet.write`, read once per
    process while the file is unchanged (same size and modification time).

    Raises
    ------
    InputFileError
        Missing or not a template file (names the file).
    """
    path = os.path.abspath(os.fspath(path))
    try:
        st = os.stat(path)
        key = (path, st.st_size, st.st_mtime_ns)
    except OSError:
        key = None
    ts = _CACHE.get(key) if key is not None else None
    if ts is None:
        ts = TemplateSet.read(path)
        if key is not None:
            while len(_CACHE) >= _CACHE_SIZE:
                _CACHE.pop(next(iter(_CACHE)))
            _CACHE[key] = ts
    return ts


def points_index(templates: TemplateSet, points) -> np.ndarray:
    """Where each of ``points`` is among the set's expansion points.

    Raises
    ------
    TemplateError
        A point the set does not hold (the set names its points and the request).
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise TemplateError(f"points must have shape (E, 2), got {points.shape}", points)
    dist = np.abs(points[:, None, :] - templates.points[None, :, :]).max(axis=2)
    idx = dist.argmin(axis=1) if len(templates.points) else np.zeros(len(points), int)
    if not len(templates.points) or not np.all(dist[np.arange(len(points)), idx] < 1e-12):
        raise TemplateError("the templates were built at other expansion points "
                            f"({templates.points.tolist()}) than asked for "
                            f"({points.tolist()}); rebuild them at these", points)
    return idx


def templates_at(templates: TemplateSet, points) -> TemplateSet:
    """The set at ``points``, a selection of its own expansion points (itself when they
    are all of them, in order)."""
    idx = points_index(templates, points)
    if len(idx) == len(templates.points) and np.array_equal(idx, np.arange(len(idx))):
        return templates
    return TemplateSet(templates.weight, templates.points[idx], templates.m[:, idx],
                       templates.dm[:, idx], templates.d2m[:, idx], templates.shift[:, idx],
                       log_weight=templates.log_weight)


def templates_digest(templates: TemplateSet) -> str:
    """16 hex digits of the sha256 of a set's weight, points, moments and population
    weights (identifies the set a catalog was measured with)."""
    h = hashlib.sha256()
    h.update(repr((templates.weight.sigma, templates.weight.N)).encode())
    for a in (templates.points, templates.m, templates.dm, templates.d2m,
              templates.log_weight):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


#: flags after which the moments cannot be used (no terms are computed)
_FATAL = F.BAD_INPUT | F.MOMENTS_PSF_SMALL | F.MOMENTS_MASKED | F.MOMENTS_NO_CENTRE


class MomentMethod:
    """BA14's Fourier moments with a template set.

    Parameters
    ----------
    templates : TemplateSet
        Built with the targets' weight at the measurement's expansion points (or more:
        :meth:`measure` uses those it is asked for).
    weight : KSigmaWeight, optional
        The targets' weight; default the templates'.  Its sigma and N must be theirs
        (``max_deconv`` and ``max_masked`` may differ).
    sigma_cut : float
        Templates farther than this many sigma from a target at every point are skipped.
    min_templates : int
        The set must have at least this many templates.
    min_used : int
        A target that sums fewer templates is flagged ``FEW_TEMPLATES`` (kept).
    correction : {"delta", None}
        Remove the first-order bias of the ratios Q/P and QQ^T/P^2 - R/P that a finite
        template set leaves (:func:`~pqrshear.moments.pqr.delta_corrected`).
    selection : FluxSelection, optional
        Keep targets whose flux moment passes this cut; the others get the P, Q, R of a
        dropped target (``1 - P_sel``, :mod:`pqrshear.moments.selection`) and the flag
        ``NOT_SELECTED``, and stay in the ensemble.
    template_blocks : int
        Sum each target over one of this many consecutive blocks of the set (BFD's
        subsampling): the cost of a set ``template_blocks`` times smaller, while over many
        targets every block is used, so the shear's error from the finite sample is the
        whole set's.  Each block must hold ``min_templates``.  Default 1 (the whole set).
    """

    name: ClassVar[str] = "moments"

    def __init__(self, templates: TemplateSet, weight: KSigmaWeight | None = None,
                 sigma_cut: float = DEFAULT_SIGMA_CUT, min_templates: int = MIN_TEMPLATES,
                 min_used: int = DEFAULT_MIN_USED, correction: str | None = "delta",
                 selection: FluxSelection | None = None, template_blocks: int = 1):
        if not isinstance(templates, TemplateSet):
            raise TemplateError(f"templates must be a TemplateSet, got "
                                f"{type(templates).__name__}", templates)
        templates.require(min_templates)
        self.templates = templates
        self.weight = templates.weight if weight is None else weight
        templates.check_compatible(self.weight, templates.points)
        if not sigma_cut > 0:
            raise TemplateError(f"sigma_cut must be positive, got {sigma_cut}", sigma_cut)
        self.sigma_cut = float(sigma_cut)
        self.min_used = int(min_used)
        if correction not in CORRECTIONS:
            raise TemplateError(f"correction must be None or 'delta', got {correction!r}",
                                correction)
        self.correction = correction
        if selection is not None and not isinstance(selection, FluxSelection):
            raise TemplateError(f"selection must be a FluxSelection, got "
                                f"{type(selection).__name__}", selection)
        self.selection = selection
        blocks = int(template_blocks)
        if blocks != template_blocks or blocks < 1 or len(templates) // blocks < min_templates:
            raise TemplateError(
                f"template_blocks must be a positive integer that leaves each block at "
                f"least min_templates ({min_templates}) of the {len(templates)} templates, "
                f"got {template_blocks}", template_blocks)
        self.template_blocks = blocks
        self._dropped: dict = {}
        self._samplers: dict = {}
        self._sets: dict = {}
        self._sampler: TemplateSampler | None = None
        self._psf_cache: dict = {}

    @classmethod
    def from_config(cls, config, templates=None) -> MomentMethod:
        """Build from a campaign or measure configuration, or from a mapping.

        Parameters
        ----------
        config : Config, MeasureConfig or mapping
            A configuration: its ``moments`` section (:mod:`pqrshear.config.moments`).  A
            mapping: ``templates`` (a TemplateSet or the path of a file written by
            :meth:`TemplateSet.write`), and optionally ``sigma_cut``, ``min_templates``,
            ``min_used``, ``max_deconv``, ``max_masked``, ``correction``,
            ``template_blocks``.
        templates : TemplateSet or path, optional
            Instead of the configuration's ``moments.templates`` (a campaign passes the
            set it built for ``templates: auto``).

        The weight's sigma and N are the templates'; a configuration that names others is
        refused.

        Raises
        ------
        TemplateError
            No template set, too few templates, or another weight than the set's.
        """
        if hasattr(config, "moments"):
            method = cls._from_section(config.moments, templates)
            try:
                method.check_points(config_points(config))
            except TemplateError as exc:
                raise TemplateError(f"moments.templates "
                                    f"{_name(templates or config.moments.templates)}: "
                                    f"{exc.message}", exc.value) from None
            return method
        config = dict(config)
        known = {"templates", "sigma_cut", "min_templates", "min_used", "max_deconv",
                 "max_masked", "correction", "template_blocks"}
        unknown = sorted(set(config) - known)
        if unknown:
            raise TemplateError(f"unknown moments setting(s) {unknown}; known: "
                                f"{sorted(known)}", unknown)
        if templates is not None:
            config["templates"] = templates
        if "templates" not in config:
            raise TemplateError("the moments method needs 'templates' (a template file)",
                                None)
        templates = _template_set(config["templates"])
        tw = templates.weight
        weight = KSigmaWeight(sigma=tw.sigma, N=tw.N,
                              max_deconv=config.get("max_deconv", tw.max_deconv),
                              max_masked=config.get("max_masked", tw.max_masked))
        return cls(templates, weight, sigma_cut=config.get("sigma_cut", DEFAULT_SIGMA_CUT),
                   min_templates=config.get("min_templates", MIN_TEMPLATES),
                   min_used=config.get("min_used", DEFAULT_MIN_USED),
                   correction=config.get("correction", "delta"),
                   template_blocks=config.get("template_blocks", 1))

    @classmethod
    def _from_section(cls, section, templates=None) -> MomentMethod:
        source = section.templates if templates is None else templates
        if source is None or (isinstance(source, str) and source == "auto"):
            raise TemplateError(
                "method moments needs a template set: set moments.templates to a file "
                "written by `pqrshear templates DEEP --out FILE` (measure: --templates "
                "FILE)" + ("; 'auto' is built by pqrshear run into the campaign directory"
                           if source == "auto" else ""), source)
        ts = _template_set(source)
        tw = ts.weight
        for key, value, own in (("sigma", section.sigma, tw.sigma), ("N", section.N, tw.N)):
            if value is not None and not np.isclose(float(value), float(own), rtol=1e-12,
                                                    atol=0.0):
                raise TemplateError(
                    f"moments.{key} is {value:g} but the templates ({_name(source)}) were "
                    f"built with {key} {own:g}: remove moments.{key} to use theirs, or "
                    "build templates with this weight", value)
        weight = KSigmaWeight(sigma=tw.sigma, N=tw.N, max_deconv=section.max_deconv,
                              max_masked=section.max_masked)
        return cls(ts, weight, sigma_cut=section.sigma_cut,
                   min_templates=section.min_templates, min_used=section.min_used,
                   correction=section.correction, selection=section.selection(),
                   template_blocks=section.template_blocks)

    def check_points(self, points) -> None:
        """:class:`TemplateError` unless the set holds every one of ``points``."""
        points_index(self.templates, points)

    def columns(self) -> list[Column]:
        return [
            Column("moments", "f8", (6,), doc="Fourier moments M_F, M_R, M_+, M_x, M_X, M_Y "
                                              "at the centre (pqrshear.moments)"),
            Column("moments_cov", "f8", (4, 4), doc="noise covariance of M_F, M_R, M_+, M_x"),
            Column("moments_cov_odd", "f8", (2, 2), doc="noise covariance of M_X, M_Y"),
            Column("moments_shift", "f8", (2,), unit="sky",
                   doc="centre (u, v) where M_X = M_Y = 0, from the Jacobian's origin"),
            Column("n_templates", "i8", doc="templates summed for P, Q, R (within the sigma "
                                            "cut at some expansion point)"),
            Column("masked_fraction", "f8", doc="fraction of zero-weight pixels"),
        ]

    def header(self) -> dict:
        return {"MWSIGMA": (self.weight.sigma, "moments: k-sigma weight sigma (sky)"),
                "MWN": (self.weight.N, "moments: k-sigma weight power N"),
                "MSIGCUT": (self.sigma_cut, "moments: template sigma cut"),
                "MNTEMPL": (len(self.templates), "moments: templates in the set"),
                "MNBLOCK": (self.template_blocks, "moments: blocks, one summed per target"),
                "MCORR": (str(self.correction), "moments: template ratio-bias correction"),
                "MTMPLSHA": (_digest(self.templates), "moments: sha256 of the template set "
                                                      "(16 hex)"),
                **({} if self.selection is None else self.selection.header())}

    def _values(self, mom=None, n_used=0):
        nan = np.nan
        if mom is None:
            return {"moments": np.full(6, nan), "moments_cov": np.full((4, 4), nan),
                    "moments_cov_odd": np.full((2, 2), nan), "moments_shift": np.full(2, nan),
                    "n_templates": 0, "masked_fraction": nan}
        return {"moments": np.concatenate([mom.even, mom.odd]), "moments_cov": mom.cov_even,
                "moments_cov_odd": mom.cov_odd, "moments_shift": mom.shift,
                "n_templates": int(n_used), "masked_fraction": mom.masked_fraction}

    def block_set(self, points, block: int = 0) -> TemplateSet:
        """The templates a target in ``block`` is summed over, at ``points`` (the whole set
        with ``template_blocks = 1``); built once per points and block."""
        key = (np.asarray(points, dtype=np.float64).tobytes(), int(block))
        ts = self._sets.get(key)
        if ts is None:
            ts = templates_at(self.templates, points)
            if self.template_blocks > 1:
                ts = ts.block(int(block), self.template_blocks)
            self._sets[key] = ts
        return ts

    def _sampler_at(self, points, cov, block=0) -> TemplateSampler:
        """The sampler of the set (or of its ``block``) at ``points`` (built with ``cov``
        as its reference on first use); also kept as ``_sampler``, the last one used."""
        key = (np.asarray(points, dtype=np.float64).tobytes(), block)
        sampler = self._samplers.get(key)
        if sampler is None:
            sampler = self._samplers[key] = TemplateSampler(self.block_set(points, block),
                                                            cov, self.sigma_cut)
        self._sampler = sampler
        return sampler

    def _within_cut(self, sampler, target, cov) -> np.ndarray:
        """The candidates of the k-d tree within ``sigma_cut`` of the target in its own
        metric at some point: which templates are summed does not depend on the tree's
        reference covariance (the first target's), so a row does not depend on which
        objects a process measured before it."""
        cand = sampler.candidates(target, cov)
        if not len(cand):
            return cand
        keep = np.empty(len(cand), dtype=np.int64)
        n = within_cut(np.ascontiguousarray(target, dtype=np.float64),
                       np.ascontiguousarray(np.linalg.inv(cov)),
                       np.ascontiguousarray(sampler.templates.m), cand,
                       float(self.sigma_cut) ** 2, keep)
        return np.sort(keep[:n])  # one summation order, whatever the tree's

    def measure(self, obs, points, rng=None, block: int | None = None) -> MethodResult:
        """Moments of ``obs`` and their P, Q, R at ``points`` (some or all of the
        templates' points).

        With ``template_blocks = K > 1`` the sum runs over one block of the set
        (:meth:`TemplateSet.block`): ``block`` if given (the same for the members of a
        ring pair, say), else drawn from ``rng``, else chosen by a hash of the target's
        moments (so that it is reproducible); otherwise ``rng`` and ``block`` are not used.

        Raises
        ------
        TemplateError
            ``points`` the template set does not hold (a setting, not an object's problem).
        """
        return self._measure(obs, points, 0, rng, block)[0]

    def measure_delete_groups(self, obs, points, n_groups: int, rng=None,
                              block: int | None = None):
        """:meth:`measure`, and the target's P, Q, R with each of ``n_groups`` blocks of
        the template set left out (:meth:`TemplateSampler.pqr_delete_groups`, at the cost
        of one template sum): their spread over a catalog is the shear's error from the
        finite template set.

        Returns
        -------
        result : MethodResult
        deleted : tuple or None
            ``(P (K, E), Q (K, E, 2), R (K, E, 2, 2))``; None where the result has no
            terms or the target was not selected (a dropped target's ``1 - P_sel`` is
            left out of this error).
        """
        return self._measure(obs, points, int(n_groups), rng, block)

    def _block(self, even, rng, block) -> int:
        K = self.template_blocks
        if block is not None:
            if not 0 <= int(block) < K:
                raise TemplateError(f"block must be in [0, {K}), got {block}", block)
            return int(block)
        if K == 1:
            return 0
        if rng is not None:
            return int(rng.integers(K))
        return zlib.crc32(np.ascontiguousarray(even, dtype=np.float64).tobytes()) % K

    def _measure(self, obs, points, n_groups, rng=None, block=None):
        points_index(self.templates, points)
        if not hasattr(obs, "image"):   # an ObservationList
            if len(obs) != 1:
                return MethodResult(F.BAD_INPUT, "the moment method measures one exposure; "
                                    f"got {len(obs)}", self._values(), n_epochs=0), None
            obs = obs[0]
        if not obs.has_psf:
            return MethodResult(F.NO_PSF, "the moment method needs the PSF image",
                                self._values()), None
        try:
            mom = measure_moments(obs, self.weight, psf_cache=self._psf_cache)
        except ObservationError as exc:   # the PSF cannot be used with this stamp
            return MethodResult(F.PSF_BAD_IMAGE, str(exc), self._values()), None
        if mom.flags & _FATAL:
            return MethodResult(mom.flags, mom.message, self._values(mom)), None
        block = self._block(mom.even, rng, block)
        if self.selection is not None and not self.selection.keeps(mom.even[0]):
            return self._not_selected(mom, points, block), None
        sampler = self._sampler_at(points, mom.cov_even, block)
        cand = self._within_cut(sampler, mom.even, mom.cov_even)
        deleted = None
        if n_groups:
            if self.correction != "delta":
                raise TemplateError("the template jackknife needs correction='delta'",
                                    self.correction)
            (P, Q, R, n_used), deleted = sampler.pqr_delete_groups(
                mom.even, mom.cov_even, n_groups, cand=cand)
        else:
            P, Q, R, n_used = sampler.pqr(mom.even, mom.cov_even, cand=cand,
                                          correction=self.correction)
        flags, msgs = mom.flags, [mom.message] if mom.message else []
        if n_used < self.min_used:
            flags |= F.FEW_TEMPLATES
            msgs.append(f"only {n_used} templates within {self.sigma_cut:g} sigma "
                        f"(fewer than {self.min_used})")
        if not np.all(P > 0):
            flags |= F.P_NONPOSITIVE
            msgs.append("P = 0 at some expansion point: no template near the target")
        return MethodResult(flags, "; ".join(msgs), self._values(mom, n_used),
                            terms=(P, Q, R)), deleted


    def _not_selected(self, mom, points, block=0) -> MethodResult:
        """A dropped target's result: the terms of ``1 - P_sel`` at its flux noise, over
        the set (or the block) a kept target would have been summed over."""
        sigma_flux = float(np.sqrt(mom.cov_even[0, 0]))
        key = (np.asarray(points, dtype=np.float64).tobytes(), sigma_flux, block)
        terms = self._dropped.get(key)
        if terms is None:
            if len(self._dropped) > 256:
                self._dropped.clear()
            terms = self._dropped[key] = dropped_terms(self.block_set(points, block),
                                                       self.selection, sigma_flux)
        msg = (f"flux moment {mom.even[0]:.4g} outside the selection "
               f"[{self.selection.f_min:g}, {self.selection.f_max:g}]")
        return MethodResult(mom.flags | F.NOT_SELECTED, msg,
                            self._values(mom, len(self.block_set(points, block))),
                            terms=terms)

def config_points(config) -> np.ndarray:
    """Every expansion point a configuration measures at (its ``expansion_points()``: a
    measurement's stencil, or a campaign's, both halves with ``sim.paired_shear``)."""
    return np.asarray(config.expansion_points(), dtype=np.float64)


def _name(source) -> str:
    return os.fspath(source) if isinstance(source, (str, os.PathLike)) else "the given set"


def _template_set(source) -> TemplateSet:
    return source if isinstance(source, TemplateSet) else load_templates(source)


_DIGESTS: dict = {}


def _digest(templates: TemplateSet) -> str:
    got = _DIGESTS.get(id(templates))
    if got is None or got[0] is not templates:
        if len(_DIGESTS) >= 4:
            _DIGESTS.clear()
        got = _DIGESTS[id(templates)] = (templates, templates_digest(templates))
    return got[1]
