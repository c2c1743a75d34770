import pickle

import pytest

from pqrshear import errors, flags


@pytest.mark.parametrize("name", errors.__all__)
def test_errors_pickle_and_subclass(name):
    cls = getattr(errors, name)
    assert issubclass(cls, errors.PqrshearError)
    err = cls("bad thing named here", value=(1, 2))
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is cls
    assert str(back) == "bad thing named here"
    assert back.value == (1, 2)


def test_builtin_parents():
    assert issubclass(errors.ShapeRangeError, ValueError)
    assert issubclass(errors.ObservationError, ValueError)
    assert issubclass(errors.FitError, RuntimeError)
    assert issubclass(errors.InputFileError, OSError)
    err = errors.ConfigError("unknown key 'sim.foo'", value=3, key="sim.foo")
    back = pickle.loads(pickle.dumps(err))
    assert back.key == "sim.foo" and back.value == 3


def test_flags_names():
    f = flags.LM_NO_CONVERGE | flags.LOW_ESS
    assert flags.flag_names(f) == ["LM_NO_CONVERGE", "LOW_ESS"]
    assert flags.flags_to_string(0) == "OK"
    assert flags.flags_to_string(1 << 40) == "BIT_40"
    assert len(set(flags.FLAGS.values())) == len(flags.FLAGS)
    for v in flags.FLAGS.values():
        assert v & (v - 1) == 0  # one bit each
