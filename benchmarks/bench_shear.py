"""Survey scale: ``pqrshear shear`` on synthetic catalogs of 1e5 .. 1e7 rows, and ``measure``.

Shear: a catalog of ``N`` rows in storage layout 2 (``docs/survey_scale.md``) is written
from a block of 4,096 objects (shape-only toy: ring pairs from the BA prior, sheared by
(0.02, 0), noise 0.1 in g, 100 samples each; their P, Q, R at the 10 expansion points)
repeated, with an ``s2n`` column. Each run is a fresh Python process (imports done
before the clock starts) timing :func:`pqrshear.data.shear_stream.stream_report` (with
``--select s2n:10:`` and ``--bin s2n:0,30,60,1000``: the count pass and the sums pass)
and printing its peak resident memory (``ru_maxrss`` of the process and, with workers,
of its largest child), with its CPU seconds (process and workers): rows per CPU-second
does not depend on how busy a shared machine is, rows per wall-second does.
``--in-memory`` adds the in-memory path (``read_terms`` + ``shear_report``) at the sizes
given to it, for comparison.

Measure: a stamp file of ``--n`` exp galaxies (S/N 20, T = 4 px^2, 32 x 32, Gaussian PSF)
is measured by ``pqrshear measure`` with one worker in a fresh process: seconds per
object and peak memory.

    python benchmarks/bench_shear.py                        # 1e5, 1e6; measure --n 200
    python benchmarks/bench_shear.py --rows 1e5 1e6 1e7 --workers 1 2
    python benchmarks/bench_shear.py --skip-measure --in-memory 1e5
    python benchmarks/bench_shear.py --skip-shear --n 10000

Files go to ``--dir`` (default a temporary directory, removed at the end); a 1e7-row
catalog takes about 3.4 GB of disk.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BLOCK = 4096

_CHILD_SHEAR = r"""
import json, resource, sys, time
t0 = time.perf_counter()
args = json.loads(sys.argv[1])
import numpy as np
import pqrshear.data.shear_stream  # noqa: F401 - imports (and numba) before the clock
ru0 = resource.getrusage(resource.RUSAGE_SELF)
args["cpu0"] = ru0.ru_utime + ru0.ru_stime
from pqrshear.data.shear_stream import stream_report
from pqrshear.data import read_terms, shear_report
sel, bins = [("s2n", 10.0, np.inf)], ("s2n", np.array([0.0, 30.0, 60.0, 1000.0]))
t1 = time.perf_counter()
if args["in_memory"]:
    rep = shear_report(read_terms([args["path"]], columns=["s2n"]), sel, bins)
else:
    rep = stream_report([args["path"]], sel, bins, workers=args["workers"],
                        unit_rows=args["unit_rows"])
t2 = time.perf_counter()
ru, rc = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
kb, kc = ru.ru_maxrss, rc.ru_maxrss
cpu = ru.ru_utime + ru.ru_stime + rc.ru_utime + rc.ru_stime - args["cpu0"]
print(json.dumps({"wall": t2 - t1, "import": t1 - t0, "maxrss_mb": kb / 1024, "cpu": cpu,
                  "child_maxrss_mb": kc / 1024, "shear": rep["shear"], "err": rep["err"],
                  "n_used": rep["estimates"][rep["method"]]["n_used"]}))
"""

_CHILD_MEASURE = r"""
import json, resource, sys, time
from pqrshear.data.cli import main_measure
a = json.loads(sys.argv[1])
t0 = time.perf_counter()
rc = main_measure([a["stamps"], "--out", a["out"], "--workers", "1", "--no-progress",
                   "--quiet", "--overwrite"])
t1 = time.perf_counter()
ru = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"rc": rc, "wall": t1 - t0, "cpu": ru.ru_utime + ru.ru_stime,
                  "maxrss_mb": ru.ru_maxrss / 1024}))
