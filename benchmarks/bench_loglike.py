"""Speed of the compiled log-likelihood (issue: foundation).

Prints, in one run: ns per (pixel x Gaussian) and microseconds per log-likelihood call for
exp and dev models convolved with a 1-Gaussian PSF on 25x25, 32x32 and 48x48 stamps,
single calls (from Python) and batches of 80 (one compiled call), the bare kernel (a
pre-filled convolved mixture evaluated over the pixels, 80 times in one compiled loop),
a plain-numpy reference with exact exp, and GalSim's drawImage of the same galaxy.
Then the kernel's fast exp per value against the truncating float-to-int conversion it
used before (which AVX2 machines run scalar) and numpy's exp, and the cold start
(import plus first call, with and without numba's on-disk cache).

    python benchmarks/bench_loglike.py
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numba
import numpy as np

from pqrshear import GMix, Observation
from pqrshear.gmix import Likelihood, _fastexp
from pqrshear.gmix import _kernels as K

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
import naive  # noqa: E402

PARS = np.array([0.1, -0.2, 0.2, -0.1, 4.0, 100.0])


# not cached on disk: a cache here would not see changes of the kernels it inlines
@numba.njit
def _bare_batch(gm, pix, row_start, jac, model, n):
    s = 0.0
    for _ in range(n):
        s += K.loglike_gmix(gm, pix, row_start, jac, model)
    return s


@numba.njit  # the flags of _fastexp._exp_neg_array, which it is compared with
def _exp_truncating(x, out):
    """The kernel's exp as it was before the rounding by addition: the nearest integer by
    a truncating float-to-int conversion, which AVX2 cannot do in a vector register."""
    for i in range(x.size):
        y = x[i] * _fastexp.LOG2E
        n = np.int64(y - 0.5)
        r = (y - n) * _fastexp.LN2
        p = _fastexp._C0 + r * (_fastexp._C1 + r * (_fastexp._C2 + r * (
            _fastexp._C3 + r * (_fastexp._C4 + r * (_fastexp._C5 + r * _fastexp._C6)))))
        out[i] = p * _fastexp._int64_bits_as_float64((n + 1023) << 52)


def exp_times(n=100_000):
    """ns per value of the kernel's exp, the truncating variant and numpy's exp, and
    whether the two fast ones agree bit for bit on random values (within an ulp of a tie,
    x log2(e) a half-integer, they round n differently: a step of at most 3.9e-9)."""
    x = -np.random.default_rng(2).uniform(0.0, 20.0, n)
    a, b = np.empty(n), np.empty(n)
    _fastexp._exp_neg_array(x, a)
    _exp_truncating(x, b)
    t_new = best_time(lambda: _fastexp._exp_neg_array(x, a), number=20) / n
    t_old = best_time(lambda: _exp_truncating(x, b), number=20) / n
    t_np = best_time(lambda: np.exp(x), number=20) / n
    return t_new, t_old, t_np, bool(np.array_equal(a, b))


def best_time(func, repeat=5, number=1):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            func()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def galsim_draw_time(model, size):
    try:
        import galsim
    except ImportError:
        return np.nan
    r50 = np.sqrt(PARS[4] / {"exp": 2.0912, "dev": 6.3249}[model])
    prof = (galsim.Exponential if model == "exp" else galsim.DeVaucouleurs)(
        half_light_radius=r50).shear(g1=PARS[2], g2=PARS[3])
    prof = galsim.Convolve(prof, galsim.Gaussian(sigma=np.sqrt(2.0)))
    img = galsim.ImageD(size, size, scale=1.0)
    prof.drawImage(img)
    return best_time(lambda: prof.drawImage(img), repeat=3, number=20)


def main(argv=None):
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    rng = np.random.default_rng(1)
    psf = GMix.gaussian(4.0)
    rows = []
    for model in ("exp", "dev"):
        for size in (25, 32, 48):
            gm = GMix.from_model(model, PARS).convolve(psf)
            im = gm.render((size, size)) + rng.normal(0, 0.1, (size, size))
            obs = Observation(im, np.full((size, size), 100.0))
            like = Likelihood(model, obs, psf)
            npg = size * size * len(gm)
            batch = np.tile(PARS, (80, 1))
            like.batch(batch)
            t_batch = best_time(lambda: like.batch(batch), number=50) / 80
            like(PARS)
            t_single = best_time(lambda: like(PARS), number=2000)
            pix = obs.pixels
            model_buf = np.empty(pix.npix)
            jac = pix.geometry
            _bare_batch(gm.data, pix.array, pix.row_start, jac, model_buf, 80)
            t_bare = best_time(lambda: _bare_batch(gm.data, pix.array, pix.row_start, jac,
                                                   model_buf, 80), number=50) / 80
            comps = naive.model_pars_mixture(model, PARS, psf.data)
            t_numpy = best_time(lambda: naive.loglike(comps, obs), number=20)
            t_galsim = galsim_draw_time(model, size)
            rows.append((model, size, len(gm), t_bare, t_batch, t_single, t_numpy, t_galsim,
                         npg))
    print("| model | stamp | Gaussians | bare kernel ns/(pix x G) | full path ns/(pix x G) "
          "| full / bare | us/call batch of 80 | us/call single | numpy ref us | "
          "GalSim drawImage us |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for model, size, ng, tb, tbatch, ts, tn, tg, npg in rows:
        print(f"| {model} | {size}x{size} | {ng} | {tb / npg * 1e9:.2f} | "
              f"{tbatch / npg * 1e9:.2f} | {tbatch / tb:.2f} | {tbatch * 1e6:.2f} | "
              f"{ts * 1e6:.2f} | {tn * 1e6:.0f} | {tg * 1e6:.0f} |")
    print()
    t_new, t_old, t_np, same = exp_times()
    print(f"exp of 1e5 values in [-20, 0], ns per value: the kernel's (rounding by adding "
          f"1.5 * 2^52) {t_new * 1e9:.2f}, a truncating float-to-int conversion (the kernel "
          f"before) {t_old * 1e9:.2f} ({t_old / t_new:.2f} times), numpy.exp "
          f"{t_np * 1e9:.2f}; the two fast ones bit-identical on these values: {same}")
    print()
    code = ("import time; t=time.perf_counter(); import numpy as np; import pqrshear; "
            "from pqrshear.gmix import Likelihood; from pqrshear import GMix, Observation; "
            "o=Observation(np.ones((32,32))); L=Likelihood('exp', o, GMix.gaussian(4.0)); "
            "L(np.array([0,0,0.1,0,4,100.])); print(time.perf_counter()-t)")
    for label, env in (("cached", {}), ("no cache (compile)", {"PQRSHEAR_NUMBA_CACHE": "0"})):
        subprocess.run([sys.executable, "-c", code], capture_output=True,
                       env={**os.environ, **env})  # fill the cache first
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             env={**os.environ, **env})
        print(f"cold start ({label}): import + first call {float(out.stdout):.2f} s")


if __name__ == "__main__":
    main()
