# The built-in default campaign of `pqrshear run` (no CONFIG), every key listed.
# Defaults are the paper's choices (Sheldon 2014, section 3) except the keys marked
# [default campaign]: the fast importance sampler, 2000 ring pairs at S/N 50 and 50 pairs
# per task, so that it finishes in about a minute on two cores.
# `pqrshear config --keys` prints the same table; tests check this file equals the
# built-in default (pqrshear.config.DEFAULT_CAMPAIGN).

seed: 314159  # root seed; task k uses SeedSequence(seed, spawn_key=(k,))
sim:
  model: exp  # galaxy profile: exp (Sersic n=1), dev (n=4) or gauss
  backend: mixture  # renderer: mixture (Gaussian mixtures, nsub x nsub sub-pixels; the paper's) or galsim (true Sersic, exact pixel)
  n_pairs: 2000  # number of ring pairs (2 objects each); may grow for an existing campaign, which extends it   [default campaign]
  s2n: 50.0  # matched S/N of the mean, round galaxy; 'inf' for no noise (the paper's grid is 10 ... 1000)   [default campaign]
  shear: [0.08, 0.0]  # constant reduced shear [g1, g2] applied to both members
  T_mean: 4.0  # mean of the log-normal T = <x^2>+<y^2> (pixels^2); 4 gives post-PSF FWHM about 1.2 x PSF FWHM
  T_scatter: 0.3  # fractional scatter (sd/mean) of T
  flux_mean: 100.0  # mean of the log-normal flux
  flux_sigma: 30.0  # standard deviation of the log-normal flux
  cen_sigma: 0.1  # sigma of the Gaussian centre offsets (pixels), each axis
  shape_sigma: 0.3  # sigma of the BA14 shape prior P0 (truth and estimator)
  psf_sigma: 1.4142135623730951  # sigma of the round Gaussian PSF (pixels)
  nsub: 16  # sub-pixels per axis of the mixture renderer
  stamp_nsigma: 5.0  # stamp half-size in sigma of the convolved object
  noise_cancel: false  # second member's noise = first member's rotated by 90 degrees (cancels the pair's noise-driven scatter)
fit:
  model: null  # model fitted; null = sim.model (the paper fits the true family)
  sampler: isample  # likelihood sampler: emcee (the paper's) or isample (fast importance sampling)   [default campaign]
  nwalkers: 80  # emcee walkers
  burnin: 400  # emcee burn-in steps per walker
  nstep: 200  # emcee steps per walker kept as samples
  a: 2.0  # emcee stretch-move scale a
  isample:
    n_samples: 2000  # number of importance samples per galaxy
    df: 2.1  # degrees of freedom of the Student-t proposal
    ifactor: 1.0  # scale of the proposal covariance relative to the LM one
estimate:
  expand: truth  # expansion shear: zero, truth (the paper's) or iterate
  stencil_step: 0.01  # spacing of the 3x3 stencil of expansion points around the true shear (used by expand=iterate)
  max_iter: 20  # iterations of expand=iterate at most
  tol: 1.0e-10  # expand=iterate stops when a step is shorter than tol
  correction: null  # per-galaxy ratio-bias correction: null (the paper's plain means) or jackknife
  n_groups: 10  # sample groups of the per-galaxy jackknife correction
  blocks_per_task: 10  # jackknife blocks of pairs stored per task
  max_jackknife_groups: 1000  # blocks are merged into at most this many jackknife groups
run:
  pairs_per_task: 50  # ring pairs per task (one FITS catalog each)   [default campaign]
  n_workers: null  # local worker processes; null = all usable cores; 1 = run in this process
  scheduler: null  # address of a running Dask scheduler, e.g. tcp://host:8786
  cluster: null  # a Dask cluster as data: {class: dask_jobqueue.SLURMCluster, kwargs: {...}, adapt: {minimum, maximum} or scale: N}
  progress: true  # show a progress bar (only on a terminal)
  measure: null  # 'module:function' measuring one ring pair; null = the built-in simulate-and-fit (pqrshear.campaign.task.measure_pair)
