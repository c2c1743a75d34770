"""The measurement seam: what a method returns for one object, and what a method is.

A *measurement method* turns one object's observations into a :class:`MethodResult`: its
flags and message, its own catalog columns (``values``) and either likelihood samples of
the shape, from which the shared estimator
(:func:`~pqrshear.estimate.pergalaxy.terms_at_points`, with the ratio-bias correction)
makes P, Q, R at the expansion points,
or the terms P, Q, R themselves.  Campaign tasks and ``pqrshear measure`` call every
method the same way, :meth:`MeasurementMethod.measure`, and write its rows through one
catalog schema (:mod:`.rows`); neither asks which method it has.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from ..errors import PqrshearValueError

__all__ = ["MethodResult", "MeasurementMethod"]


@dataclass
class MethodResult:
    """What a method measured for one object.

    Attributes
    ----------
    flags : int
        Bits of :mod:`pqrshear.flags` (0: clean).
    message : str
        Why the object is flagged, naming the problem ("" when clean).
    values : dict
        The method's own catalog columns (names from its ``columns()``); a column left
        out is NaN (floats) or 0.
    samples : tuple or None
        ``(g1, g2, weights, T)``: shape samples of the likelihood (times the non-shape
        priors), their weights (None: equal) and size samples (None where the size does
        not enter P, Q, R).  The shared estimator turns them into P, Q, R.
    terms : tuple or None
        Instead of samples: ``(P (E,), Q (E, 2), R (E, 2, 2))`` at the expansion points
        the method was given (a method that computes them itself).
    n_epochs : int
        Exposures the measurement used (one stamp: 1; nothing usable: 0).
    epoch_flags : ndarray of int or None
        Per exposure given: 0 where it was used, else why not; None when all were used.
    """

    flags: int
    message: str = ""
    values: dict = field(default_factory=dict)
    samples: tuple | None = None
    terms: tuple | None = None
    n_epochs: int = 1
    epoch_flags: np.ndarray | None = None

    def __post_init__(self):
        if self.samples is not None and self.terms is not None:
            raise PqrshearValueError("a MethodResult holds samples or terms, not both",
                                     value=self.flags)
        if self.samples is not None and len(self.samples) != 4:
            raise PqrshearValueError("MethodResult.samples must be (g1, g2, weights, T)",
                                     value=len(self.samples))
        if self.terms is not None and len(self.terms) != 3:
            raise PqrshearValueError("MethodResult.terms must be (P, Q, R)",
                                     value=len(self.terms))

    @property
    def n_samples(self) -> int:
        """Shape samples held (0: none)."""
        return 0 if self.samples is None else int(np.size(self.samples[0]))

    @property
    def measured(self) -> bool:
        """True when there are samples or terms to enter the estimator."""
        return self.terms is not None or self.n_samples > 0


@runtime_checkable
class MeasurementMethod(Protocol):
    """A way to measure P, Q, R of one object (the model fit, Fourier moments ...).

    Built from a configuration by its registry factory (:mod:`.registry`).
    """

    #: the registry name, also the configuration's ``method`` and the header's MEASMETH
    name: ClassVar[str]

    def columns(self) -> list:
        """Its own catalog columns (:class:`pqrshear.io.columns.Column`)."""

    def header(self) -> dict:
        """Its own header keys, ``{KEY: (value, comment)}``, each with one meaning."""

    def measure(self, obs, points: np.ndarray, rng: np.random.Generator) -> MethodResult:
        """Measure one object: an Observation or ObservationList, at the (E, 2) expansion
        shears ``points``, drawing random numbers from ``rng`` only; never raises for a
        bad object (problems are flags)."""
