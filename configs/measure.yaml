# the defaults of `pqrshear measure`, every key listed (written by scripts/default_config.py).
# Keys marked [measure] take that command's own default; the others the shared
# schema's.  `pqrshear config --keys` prints the same table.

# root seed; object k uses SeedSequence(seed, spawn_key=(k,))
seed: 314159

# measurement method, by its name in pqrshear.methods (fit: the model fit of sections fit
# and prior; a method registered in-process with pqrshear.methods.register_method runs
# with run.n_workers 1)
method: fit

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
  # Gaussians fitted to each PSF image, 1 to 5 (1 in the paper) [measure]
  psf_ngauss: 3
  # how the PSF image is fitted (pqrshear.fitting.psf): em (free Gaussians by expectation-
  # maximisation, the moments of the pixelised image; the paper's), lm (co-elliptical
  # Gaussians by Levenberg-Marquardt; with pixel_integration box the PSF is fitted without
  # its pixel, exact for any number of components) or lm_free (free Gaussians by
  # Levenberg-Marquardt, the same way) [measure]
  psf_fit: lm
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
  # sigma of the BA14 shape prior P0(g) used for P, Q, R; sim: sim.shape_sigma [measure]
  shape_sigma: 0.3
  # sigma of the Gaussian prior on each centre offset (v, u) from the stamp's reference
  # pixel; null: none; sim: sim.cen_sigma [measure]
  cen_sigma: 0.1
  # mean of the log-normal prior on T = <v^2>+<u^2>; null: no T prior; sim: the simulated
  # distribution of the fitted T [measure]
  T_mean: 4.0
  # standard deviation of the T prior; sim: sim.T_scatter x sim.T_mean [measure]
  T_sd: 1.2
  # mean of the log-normal flux prior; null: none; sim: sim.flux_mean [measure]
  flux_mean: 100.0
  # standard deviation of the flux prior; sim: sim.flux_sd [measure]
  flux_sd: 30.0
  # what the T prior describes, which decides how the size enters P, Q, R
  # (pqrshear.priors.full): T (the observed trace, independent of shape and shear: the
  # paper's shape-only P, Q, R), area (the intrinsic trace, independent of the intrinsic
  # shape, under the area-preserving shear of lensing: the full prior) or det (the
  # determinant size 2 sqrt(det M), which the shear keeps); sim: sim.size_under_shear;
  # null (measure's default): not stated, area for the built-in T prior, refused for a T
  # prior set by hand (pqrshear fit-prior writes the size it finds beside its T prior)
  # [measure]
  size: null

estimate:
  # the estimate reported as the result: zero (expanded about zero), center (about the
  # stencil centre: the truth in campaigns, the paper's) or iterate (the expansion point
  # iterated on the stencil); 'truth' is read as center [measure]
  expand: iterate
  # centre of the 3x3 stencil of expansion points stored for every object: [s1, s2], or
  # truth (campaigns: the true shear) [measure]
  center: [0.0, 0.0]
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

input:
  # MEDS: which cutouts of an object are fitted: coadd (the one cutout input.cutout, 0:
  # the coadd), single (the single epochs, cutouts 1..ncutout-1, jointly), all (every
  # cutout jointly: counts the photons twice where the coadd is made of the exposures);
  # auto (input.cutout 0): per object, its single epochs where it has them (ncutout > 1),
  # else its coadd (catalog column epochs_used)
  epochs: auto
  # MEDS cutout index fitted with input.epochs coadd (0: the coadd)
  cutout: 0
  # MEDS: zero weight where the seg map belongs to another object (seg not 0 and not the
  # object's number)
  mask_neighbours: true
  # MEDS: a FITS image used as the PSF of every object and cutout (replaces the file's
  # 'psf' HDU; needed when it has none); null: the file's own PSFs
  psf_file: null

moments:
  # the template set: a FITS file written by pqrshear templates (campaigns: auto, a set
  # drawn from the simulated population and built into the campaign directory); null: none
  # (measure refuses method moments without it)
  templates: null
  # sigma of the k-sigma weight W(k) = (1 - k^2 sigma^2 / 2N)^N, in the sky units of the
  # Jacobians (campaigns: pixels); null: the template file's (building templates needs a
  # number)
  sigma: null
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
  # building: galaxies (stamps) made into templates, each giving rotations x (1 + parity)
  # templates; null: every usable stamp of the deep file
  n_templates: null
  # building: copies of each template turned by 180/rotations degrees, computed exactly
  # from its transform (isotropises the set: docs/moments.md)
  rotations: 1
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
  # objects per chunk (one resumable unit of work)
  chunk_size: 100
