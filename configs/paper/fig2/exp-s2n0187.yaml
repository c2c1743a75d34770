# Figure 2 of Sheldon (2014): exp galaxies at matched S/N 187, shear 0.08.
# Paper set-up: exp simulated with the mixture renderer (16x16 sub-pixels) and fitted with
# exp; emcee 80 walkers, 400 burn-in, 200 steps, a = 2; P, Q, R expanded about the true
# shear.  The same run also gives the iterated estimate (summary by_expand.iterate; plot
# with `pqrshear plot ... --expand truth,iterate`).  n_pairs aims at sigma_m ~ 1e-3 (rough
# scaling sigma_m ~ 28 / (S/N sqrt(n_pairs))); grow it later to extend the campaign.
seed: 1007
sim:
  model: exp
  backend: mixture
  n_pairs: 22000
  s2n: 187
  shear: [0.08, 0.0]
fit:
  sampler: emcee
  nwalkers: 80
  burnin: 400
  nstep: 200
  a: 2.0
  psf_ngauss: 1            # one Gaussian fitted to the pixelised PSF (the paper)
  pixel_integration: 0     # models evaluated at pixel centres (the paper)
estimate:
  expand: truth
  stencil_step: 0.01
run:
  pairs_per_task: 100
