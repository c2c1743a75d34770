"""The plan's runs on disk: what their committed summaries and manifests say, and the
priors fitted to the deep runs (:mod:`pqrshear.validation.plan` lists the runs)."""

from __future__ import annotations

import glob
import json
import math
import os

import yaml

from ..campaign import CampaignDir
from ..data.prior_fit import fit_prior_catalogs
from ..errors import PqrshearError, RunError

__all__ = ["pairs_for_sigma", "planned_pairs", "deep_prior", "prior_overrides"]


def pairs_for_sigma(out, target: float) -> int | None:
    """Ring pairs a run needs for sigma_m = ``target``, from its committed summary (None
    without one, or for an unsheared run): sigma_m scales as ``1/sqrt(n_pairs)``."""
    path = os.path.join(out, "summary.json")
    if not os.path.exists(path):
        return None
    with open(path) as fh:
        s = json.load(fh)
    err = s["by_expand"]["truth"]["m_err"][0]
    if err is None:  # an unsheared run has no m
        return None
    return int(math.ceil(s["n_pairs"] * (err / target) ** 2))


def planned_pairs(out) -> int:
    """The ring pairs campaign ``out`` plans (its manifest's), 0 before it is created or
    where the manifest is unreadable (the campaign then rebuilds or refuses it by name)."""
    try:
        man = CampaignDir(out).read_manifest()
        return 0 if man is None else int(man["config"]["sim"]["n_pairs"])
    except (PqrshearError, KeyError, TypeError, ValueError):
        return 0


def prior_overrides(prior: dict | None) -> dict:
    """``prior.*`` overrides from a ``prior`` section (none for None)."""
    return {f"prior.{k}": v for k, v in (prior or {}).items()}


def deep_prior(out, fit_missing: bool = True) -> dict | None:
    """The ``prior`` section fitted to the deep run ``out`` (its ``prior.yaml``), or None.

    Fitted once (``fit_missing``), as ``pqrshear fit-prior`` does (all unflagged objects,
    the size variable chosen from the data), when the run is complete, and kept beside
    its summary with the number of pairs it was fitted to: the dependent runs'
    configurations, and so their hashes, come from that file.  A deep run grown since
    is refused (its dependent runs would keep the old prior).

    Raises
    ------
    RunError
        The deep run's catalogs give no prior, or it has grown since its prior was fitted.
    """
    path = os.path.join(out, "prior.yaml")
    summary_path = os.path.join(out, "summary.json")
    summary = None
    if os.path.exists(summary_path):
        with open(summary_path) as fh:
            summary = json.load(fh)
    if not os.path.exists(path):
        if not fit_missing or summary is None or not summary.get("complete"):
            return None
        catalogs = sorted(glob.glob(os.path.join(out, "catalogs", "*.fits")))
        try:
            prior_fit = fit_prior_catalogs(catalogs)
        except PqrshearError as exc:
            raise RunError(f"{out}: no prior from its catalogs: {exc}", value=out) from None
        with open(path, "w") as fh:
            fh.write(prior_fit.to_yaml())
            fh.write(yaml.safe_dump({"deep_run": {"n_pairs": summary["n_pairs"]}}))
    with open(path) as fh:
        doc = yaml.safe_load(fh)
    fitted_to = doc.get("deep_run", {}).get("n_pairs")
    if summary is not None and fitted_to != summary["n_pairs"]:
        raise RunError(f"{path} was fitted to {fitted_to} pairs of the deep run, which now "
                       f"has {summary['n_pairs']}: remove it to refit, and rerun the runs "
                       "that use it", value=path)
    return doc["prior"]
