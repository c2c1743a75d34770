# the built-in default campaign of `pqrshear run` (no CONFIG), every key listed (written by scripts/default_config.py).
# Keys marked [default campaign] take that command's own default; the others the shared
# schema's.  `pqrshear config --keys` prints the same table.

# root seed; task k uses SeedSequence(seed, spawn_key=(k,))
seed: 314159

# measurement method, by its name in pqrshear.methods (fit: the model fit of sections fit
# and prior; a method registered in-process with pqrshear.methods.register_method runs
# with run.n_workers 1)
method: fit

sim:
  # galaxy profile: exp (Sersic n=1), dev (n=4), gauss, or bd (bulge + disk; fit.model
  # must then be named)
  model: exp
  # flux fraction of the bulge of sim.model bd (its half-light radius is half the disk's)
  bulge_fraction: 0.3
  # renderer: mixture (Gaussian mixtures, nsub x nsub sub-pixels; the paper's) or galsim
  # (true Sersic, exact pixel)
  backend: mixture
  # number of ring pairs (2 objects each); a larger value given again for an existing
  # campaign extends it [default campaign]
  n_pairs: 4000
  # matched S/N of the mean, round galaxy; 'inf' for no noise (the paper's grid is 10 ...
  # 1000) [default campaign]
  s2n: 50.0
  # constant reduced shear [g1, g2] applied to both members
  shear: [0.08, 0.0]
  # mean of the log-normal T = <x^2>+<y^2> (pixels^2); 4 gives post-PSF FWHM about 1.2 x
  # PSF FWHM
  T_mean: 4.0
  # fractional scatter (sd/mean) of T
  T_scatter: 0.3
  # mean of the log-normal flux
  flux_mean: 100.0
  # standard deviation of the log-normal flux
  flux_sd: 30.0
  # sigma of the Gaussian centre offsets (pixels), each axis
  cen_sigma: 0.1
  # sigma of the BA14 shape prior P0 the intrinsic shapes are drawn from
  shape_sigma: 0.3
  # T = 2 sigma^2 of the round Gaussian PSF (pixels^2); 4 is sigma = sqrt(2) px; the other
  # profiles have its FWHM
  psf_T: 4.0
  # PSF profile: gauss (the paper's), moffat or kolmogorov (GalSim, with sim.backend
  # galsim); drawn with its pixel and given to the fit only as an image; PSFs with wings
  # need fit.psf_fit lm and fit.psf_ngauss 3 (one EM Gaussian is flagged as a poor PSF
  # fit)
  psf: gauss
  # Moffat index beta of sim.psf moffat
  psf_beta: 3.5
  # reduced-shear ellipticity [g1, g2] of the PSF
  psf_shape: [0.0, 0.0]
  # Gaussian noise per pixel of each pair's PSF image, in units of its total flux (0:
  # noiseless)
  psf_noise: 0.0
  # exposures per galaxy, fitted jointly: each with its own rotated pixel grid, PSF and
  # noise at S/N sim.s2n
  n_epochs: 1
  # fractional log-normal scatter of the exposures' PSF T (n_epochs > 1 or wcs_distortion
  # > 0)
  epoch_psf_T_scatter: 0.1
  # sigma of each component of the exposures' PSF ellipticity about sim.psf_shape
  # (n_epochs > 1 or wcs_distortion > 0; at most 0.1, ellipticities clipped to |g| <= 0.5)
  epoch_psf_shape_sd: 0.02
  # r.m.s. of a random shear and scale change of each exposure's local WCS on top of its
  # rotation; above 0 every pair gets its own WCS and PSF draw also for n_epochs 1 (at
  # most 0.1)
  wcs_distortion: 0.0
  # fraction of each exposure's pixels masked at random, plus one bad column (weight 0,
  # garbage in the image); above 0 every pair gets its own exposure draw also for n_epochs
  # 1 (at most 0.2)
  mask_fraction: 0.0
  # sub-pixels per axis of the mixture renderer
  nsub: 16
  # stamp half-size in sigma of the mean convolved galaxy
  stamp_nsigma: 5.0
  # stamp side in pixels; null = from stamp_nsigma
  stamp_size: null
  # second member's noise = first member's rotated by 90 degrees (cancels the pair's
  # noise-driven scatter) [default campaign]
  noise_cancel: true
  # T: the drawn T is the sheared galaxy's trace, the fitted parameter (the paper's);
  # area: the shear keeps the area, as lensing does
  size_under_shear: T
  # render every pair twice, sheared by +shear and by -shear (the same galaxies and noise)
  # and estimate m from (s(+) - s(-)) / 2: the scatter common to both cancels
  paired_shear: false

