"""m from a campaign's catalogs as written and rewritten in storage layout 2 (float32).

Each catalog of the campaign is read and written again with the storage spec of campaign
catalogs (:func:`pqrshear.io.columns.storage_spec`) into ``CAMPAIGN-layout2/``; then
``pqrshear shear --pair-col pair_id`` (:func:`pqrshear.data.shear_stream.stream_report`)
runs on both sets, and m of each estimate is printed with the difference
(``docs/survey_scale.md``).

    pqrshear run --out /tmp/camp8 --set sim.n_pairs=600 --set run.pairs_per_task=200
    python scripts/layout2_m_check.py /tmp/camp8
"""

from __future__ import annotations

import argparse
import glob
import os

from astropy.io import fits

from pqrshear.campaign.task import task_columns
from pqrshear.data.shear_stream import stream_report
from pqrshear.io import read_catalog, write_catalog
from pqrshear.io.columns import describe_columns, storage_spec


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("campaign", help="campaign directory (pqrshear run --out)")
    args = parser.parse_args(argv)
    old = sorted(glob.glob(os.path.join(args.campaign, "catalogs", "*.fits")))
    folder = args.campaign.rstrip("/") + "-layout2"
    os.makedirs(folder, exist_ok=True)
    cols = task_columns(10)
    new = []
    for path in old:
        rows, hdr = read_catalog(path)
        ext = {k: read_catalog(path, k)[0] for k in ("EXPAND", "CONFIG")}
        copy = os.path.join(folder, os.path.basename(path))
        write_catalog(copy, rows, hdr, ext, describe_columns(cols), storage_spec(cols))
        new.append(copy)
    head = fits.getheader(old[0], "CATALOG")
    widths = [fits.getheader(x[0], "CATALOG")["NAXIS1"] for x in (old, new)]
    print(f"bytes per row: {widths[0]} as written, {widths[1]} in layout 2; correction "
          f"{head['CORRECT']}")
    true = head["SHEAR1"]
    print("| estimate | m, float64 catalogs | m, layout 2 (float32) | difference | sigma_m |")
    print("|---|---|---|---|---|")
    for method in ("zero", "center", "iterate"):
        a, b = (stream_report(x, pair_col="pair_id", method=method) for x in (old, new))
        ma, mb = a["shear"][0] / true - 1, b["shear"][0] / true - 1
        print(f"| {method} | {ma:.9e} | {mb:.9e} | {mb - ma:+.1e} | "
              f"{a['err'][0] / true:.1e} |")
    print("objects used:", a["estimates"]["iterate"]["n_used"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
