"""The README's quick-start example runs and recovers the shear."""

import os
import runpy

import numpy as np

EXAMPLE = os.path.join(os.path.dirname(__file__), "..", "examples", "quickstart.py")


def test_quickstart_recovers_shear():
    main = runpy.run_path(EXAMPLE)["main"]
    out = main(n_pairs=40, seed=3)
    assert out["n_used"] == 80
    # noise-cancelled ring pairs at S/N 100: the jackknife over pairs is the honest error
    # (the formal one ignores the ring and is ~50 times larger)
    err = np.sqrt(np.diag(out["jackknife_cov"]))
    assert np.all(err < 0.05 * np.sqrt(np.diag(out["cov"])))
    assert abs(out["shear"][0] - 0.05) < 4 * err[0] and abs(out["shear"][1]) < 4 * err[1]
    # the check can fail: a shear 10 % off is about 9 sigma away
    assert abs(out["shear"][0] - 0.055) > 4 * err[0]
