seed: 2026
method: fit
sim:
  model: exp
  bulge_fraction: 0.3
  backend: mixture
  n_pairs: 235000
  s2n: 15.0
  shear:
  - 0.08
  - 0.0
  T_mean: 4.0
  T_scatter: 0.3
  flux_mean: 100.0
  flux_sd: 30.0
  cen_sigma: 0.1
  shape_sigma: 0.3
  psf_T: 4.0
  psf: gauss
  psf_beta: 3.5
  psf_shape:
  - 0.0
  - 0.0
  psf_noise: 0.0
  n_epochs: 1
  epoch_psf_T_scatter: 0.1
  epoch_psf_shape_sd: 0.02
  wcs_distortion: 0.0
  mask_fraction: 0.0
  nsub: 16
  stamp_nsigma: 5.0
  stamp_size: null
  noise_cancel: true
  size_under_shear: T
  paired_shear: false
fit:
  model: null
  sampler: isample
  nwalkers: 80
  burnin: 400
  nstep: 200
  a: 2.0
  psf_ngauss: 1
  psf_fit: em
  psf_maxiter: null
  psf_tol: null
  pixel_integration: box
  merge_tol: null
  isample:
    n_samples: 1000
    df: 4.0
    scale: 1.2
    defensive: 0.1
    shuffle: true
    boundary_width: null
    target: posterior
prior:
  shape_sigma: sim
  cen_sigma: sim
  T_mean: sim
  T_sd: sim
  flux_mean: sim
  flux_sd: sim
  size: sim
estimate:
  expand: center
  center: truth
  stencil_step: 0.01
  max_iter: 20
  tol: 1.0e-10
  correction: jackknife
  n_groups: 10
  drop_flags:
  - BAD_INPUT
  - NO_PSF
  - PSF_FIT_FAILED
  - SAMPLER_FAILED
  - EXCEPTION
  - PSF_BAD_IMAGE
  - BAD_WEIGHT
  - EMPTY_IMAGE
  blocks_per_task: 10
  max_jackknife_groups: 1000
moments:
  templates: auto
  sigma: 2.5
  N: 8
  sigma_cut: 6.0
  min_templates: 200
  min_used: 5
  max_deconv: 5.0
  max_masked: 0.02
  correction: delta
  flux_min: null
  flux_max: null
  n_templates: 2500
  rotations: 4
  parity: false
run:
  n_workers: null
  scheduler: null
  cluster: null
  progress: false
  pairs_per_task: 250
