"""Does measure's unit-pixel prior refusal fire on GalSim bulge+disk and Sersic+knots galaxies
through a Moffat PSF with its pixel, 0.263" pixels, a WCS per object, area-preserving shear?

    python scripts/prior_units_galsim.py   (prints measure's exit code and its last line)
"""
import os
import subprocess
import tempfile

import galsim
import numpy as np

from pqrshear import Jacobian, Observation
from pqrshear.data import write_stamps

tmp = tempfile.mkdtemp()
stamps, cat = os.path.join(tmp, "bd.fits"), os.path.join(tmp, "bd.cat.fits")
rng = np.random.default_rng(4)
scale, box, obs = 0.263, 48, []
psf = galsim.Moffat(beta=3.5, fwhm=0.9).shear(g1=0.02, g2=-0.01)
for i in range(40):
    if i % 2:
        gal = galsim.Sersic(n=rng.uniform(0.7, 3.5), half_light_radius=0.5, flux=1.0) \
            .withFlux(0.8) + galsim.RandomKnots(20, half_light_radius=0.6, flux=0.2,
                                                rng=galsim.BaseDeviate(i))
    else:
        fb = rng.uniform(0, 1)
        gal = galsim.DeVaucouleurs(half_light_radius=0.3, flux=fb) + \
            galsim.Exponential(half_light_radius=0.6, flux=1 - fb)
    gal = gal.shear(g1=rng.normal(0, 0.2), g2=rng.normal(0, 0.2)).shear(g1=0.02, g2=0.0)
    gal = gal.withFlux(200.0)
    m = scale * (np.eye(2) + rng.normal(0, 0.02, (2, 2)))
    wcs = galsim.JacobianWCS(m[0, 0], m[0, 1], m[1, 0], m[1, 1])
    im = galsim.Convolve(gal, psf).drawImage(nx=box, ny=box, wcs=wcs).array
    sig = 0.02
    im = im + rng.normal(0, sig, im.shape)
    pim = psf.drawImage(nx=25, ny=25, wcs=wcs).array
    c = (box - 1) / 2
    jac = Jacobian(row0=c, col0=c, dudcol=m[0, 0], dudrow=m[0, 1], dvdcol=m[1, 0],
                   dvdrow=m[1, 1])
    pjac = Jacobian(row0=12, col0=12, dudcol=m[0, 0], dudrow=m[0, 1], dvdcol=m[1, 0],
                    dvdrow=m[1, 1])
    obs.append(Observation(im, np.full(im.shape, 1 / sig**2), jac,
                           psf=Observation(pim, jacobian=pjac)))
write_stamps(stamps, obs)
r = subprocess.run(["pqrshear", "measure", stamps, "--out", cat, "--workers", "1"],
                   capture_output=True, text=True)
print("exit", r.returncode)
print(r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.stdout[-300:])