"""


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.path.join(ROOT, "src") + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _child(code, payload):
    out = subprocess.run([sys.executable, "-c", code, json.dumps(payload)], env=_env(),
                         capture_output=True, text=True, check=False)
    if out.returncode:
        raise RuntimeError(out.stderr[-3000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def base_block(rng):
    """Storage-layout rows of :data:`BLOCK` toy objects, with header and extensions."""
    from pqrshear.data.measure import expand_table, measure_columns, rows_dtype
    from pqrshear.estimate import expansion_points, galaxy_pqr
    from pqrshear.priors import BAPrior

    prior = BAPrior(0.3)
    n_pairs = BLOCK // 2
    g1, g2 = prior.sample(n_pairs, rng)
    g0 = np.stack([g1 + 1j * g2, -(g1 + 1j * g2)], axis=1).ravel()
    s = 0.02 + 0j
    g = (g0 + s) / (1 + np.conj(s) * g0)
    obs = g + 0.1 * (rng.normal(size=g.shape) + 1j * rng.normal(size=g.shape))
    samp = obs[:, None] + 0.1 * (rng.normal(size=(g.size, 100))
                                 + 1j * rng.normal(size=(g.size, 100)))
    w = (np.abs(samp) < 1).astype(float)
    samp = np.where(w > 0, samp, 0.0)
    points = expansion_points((0.02, 0.0), 0.02)
    rows = np.zeros(BLOCK, dtype=rows_dtype())
    for name in rows.dtype.names:
        if rows.dtype[name].base.kind == "f":
            rows[name] = np.nan
    rows["id"] = rows["index"] = np.arange(BLOCK)
    rows["expand"] = (0.02, 0.0)
    rows["s2n"] = rng.uniform(5, 100, BLOCK)
    rows["n_samples"] = 100
    rows["flags"] = 0
    for k, p in enumerate(points):
        gal = galaxy_pqr(prior, samp.real, samp.imag, weights=w, expand=p)
        rows["P"][:, k], rows["Q"][:, k], rows["R"][:, k] = gal.P, gal.Q, gal.R
        rows["qp"][:, k], rows["curv"][:, k], rows["usable"][:, k] = gal.qp, gal.curv, \
            gal.usable
    header = {"STEP": 0.02, "EXPCEN": 5, "SHSIGMA": 0.3, "CORRECT": "None",
              "EXPAND1": 0.02, "EXPAND2": 0.0, "METHOD": "iterate"}
    return rows, header, {"EXPAND": expand_table(points)}, measure_columns()


def write_big(path, n_rows, block, header, ext, columns, storage=True):
    """A catalog of ``n_rows`` rows, the block repeated, written without holding it."""
    from astropy.io import fits

    from pqrshear.io import catalog_bytes
    from pqrshear.io.columns import describe_columns, storage_spec

    rows = block
    data = catalog_bytes(rows, header, ext, describe_columns(columns),
                         storage_spec(columns) if storage else None)
    with fits.open(io.BytesIO(data)) as h:
        hdu = h["CATALOG"]
        start, width = hdu.fileinfo()["datLoc"], hdu.header["NAXIS1"]
        end = hdu.fileinfo()["datLoc"] + hdu.fileinfo()["datSpan"]
    head = data[:start]
    card = f"NAXIS2  = {len(rows):>20d}".encode()
    new = f"NAXIS2  = {n_rows:>20d}".encode()
    assert head.count(card) == 1
    head = head.replace(card, new)
    body = data[start:start + width * len(rows)]
    tail = data[end:]
    with open(path, "wb") as f:
        f.write(head)
        left = n_rows
        while left > 0:
            k = min(left, len(rows))
            f.write(body[:k * width])
            left -= k
        f.write(b"\0" * (-(width * n_rows) % 2880))
        f.write(tail)
    return width


def bench_shear(args, folder):
    rng = np.random.default_rng(2026)
    block, header, ext, columns = base_block(rng)
    old = os.path.join(folder, "old.fits")
    w_old = write_big(old, BLOCK, block, header, ext, columns, storage=False)
    print(f"bytes per row: {w_old} (as written before layout 2), ", end="")
    results = []
    for n in args.rows:
        path = os.path.join(folder, f"cat{n}.fits")
        w = write_big(path, n, block, header, ext, columns)
        if n == args.rows[0]:
            print(f"{w} (layout 2)")
        size = os.path.getsize(path)
        runs = [(wk, False) for wk in args.workers]
        if n in args.in_memory:
            runs.append((1, True))
        for wk, mem in runs:
            r = _child(_CHILD_SHEAR, {"path": path, "workers": wk, "in_memory": mem,
                                      "unit_rows": args.unit_rows})
            r.update(rows=n, workers=wk, path="in-memory" if mem else "streamed",
                     file_gb=size / 1e9)
            results.append(r)
            print(f"| {n:.0e} | {r['path']} | {wk} | {r['wall']:.2f} | "
                  f"{n / r['wall']:.3g} | {r['cpu']:.2f} | {n / r['cpu']:.3g} | "
                  f"{r['maxrss_mb']:.0f} | "
                  f"{r['child_maxrss_mb']:.0f} | {r['shear'][0]:+.5f} +- {r['err'][0]:.5f} |",
                  flush=True)
        os.unlink(path)
    return results


def bench_measure(args, folder):
    from bench_fit import make_obs

    from pqrshear.data import write_stamps

    rng = np.random.default_rng(7)
    stamps = os.path.join(folder, "stamps.fits")
    write_stamps(stamps, [make_obs("exp", 20.0, rng) for _ in range(args.n)],
                 ids=np.arange(args.n))
    r = _child(_CHILD_MEASURE, {"stamps": stamps, "out": os.path.join(folder, "m.fits")})
    print(f"measure: {args.n} stamps, 1 worker: {r['wall']:.1f} s wall, "
          f"{1e3 * r['wall'] / args.n:.1f} ms per object ({1e3 * r['cpu'] / args.n:.1f} ms "
          f"CPU, imports and compilation included), peak {r['maxrss_mb']:.0f} MB "
          f"(rc {r['rc']})")
    return r


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=float, nargs="+", default=[1e5, 1e6],
                        help="catalog sizes (default 1e5 1e6)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2],
                        help="local processes for each size (default 1 2)")
    parser.add_argument("--unit-rows", type=int, default=1 << 18,
                        help="rows per task (default 262144, so that 2 workers share 1e6)")
    parser.add_argument("--in-memory", type=float, nargs="*", default=[],
                        help="sizes also run through the in-memory path")
    parser.add_argument("--n", type=int, default=200, help="stamps for measure")
    parser.add_argument("--skip-shear", action="store_true")
    parser.add_argument("--skip-measure", action="store_true")
    parser.add_argument("--dir", help="folder for the files (default: a temporary one)")
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    args.rows = [int(x) for x in args.rows]
    args.in_memory = [int(x) for x in args.in_memory]
    sys.path.insert(0, HERE)
    sys.path.insert(0, os.path.join(ROOT, "src"))
    folder = args.dir or tempfile.mkdtemp(prefix="bench_shear_")
    os.makedirs(folder, exist_ok=True)
    out = {}
    try:
        if not args.skip_shear:
            print("| rows | path | workers | wall s | rows/s | CPU s | rows/CPU s | peak MB | "
                  "child peak MB | g1 |")
            print("|---|---|---|---|---|---|---|---|---|---|")
            t0 = time.perf_counter()
            out["shear"] = bench_shear(args, folder)
            print(f"(shear benchmark {time.perf_counter() - t0:.0f} s in all)")
        if not args.skip_measure:
            out["measure"] = bench_measure(args, folder)
    finally:
        if not args.dir:
            shutil.rmtree(folder, ignore_errors=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
