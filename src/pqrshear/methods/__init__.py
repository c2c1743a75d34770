"""Measurement methods: the seam between an object's pixels and its catalog row.

A method (:class:`MeasurementMethod`) turns an object's observations into a
:class:`MethodResult` (flags, message, its own columns, and shape samples or P, Q, R);
campaigns and ``pqrshear measure`` build the method their configuration names
(:func:`make_method`, key ``method``), call :meth:`~MeasurementMethod.measure` for every
object and write the rows through one schema (:mod:`.rows`).  Built in: ``"fit"``, the
model fit (:class:`ModelFitMethod`), and ``"moments"``, Fourier moments with templates
(:class:`pqrshear.moments.MomentMethod`, imported on first use).
``docs/measurement_seam.md`` shows how to add one.
"""

from .base import MeasurementMethod, MethodResult
from .fit import ModelFitMethod
from .registry import DEFAULT_METHOD, METHODS, make_method, method_names, register_method

__all__ = ["MeasurementMethod", "MethodResult", "ModelFitMethod", "METHODS", "DEFAULT_METHOD",
           "make_method", "method_names", "register_method"]
