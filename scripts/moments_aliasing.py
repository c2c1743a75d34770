"""Aliasing of the k-sigma weight's edge: shear derivatives of the moments from the sheared
filter against finite differences of the sheared galaxy's transform, on one stamp grid.

Both sides use GalSim's analytic transform of the galaxy (no image, no PSF), so the only
difference is the grid: ``sum Phi(B k) I(k)`` and ``sum Phi(k) I(A k)`` are two Riemann
sums of one integral, and they differ by the real-space wrap-around of the weight's kernel,
which decays as ``r^-(N + 3/2)``.  Prints the largest relative error of the six
first derivatives in g1 for several N, sigma and stamp sizes (pixel scale 0.8; exponential
galaxy, half-light radius 1.5, g = (0.2, -0.1)).

Run::

    PYTHONPATH=src python scripts/moments_aliasing.py
"""

from __future__ import annotations

import galsim
import numpy as np

from pqrshear import Jacobian, Observation
from pqrshear.moments import (
    KData,
    KSigmaWeight,
    deconvolved_transform,
    moments_of,
    template_moments,
)

SCALE = 0.8


def relative_error(n, N, sigma, h=0.01):
    gal = galsim.Exponential(half_light_radius=1.5).shear(g1=0.2, g2=-0.1)
    w = KSigmaWeight(sigma=sigma, N=N)
    jac = Jacobian.centred((n, n), SCALE)
    psf = Observation(np.ones((3, 3)), jacobian=Jacobian.centred((3, 3), SCALE))
    grid = deconvolved_transform(Observation(np.zeros((n, n)), jacobian=jac, psf=psf), w,
                                 radius_factor=1.1)

    def kdata(prof, rf):
        k = grid.ku ** 2 + grid.kv ** 2 < (w.kmax * rf) ** 2
        ku, kv = grid.ku[k], grid.kv[k]
        I = np.array([prof.kValue(galsim.PositionD(a, b))
                      for a, b in zip(ku, kv, strict=True)])
        return KData(ku, kv, I, None, grid.c, grid.npix)

    _, dm, _ = template_moments(kdata(gal, 1.1), w)
    f = [moments_of(kdata(gal.shear(g1=s * h, g2=0.0), 1.0), w) for s in (-2, -1, 1, 2)]
    fd = (f[0] - 8 * f[1] + 8 * f[2] - f[3]) / (12 * h)
    return float(np.abs(fd - dm[:, 0]).max() / np.abs(dm[:, 0]).max())


def main():
    print(f"{'stamp':>5} {'N':>3} {'sigma':>6}  rel. error of dM/dg1")
    for n, N, sigma in [(48, 4, 2.5), (48, 6, 2.5), (48, 8, 2.5), (48, 12, 2.5),
                        (64, 4, 2.5), (96, 4, 2.5), (48, 8, 2.0), (48, 8, 3.0)]:
        print(f"{n:5d} {N:3d} {sigma:6.2f}  {relative_error(n, N, sigma):.2e}")


if __name__ == "__main__":
    main()
