# pqrshear fit-prior: priors from deep-field maximum-likelihood fits
# catalogs: task-000000.fits, task-000001.fits, task-000002.fits, task-000003.fits, task-000004.fits, task-000005.fits, task-000006.fits, task-000007.fits, task-000008.fits, task-000009.fits, task-000010.fits, task-000011.fits, task-000012.fits, task-000013.fits, task-000014.fits, task-000015.fits, task-000016.fits, task-000017.fits, task-000018.fits, task-000019.fits
# rows: 4000 read, 4000 after cuts (flags & ~0 == 0)
# shape_sigma = 0.27965 +- 0.00328 from 4000 shapes (noisy shapes widen it)
# T_mean = 3.4889 +- 0.015, T_sd = 0.92392 +- 0.012 from 4000 values (of the size variable below)
# flux_mean = 97.747 +- 0.47, flux_sd = 29.516 +- 0.4 from 4000 values
# size: area: corr(ln T, |g|^2) = -0.002, corr(ln T_det, |g|^2) = -0.650 (+- 0.016); the less correlated one is independent of the shape
# cen_sigma is not fitted
prior:
  T_mean: 3.4889339103300925
  T_sd: 0.9239159778891373
  flux_mean: 97.74698468637469
  flux_sd: 29.515833284912382
  shape_sigma: 0.27964776115227113
  size: area
deep_run:
  n_pairs: 2000