fit:
  # galaxy model fitted: exp, dev, gauss, bdf (bulge + disk, the bulge fraction fitted) or
  # bd:F (bulge fraction F); null: the simulated model (sim.model) in campaigns (the paper
  # fits the true family), exp in measurements
  model: null
  # likelihood sampler: isample (importance sampling around the LM fit, fast), ensemble
  # (the paper's affine-invariant MCMC, compiled) or emcee (the same with the emcee
  # package, the paper's)
  sampler: isample
  # ensemble/emcee: walkers (even, >= 12)
  nwalkers: 80
  # ensemble/emcee: burn-in steps per walker
  burnin: 400
  # ensemble/emcee: steps per walker kept as samples
  nstep: 200
  # ensemble/emcee: stretch-move scale a
  a: 2.0
  # Gaussians fitted to each PSF image, 1 to 5 (1 in the paper)
  psf_ngauss: 1
  # how the PSF image is fitted (pqrshear.fitting.psf): em (free Gaussians by expectation-
  # maximisation, the moments of the pixelised image; the paper's), lm (co-elliptical
  # Gaussians by Levenberg-Marquardt; with pixel_integration box the PSF is fitted without
  # its pixel, exact for any number of components) or lm_free (free Gaussians by
  # Levenberg-Marquardt, the same way)
  psf_fit: em
  # iterations of the PSF fit at most; null: 2000 (em), 200 (lm, lm_free)
  psf_maxiter: null
  # convergence tolerance of the PSF fit; null: 1e-8 of the flux per iteration in the EM
  # objective (em), 1e-8 relative step (lm)
  psf_tol: null
  # the pixel's box response (pqrshear.gmix.pixel): box (the default: the box's cumulants
  # applied to every convolved Gaussian, which removes the paper's pixel approximation at
  # little cost), 2 or 3 (2 x 2 or 3 x 3 copies of each PSF component, slower), or 0 (the
  # paper's models at pixel centres)
  pixel_integration: box
  # the sampler's galaxy model with its narrowest Gaussians merged into one where the PSF
  # hides them (pqrshear.gmix.models.merge_narrow; the LM fit keeps the model's own): the
  # bound on the merge's error measure for a T up to 4 times the larger of the LM fit's
  # and the PSF's (the measure was 1 to 7 times the noiseless shape error |dg|/|g| in
  # tests/test_merge.py, round Gaussian PSF, T 1/4 to 3 times the PSF's); the same flux
  # and T, fewer Gaussians (dev: 10 to 5 on the paper's galaxies); null or 0: the model's
  # own table (campaigns before this key)
  merge_tol: 0.0001
  isample:
    # importance samples per galaxy (m(1000) - m(4000), measured at S/N 15: README,
    # Validation)
    n_samples: 1000
    # degrees of freedom of the Student-t proposal
    df: 4.0
    # proposal scale matrix = scale^2 x the LM covariance
    scale: 1.2
    # weight of the proposal's defensive component, uniform in g on the disk (0.5 when the
    # LM shape is at the boundary)
    defensive: 0.1
    # return the samples in a random order, so that the jackknife correction's contiguous
    # groups are alike (false: the order drawn, the defensive part last, which biases the
    # correction; campaigns before this key)
    shuffle: true
    # shape width of the proposal when the LM shape is at the boundary (|g| > 0.9),
    # isotropic and uncorrelated with the other parameters, before the scale; null: the LM
    # covariance, degenerate there (campaigns before this key)
    boundary_width: 0.3
    # what the proposals aim at: posterior (times all the priors, the shape prior too:
    # where P, Q, R get their weight, the default; the LM proposal mixed with the priors
    # and tried on a pilot where the fit is broad, then one adapted to the first samples
    # with the first as cover; converged terms and a fifth of the variance at dev S/N 10:
    # README, Validation, dev at S/N 10) or likelihood (times the non-shape priors only,
    # the campaigns committed before this key)
    target: posterior

prior:
  # sigma of the BA14 shape prior P0(g) used for P, Q, R; sim: sim.shape_sigma
  shape_sigma: sim
  # sigma of the Gaussian prior on each centre offset (v, u) from the stamp's reference
  # pixel; null: none; sim: sim.cen_sigma
  cen_sigma: sim
  # mean of the log-normal prior on T = <v^2>+<u^2>; null: no T prior; sim: the simulated
  # distribution of the fitted T
  T_mean: sim
  # standard deviation of the T prior; sim: sim.T_scatter x sim.T_mean
  T_sd: sim
  # mean of the log-normal flux prior; null: none; sim: sim.flux_mean
  flux_mean: sim
  # standard deviation of the flux prior; sim: sim.flux_sd
  flux_sd: sim
  # what the T prior describes, which decides how the size enters P, Q, R
  # (pqrshear.priors.full): T (the observed trace, independent of shape and shear: the
  # paper's shape-only P, Q, R), area (the intrinsic trace, independent of the intrinsic
  # shape, under the area-preserving shear of lensing: the full prior) or det (the
  # determinant size 2 sqrt(det M), which the shear keeps); sim: sim.size_under_shear;
  # null (measure's default): not stated, area for the built-in T prior, refused for a T
  # prior set by hand (pqrshear fit-prior writes the size it finds beside its T prior)
  size: sim

