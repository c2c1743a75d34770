"""Named bit flags for fits and catalog rows.

A flag value of zero means success.  Flags combine with ``|``; use
:func:`flags_to_string` to read them and :func:`flag_names` to list them.
"""

from __future__ import annotations

__all__ = ["FLAGS", "flag_names", "flags_to_string", "flag_mask", "NO_FLAGS", "DROP_FLAGS",
           "DEFAULT_DROP_MASK", "ALL_FLAGS_MASK", "chi2_flag", "CHI2_PER_DOF_RANGE"]

from .errors import PqrshearValueError

NO_FLAGS = 0

# Observation / input problems
BAD_INPUT = 2**0
NO_PSF = 2**1
# PSF fit
PSF_FIT_FAILED = 2**2
# LM fit
LM_NO_CONVERGE = 2**3
LM_SINGULAR_COV = 2**4
LM_AT_BOUNDS = 2**5
# the LM fit's parameters were not finite, or the importance sampler's log posterior was
# NaN at valid points (those samples get no weight; recorded, not dropped)
NONFINITE = 2**6
# samplers
LOW_ACCEPTANCE = 2**7
LOW_ESS = 2**8
SAMPLER_FAILED = 2**9
# estimator
P_NONPOSITIVE = 2**10
PAIR_DROPPED = 2**11
# generic
EXCEPTION = 2**12
LM_AT_START = 2**13
# the PSF image: no positive flux, no signal above its noise, or mostly negative
PSF_BAD_IMAGE = 2**14
# the galaxy stamp: a weight map that is no inverse variance (absurd chi^2 per pixel)
BAD_WEIGHT = 2**15
# the galaxy stamp: zero on every weighted pixel
EMPTY_IMAGE = 2**16
# multi-epoch fits: some of the object's exposures were not used (their own flags say why)
EPOCHS_DROPPED = 2**17
# informational: the galaxy fit's chi^2 per degree of freedom is outside CHI2_PER_DOF_RANGE
# (weights off by a factor, or a model that does not describe the stamp); never a drop flag,
# since it depends on the galaxy too
CHI2_OUT_OF_RANGE = 2**18

#: the chi^2 per degree of freedom of a fit the model describes, with honest weights: an
#: LM fit outside it is flagged CHI2_OUT_OF_RANGE (weights x0.01 or x100 give 0.0095 or 91.5)
CHI2_PER_DOF_RANGE = (0.5, 2.0)

# Fourier moments (pqrshear.moments): the PSF transform is too small inside the weight's
# support; too many zero-weight pixels for the stationary moment covariance; the centroid
# moments could not be brought to zero; fewer templates than asked for near the target
MOMENTS_PSF_SMALL = 2**19
MOMENTS_MASKED = 2**20
MOMENTS_NO_CENTRE = 2**21
FEW_TEMPLATES = 2**22
# informational: the target's flux moment failed the selection (pqrshear.moments.selection);
# its P, Q, R are those of a dropped target (1 - P_sel) and it stays in the ensemble
NOT_SELECTED = 2**23

FLAGS: dict[str, int] = {
    "BAD_INPUT": BAD_INPUT,
    "NO_PSF": NO_PSF,
    "PSF_FIT_FAILED": PSF_FIT_FAILED,
    "LM_NO_CONVERGE": LM_NO_CONVERGE,
    "LM_SINGULAR_COV": LM_SINGULAR_COV,
    "LM_AT_BOUNDS": LM_AT_BOUNDS,
    "NONFINITE": NONFINITE,
    "LOW_ACCEPTANCE": LOW_ACCEPTANCE,
    "LOW_ESS": LOW_ESS,
    "SAMPLER_FAILED": SAMPLER_FAILED,
    "P_NONPOSITIVE": P_NONPOSITIVE,
    "PAIR_DROPPED": PAIR_DROPPED,
    "EXCEPTION": EXCEPTION,
    "LM_AT_START": LM_AT_START,
    "PSF_BAD_IMAGE": PSF_BAD_IMAGE,
    "BAD_WEIGHT": BAD_WEIGHT,
    "EMPTY_IMAGE": EMPTY_IMAGE,
    "EPOCHS_DROPPED": EPOCHS_DROPPED,
    "CHI2_OUT_OF_RANGE": CHI2_OUT_OF_RANGE,
    "MOMENTS_PSF_SMALL": MOMENTS_PSF_SMALL,
    "MOMENTS_MASKED": MOMENTS_MASKED,
    "MOMENTS_NO_CENTRE": MOMENTS_NO_CENTRE,
    "FEW_TEMPLATES": FEW_TEMPLATES,
    "NOT_SELECTED": NOT_SELECTED,
}

_NAME_OF = {v: k for k, v in FLAGS.items()}

#: the flags that keep an object out of every ensemble by default, in campaigns and in
#: ``pqrshear shear`` alike: objects without likelihood samples or with unusable inputs.
#: None depends on the galaxy's shape (the PSF fit never sees the galaxy; ``BAD_WEIGHT``
#: and ``EMPTY_IMAGE`` test the stamp against a blank model, at levels no honest stamp
#: reaches), so dropping them cannot bias the shear; flags that do depend on it
#: (``LM_AT_BOUNDS``, ``LOW_ESS`` ...) are recorded and counted, and the object stays.
DROP_FLAGS = ("BAD_INPUT", "NO_PSF", "PSF_FIT_FAILED", "SAMPLER_FAILED", "EXCEPTION",
              "PSF_BAD_IMAGE", "BAD_WEIGHT", "EMPTY_IMAGE")


def flag_mask(names) -> int:
    """The bit mask of flag names (an iterable of names, or ``"A|B"`` / ``"A,B"``)."""
    if isinstance(names, str):
        names = [n for n in names.replace("|", ",").split(",") if n.strip()]
    mask = 0
    for name in names:
        key = str(name).strip().upper()
        if key not in FLAGS:
            raise PqrshearValueError(f"unknown flag {name!r} (known: {', '.join(FLAGS)})",
                                     value=name)
        mask |= FLAGS[key]
    return mask


DEFAULT_DROP_MASK = flag_mask(DROP_FLAGS)
#: every bit that is a pqrshear flag
ALL_FLAGS_MASK = flag_mask(FLAGS)


def chi2_flag(chi2_per_dof) -> int:
    """``CHI2_OUT_OF_RANGE`` when ``chi2_per_dof`` is finite and outside
    :data:`CHI2_PER_DOF_RANGE`, else 0 (NaN: no fit, nothing to say)."""
    lo, hi = CHI2_PER_DOF_RANGE
    x = float(chi2_per_dof)
    return CHI2_OUT_OF_RANGE if (x == x and not lo <= x <= hi) else 0


def flag_names(flags: int) -> list[str]:
    """Names of the bits set in ``flags``; unknown bits appear as ``BIT_k``."""
    flags = int(flags)
    if flags < 0:
        raise PqrshearValueError(f"flags must be non-negative, got {flags}", value=flags)
    names = []
    bit = 0
    while flags >> bit:
        value = 1 << bit
        if flags & value:
            names.append(_NAME_OF.get(value, f"BIT_{bit}"))
        bit += 1
    return names


def flags_to_string(flags: int) -> str:
    """Human-readable ``"A|B"`` form of ``flags``; ``"OK"`` for zero."""
    names = flag_names(flags)
    return "|".join(names) if names else "OK"
