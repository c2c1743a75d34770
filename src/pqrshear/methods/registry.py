"""The registry of measurement methods: name -> factory(config) -> MeasurementMethod.

A configuration selects its method by name only (key ``method``, default ``"fit"``;
``"moments"``: BA14's Fourier moments with templates, :mod:`pqrshear.moments`); the
built-in methods are listed here with factories that import their module on first use,
and a program (or a test) adds its own in-process with :func:`register_method`.  Process
pools and Dask workers import pqrshear afresh: a method registered at run time is seen in
this process only (``run.n_workers: 1``), a built-in one everywhere.
"""

from __future__ import annotations

from collections.abc import Callable

from ..errors import PqrshearValueError, check_name

__all__ = ["METHODS", "DEFAULT_METHOD", "register_method", "method_names", "make_method"]

#: the method a configuration without ``method`` uses
DEFAULT_METHOD = "fit"


def _model_fit(config):
    from .fit import ModelFitMethod

    return ModelFitMethod.from_config(config)


def _moments(config, templates=None):
    from ..moments.method import MomentMethod

    return MomentMethod.from_config(config, templates=templates)


#: registry name -> ``factory(config, **context) -> MeasurementMethod`` (context: what a
#: command adds to the configuration, e.g. the template set a campaign built)
METHODS: dict[str, Callable] = {"fit": _model_fit, "moments": _moments}


def register_method(name: str, factory: Callable, replace: bool = False) -> None:
    """Add a measurement method under ``name``.

    Parameters
    ----------
    name : str
        The registry key (the configuration's ``method``).
    factory : callable
        ``factory(config) -> MeasurementMethod`` for a campaign or measure configuration.
    replace : bool
        Allow replacing a registered method (otherwise a taken name is an error).

    Raises
    ------
    PqrshearValueError
        ``name`` is not a non-empty identifier-like string, is taken, or ``factory`` is
        not callable.
    """
    if not (isinstance(name, str) and name.replace("_", "").replace("-", "").isalnum()):
        raise PqrshearValueError("a method name must be letters, digits, '_' or '-'",
                                 value=name)
    if not callable(factory):
        raise PqrshearValueError(f"the factory of method {name!r} is not callable",
                                 value=factory)
    if name in METHODS and not replace:
        raise PqrshearValueError(f"method {name!r} is registered already (replace=True "
                                 "to replace it)", value=name)
    METHODS[name] = factory


def method_names() -> tuple:
    """The registered method names."""
    return tuple(METHODS)


def make_method(config, name: str | None = None, **context):
    """The method a configuration selects (``config.method``, or ``name``), built for it.

    ``context`` goes to the factory (only when given: a factory of one argument serves
    every command that adds none), e.g. ``templates=`` for ``"moments"``.

    Raises
    ------
    UnknownChoiceError
        No method of that name is registered (:mod:`pqrshear.errors`).
    """
    name = getattr(config, "method", DEFAULT_METHOD) if name is None else name
    check_name("measurement method", name, METHODS)
    method = METHODS[name](config, **context) if context else METHODS[name](config)
    if getattr(method, "name", None) != name:
        raise PqrshearValueError(f"the factory of method {name!r} built a method named "
                                 f"{getattr(method, 'name', None)!r}", value=name)
    return method