estimate:
  # the estimate reported as the result: zero (expanded about zero), center (about the
  # stencil centre: the truth in campaigns, the paper's) or iterate (the expansion point
  # iterated on the stencil); 'truth' is read as center
  expand: center
  # centre of the 3x3 stencil of expansion points stored for every object: [s1, s2], or
  # truth (campaigns: the true shear)
  center: truth
  # spacing h of the stencil; the iteration runs on the stencil's sums
  # (pqrshear.estimate.stencil; < 1e-7 from exact re-expansion within 4 steps)
  stencil_step: 0.02
  # steps of the iteration at most
  max_iter: 20
  # the iteration stops when a step is shorter than tol (in shear)
  tol: 1.0e-10
  # per-galaxy ratio-bias correction of Q/P and QQ^T/P^2 - R/P: jackknife (default;
  # removes the O(1/n_samples) bias), delta (the same bias estimated from the samples by
  # the delta method, for independent samples: the importance sampler's) or null (the
  # paper's plain means)
  correction: jackknife
  # contiguous sample groups of the per-galaxy jackknife correction (they must be alike:
  # fit.isample.shuffle)
  n_groups: 10
  # fit flags that keep an object (and its ring pair) out of the ensemble; by default
  # those of objects without samples or unusable inputs, never a flag that depends on the
  # shape (an object without samples is always dropped)
  drop_flags: [BAD_INPUT, NO_PSF, PSF_FIT_FAILED, SAMPLER_FAILED, EXCEPTION, PSF_BAD_IMAGE, BAD_WEIGHT,
  EMPTY_IMAGE]
  # campaigns: jackknife blocks of pairs stored per task
  blocks_per_task: 10
  # blocks are merged into at most this many jackknife groups
  max_jackknife_groups: 1000

moments:
  # the template set: auto (an independent, noiseless draw of the simulated population,
  # rendered on the simulation's PSF and pixels and built once into DIR/templates.fits) or
  # the path of a file written by pqrshear templates
  templates: auto
  # sigma of the k-sigma weight, in the simulation's pixels (the value of the validation
  # runs of docs/moments.md)
  sigma: 2.5
  # power N of the k-sigma weight (N = 4 aliases the weight's edge into 1.8e-3 of the
  # shear derivatives on 48-pixel stamps, N = 8 into 5e-7: docs/moments.md); must be the
  # template file's
  N: 8
  # templates farther than this many sigma of the target's noise at every expansion point
  # are not summed
  sigma_cut: 6.0
  # a template set with fewer templates is refused
  min_templates: 200
  # a target summing fewer templates is flagged FEW_TEMPLATES (kept)
  min_used: 5
  # a stamp is flagged MOMENTS_PSF_SMALL where W(k) T(0) / |T(k)| of its PSF transform T
  # exceeds this inside the weight's support
  max_deconv: 5.0
  # a stamp with a larger fraction of zero-weight pixels is flagged MOMENTS_MASKED
  max_masked: 0.02
  # finite-template ratio-bias correction of Q/P and QQ^T/P^2 - R/P: delta (the delta
  # method on the template sums) or null (plain)
  correction: delta
  # sum each target over one of this many consecutive blocks of the set (BFD's
  # subsampling: the cost of a set this many times smaller, the template-sample error of
  # the whole set; docs/moments.md); each block must hold min_templates
  template_blocks: 1
  # keep targets whose flux moment M_F is at least this (the moments' sky flux units); the
  # others get the P, Q, R of a dropped target (1 - P_sel) and the flag NOT_SELECTED and
  # stay in the sums (pqrshear.moments.selection); null: no lower cut
  flux_min: null
  # keep targets whose flux moment M_F is at most this; null: no upper cut
  flux_max: null
  # template galaxies drawn from the population (auto), each giving rotations x (1 +
  # parity) templates
  n_templates: 2500
  # copies of each template galaxy turned by 180/rotations degrees (auto)
  rotations: 4
  # building: also each template's mirror image (v -> -v)
  parity: false

run:
  # local worker processes; null: all usable cores; 1: this process
  n_workers: null
  # address of a running Dask scheduler, e.g. tcp://host:8786
  scheduler: null
  # a Dask cluster as data: {class: dask_jobqueue.SLURMCluster (or another Dask / dask-
  # jobqueue cluster), kwargs: {...}, adapt: {minimum, maximum} or scale: N}
  cluster: null
  # show progress: a bar on a terminal, plain lines in logs
  progress: true
  # ring pairs per task (one FITS catalog and one partial-sum file each) [default
  # campaign]
  pairs_per_task: 50
