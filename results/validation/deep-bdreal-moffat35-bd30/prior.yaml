# pqrshear fit-prior: priors from deep-field maximum-likelihood fits
# catalogs: task-000000.fits, task-000001.fits, task-000002.fits, task-000003.fits, task-000004.fits, task-000005.fits, task-000006.fits, task-000007.fits, task-000008.fits, task-000009.fits, task-000010.fits, task-000011.fits, task-000012.fits, task-000013.fits, task-000014.fits, task-000015.fits, task-000016.fits, task-000017.fits, task-000018.fits, task-000019.fits
# rows: 4000 read, 4000 after cuts (flags & ~0 == 0)
# shape_sigma = 0.29270 +- 0.00357 from 4000 shapes (noisy shapes widen it)
# T_mean = 4.0292 +- 0.018, T_sd = 1.1654 +- 0.016 from 4000 values (of the size variable below)
# flux_mean = 98.871 +- 0.47, flux_sd = 29.844 +- 0.4 from 4000 values
# size: area: corr(ln T, |g|^2) = +0.011, corr(ln T_det, |g|^2) = -0.629 (+- 0.016); the less correlated one is independent of the shape
# cen_sigma is not fitted
prior:
  T_mean: 4.029216466058554
  T_sd: 1.1653743403534
  flux_mean: 98.8705588143602
  flux_sd: 29.843874904173052
  shape_sigma: 0.29269719457393667
  size: area
deep_run:
  n_pairs: 2000
