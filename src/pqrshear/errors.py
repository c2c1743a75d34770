"""The pqrshear exception hierarchy.

Every exception subclasses :class:`PqrshearError` and the builtin it refines
(``ValueError``, ``RuntimeError`` ...), so ``except ValueError`` keeps working
for callers that do not know pqrshear.  Each carries the offending value as
``.value`` and pickles (errors cross process-pool and Dask workers).
"""

from __future__ import annotations

__all__ = [
    "PqrshearError",
    "PqrshearValueError",
    "ShapeRangeError",
    "JacobianError",
    "ObservationError",
    "MissingPSFError",
    "ModelError",
    "UnknownChoiceError",
    "UnknownModelError",
    "PriorError",
    "ConfigError",
    "FitError",
    "RunError",
    "CampaignError",
    "PackError",
    "SealError",
    "InputFileError",
    "OutputFileError",
    "MomentsError",
    "TemplateError",
]


class PqrshearError(Exception):
    """Base class of every pqrshear error.

    Parameters
    ----------
    message : str
        What went wrong, naming the argument or key.
    value : object, optional
        The offending value (kept for programs that inspect the error).
    """

    def __init__(self, message: str, value: object = None):
        super().__init__(message, value)
        self.message = message
        self.value = value

    def __str__(self) -> str:
        return self.message

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.message!r}, value={self.value!r})"


class PqrshearValueError(PqrshearError, ValueError):
    """An argument has a value pqrshear cannot use."""


class ShapeRangeError(PqrshearValueError):
    """A shape or shear has modulus ``|g| >= 1`` (or is not finite)."""


class JacobianError(PqrshearValueError):
    """A Jacobian is singular or not finite."""


class ObservationError(PqrshearValueError):
    """An image, weight map or PSF observation is malformed."""


class MissingPSFError(ObservationError):
    """An operation needs a PSF that the observation does not have."""


class ModelError(PqrshearValueError):
    """Unknown model name or a parameter vector of the wrong size or range."""


class UnknownChoiceError(PqrshearValueError):
    """A name that is not in its registry (a galaxy model, PSF profile or fit, sampler,
    pixel integration, measurement method); ``.known`` lists the registered names."""

    def __init__(self, message: str, value: object = None, known: tuple = ()):
        PqrshearError.__init__(self, message, value)
        self.args = (message, value, known)
        self.known = tuple(known)


class UnknownModelError(ModelError, UnknownChoiceError):
    """A galaxy-model name that is neither a mixture table nor ``bd:F``."""


def check_name(kind: str, value, known) -> None:
    """Raise :class:`UnknownChoiceError` unless ``value`` is one of ``known``.

    Parameters
    ----------
    kind : str
        What the name chooses, for the message (e.g. ``"sampler"``).
    value : object
        The name given (a bool never matches, even where 0 or 1 would).
    known : sequence
        The registry's names.
    """
    if isinstance(value, bool) or value not in tuple(known):
        raise UnknownChoiceError(f"unknown {kind} {value!r} (known: "
                                 f"{', '.join(map(str, known))})", value=value, known=known)


class PriorError(PqrshearValueError):
    """A prior was given invalid parameters."""


class ConfigError(PqrshearValueError):
    """A configuration key is unknown or has a bad value; ``.key`` names it."""

    def __init__(self, message: str, value: object = None, key: str | None = None):
        PqrshearError.__init__(self, message, value)
        self.args = (message, value, key)
        self.key = key


class FitError(PqrshearError, RuntimeError):
    """A fit could not be carried out at all (failures of a fit that ran are flags)."""


class RunError(PqrshearError, RuntimeError):
    """A run (campaign or measurement) cannot go on: its work directory is inconsistent
    with the request or in use, or the executor failed."""


#: the name of :class:`RunError` before measurements shared the run layer
CampaignError = RunError


class PackError(RunError):
    """A campaign's packed partial sums (``sums.npz``) cannot be read, or a campaign cannot
    be packed; the message names the file and the task."""


class SealError(RunError):
    """A sealed campaign (``sealed.npz``: the sums of its jackknife groups only) cannot be
    read, cannot be sealed, or was asked for what sealing dropped (a task's sums, a
    resume, another number of groups); the message names the directory and the way out."""


class InputFileError(PqrshearError, OSError):
    """An input file is missing or malformed; the message names file, HDU and object."""


class OutputFileError(PqrshearError, OSError):
    """An output cannot be written where asked (it would replace an input or an existing
    file, or the place is not writable); the message names the path."""


class MomentsError(PqrshearValueError):
    """Fourier-moment settings that cannot be used (weight sigma, N, limits)."""


class TemplateError(PqrshearValueError):
    """A template set that cannot serve a measurement: too few templates, or settings and
    expansion points that differ from the measurement's."""
