# The built-in default campaign of `pqrshear run` (no CONFIG), every key listed.
# Defaults are the paper's choices (Sheldon 2014, section 3) except the keys marked
# [default campaign]: the fast importance sampler, 4000 noise-cancelled ring pairs at S/N 50
# and 50 pairs per task, so that it finishes in about a minute on two cores.
# `pqrshear config --keys` prints the same table; tests check this file equals the
# built-in default (pqrshear.config.DEFAULT_CAMPAIGN).

# root seed; task k uses SeedSequence(seed, spawn_key=(k,))
seed: 314159
sim:
  # galaxy profile: exp (Sersic n=1), dev (n=4) or gauss
  model: exp
  # renderer: mixture (Gaussian mixtures, nsub x nsub sub-pixels; the paper's) or galsim (true
  # Sersic, exact pixel)
  backend: mixture
  # number of ring pairs (2 objects each); may grow for an existing campaign, which extends it
  # [default campaign]
  n_pairs: 4000
  # matched S/N of the mean, round galaxy; 'inf' for no noise (the paper's grid is 10 ... 1000)
  # [default campaign]
  s2n: 50.0
  # constant reduced shear [g1, g2] applied to both members
  shear: [0.08, 0.0]
  # mean of the log-normal T = <x^2>+<y^2> (pixels^2); 4 gives post-PSF FWHM about 1.2 x PSF
  # FWHM
  T_mean: 4.0
  # fractional scatter (sd/mean) of T
  T_scatter: 0.3
  # mean of the log-normal flux
  flux_mean: 100.0
  # standard deviation of the log-normal flux
  flux_sd: 30.0
  # sigma of the Gaussian centre offsets (pixels), each axis
  cen_sigma: 0.1
  # sigma of the BA14 shape prior P0 (truth and estimator)
  shape_sigma: 0.3
  # T = 2 sigma^2 of the round Gaussian PSF (pixels^2); 4 is sigma = sqrt(2) px
  psf_T: 4.0
  # sub-pixels per axis of the mixture renderer
  nsub: 16
  # stamp half-size in sigma of the mean convolved galaxy
  stamp_nsigma: 5.0
  # stamp side in pixels; null = from stamp_nsigma
  stamp_size: null
  # second member's noise = first member's rotated by 90 degrees (cancels the pair's noise-
  # driven scatter)
  # [default campaign]
  noise_cancel: true
  # T: the drawn T is the sheared galaxy's trace, the fitted parameter (the paper's); area:
  # the shear keeps the area (then the T prior mismatches at low S/N)
  size_under_shear: T
fit:
  # model fitted; null = sim.model (the paper fits the true family)
  model: null
  # likelihood sampler: emcee (the paper's), ensemble (the same MCMC compiled) or isample (fast
  # importance sampling) [default campaign]
  sampler: isample
  # emcee walkers
  nwalkers: 80
  # emcee burn-in steps per walker
  burnin: 400
  # emcee steps per walker kept as samples
  nstep: 200
  # emcee stretch-move scale a
  a: 2.0
  # Gaussians of the PSF fit (1 in the paper)
  psf_ngauss: 1
  # points per axis approximating the pixel's box response in the PSF (pqrshear.gmix.pixel):
  # 0 = the paper's pixel-centre models, 2 or 3 (4 or 9 PSF copies, about 3 or 6.5 times the
  # time per galaxy)
  pixel_integration: 0
  isample:
    # importance samples per galaxy (with the jackknife correction the ratio bias at 1000 is
    # below 1e-4, docs: estimate.correction)
    n_samples: 1000
    # degrees of freedom of the Student-t proposal
    df: 4.0
    # proposal scale matrix = scale^2 x the LM covariance
    scale: 1.2
    # weight of the proposal's defensive component, uniform in g on the disk (0.5 when the LM
    # shape is at the boundary)
    defensive: 0.1
estimate:
  # expansion shear: zero, truth (the paper's) or iterate
  expand: truth
  # spacing of the 3x3 stencil of expansion points around the true shear (used by
  # expand=iterate)
  stencil_step: 0.01
  # iterations of expand=iterate at most
  max_iter: 20
  # expand=iterate stops when a step is shorter than tol
  tol: 1.0e-10
  # per-galaxy ratio-bias correction of Q/P: jackknife (default; removes the O(1/n_samples)
  # bias) or null (the paper's plain means)
  correction: jackknife
  # sample groups of the per-galaxy jackknife correction
  n_groups: 10
  # fit flags that drop an object's ring pair (an object without samples is always dropped)
  drop_flags: [BAD_INPUT, NO_PSF, PSF_FIT_FAILED, SAMPLER_FAILED, EXCEPTION]
  # jackknife blocks of pairs stored per task
  blocks_per_task: 10
  # blocks are merged into at most this many jackknife groups
  max_jackknife_groups: 1000
run:
  # ring pairs per task (one FITS catalog each) [default campaign]
  pairs_per_task: 50
  # local worker processes; null = all usable cores; 1 = run in this process
  n_workers: null
  # address of a running Dask scheduler, e.g. tcp://host:8786
  scheduler: null
  # a Dask cluster as data: {class: dask_jobqueue.SLURMCluster, kwargs: {...}, adapt: {minimum,
  # maximum} or scale: N}
  cluster: null
  # show a progress bar (only on a terminal)
  progress: true
  # 'module:function' measuring one ring pair; null = the built-in simulate-and-fit
  # (pqrshear.campaign.task.measure_pair)
  measure: null
