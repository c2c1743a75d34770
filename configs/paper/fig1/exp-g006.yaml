# Figure 1 of Sheldon (2014): zero noise, exp galaxies, true shear g1 = 0.06.
# P, Q, R are stored expanded about zero and about the truth, so this one run gives both
# series of the figure (summary by_expand.zero and by_expand.truth); the main result is
# the expansion about zero, whose bias is Delta g/g ~ 1.9 g^2.
seed: 2003
sim:
  model: exp
  backend: mixture
  n_pairs: 10000
  s2n: .inf
  shear: [0.06, 0.0]
fit:
  sampler: emcee
  nwalkers: 80
  burnin: 400
  nstep: 200
  a: 2.0
  psf_ngauss: 1            # one Gaussian fitted to the pixelised PSF (the paper)
  pixel_integration: 0     # models evaluated at pixel centres (the paper)
estimate:
  expand: zero
  stencil_step: 0.01
run:
  pairs_per_task: 100
