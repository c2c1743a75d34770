"""The README's quick-start example runs and recovers the shear."""

import os
import runpy

import numpy as np

EXAMPLE = os.path.join(os.path.dirname(__file__), "..", "examples", "quickstart.py")


def test_quickstart_recovers_shear():
    main = runpy.run_path(EXAMPLE)["main"]
    out = main(n_pairs=40, seed=3)
    # noise-cancelled ring pairs at S/N 100: the scatter of g1 is far below the formal
    # error (which ignores the ring); 5 formal sigma can only fail on a real error
    assert out["n_used"] == 80
    assert abs(out["shear"][0] - 0.05) < 5 * np.sqrt(out["cov"][0, 0])
    assert abs(out["shear"][0] - 0.05) < 0.01
    # and the estimate is not the expansion point handed back: 0.04 is far away
    assert abs(out["shear"][0] - 0.04) > 0.005
