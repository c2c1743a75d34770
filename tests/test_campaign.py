"""Campaigns: plan and seeds, partial sums and expansion points, storage, resume after
SIGKILL, extension, refusal of changed configs, failures, executors (process pool, Dask).

The measurement is injected: ``helpers.fake_measure`` stands in for simulate-and-fit with
shape samples drawn around each member's (noisy) sheared shape, so the BA14 sums, the
stencil iteration and the jackknife run on real prior terms in milliseconds.  Spawned pool
workers, Dask workers and ``python -m pqrshear.cli run --measure helpers:fake_measure``
subprocesses import it from ``tests/helpers.py``.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from helpers import failing_measure, fake_measure, flagging_measure, tree
from pqrshear.campaign import (
    CampaignDir,
    from_fit_result,
    import_measure,
    pair_rng,
    plan_tasks,
    run_campaign,
    run_task,
    summarize,
)
from pqrshear.campaign.summary import TIMING_KEYS
from pqrshear.campaign.task import _sim_spec
from pqrshear.config import load_config
from pqrshear.errors import ConfigError, RunError
from pqrshear.estimate import (
    CENTER_INDEX,
    ZERO_INDEX,
    BlockSums,
    estimate_at_point,
    estimate_iterate,
    expansion_points,
    galaxy_pqr,
    iterate_shear,
    jackknife_shear,
    pqr_terms,
)
from pqrshear.estimate.pergalaxy import terms_at_points
from pqrshear.flags import LM_NO_CONVERGE
from pqrshear.io import read_catalog, write_catalog
from pqrshear.priors import BAPrior
from pqrshear.runtime import ProcessExecutor, SerialExecutor

TESTS = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(TESTS)


def cfg_for(**over):
    base = {"sim.n_pairs": 60, "sim.s2n": 20, "run.pairs_per_task": 10, "run.progress": False,
            "estimate.blocks_per_task": 5}
    base.update(over)
    return load_config(overrides=base)


def run(cfg, out, measure=fake_measure, **kw):
    kw.setdefault("executor", SerialExecutor())
    return run_campaign(cfg, out, measure=measure, **kw)


def terms(objs, points, correction=None):
    return terms_at_points(BAPrior(0.3), [(o.g1, o.g2, o.weights) for o in objs], points,
                           correction, 10)


def read_json(path):
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def read_bytes(path):
    with open(path, "rb") as fh:
        return fh.read()


def catalogs(path):
    folder = os.path.join(path, "catalogs")
    return {n: read_bytes(os.path.join(folder, n)) for n in sorted(os.listdir(folder))}


def sums_without_timing(path):
    folder = os.path.join(path, "sums")
    out = {}
    for n in sorted(os.listdir(folder)):
        d = read_json(os.path.join(folder, n))
        d.pop("timing")
        out[n] = d
    return out


def strip_timing(s):
    return {k: v for k, v in s.items() if k not in TIMING_KEYS}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted serial run of the standard small campaign."""
    path = str(tmp_path_factory.mktemp("ref") / "run")
    report = run(cfg_for(), path)
    assert report.complete
    return path


# --------------------------------------------------------------------------- plan and seeds
def test_plan_covers_pairs_and_is_prefix_stable():
    tasks = plan_tasks(250, 100)
    assert [(t.index, t.first_pair, t.n_pairs) for t in tasks] == [
        (0, 0, 100), (1, 100, 100), (2, 200, 50)]
    assert plan_tasks(1000, 100)[:2] == tasks[:2]
    assert np.array_equal(tasks[2].pair_ids, np.arange(200, 250))
    with pytest.raises(ValueError):
        plan_tasks(0, 10)


def test_plan_with_a_break_keeps_the_short_task():
    tasks = plan_tasks(60, 10, breaks=[25])
    assert [(t.first_pair, t.n_pairs) for t in tasks] == [
        (0, 10), (10, 10), (20, 5), (25, 5), (30, 10), (40, 10), (50, 10)]
    assert [t.index for t in tasks] == list(range(7))


def test_paired_comparison_matches_tasks_by_their_pairs(tmp_path):
    """Campaigns grown differently (one from 25 pairs, so with a short task and a break)
    share the tasks that cover the same pairs, whatever their index; the same measurement
    on both gives Delta m = 0.  The comparison used to refuse any difference of breaks."""
    from pqrshear.campaign import compare_campaigns

    straight, grown = tmp_path / "straight", tmp_path / "grown"
    run(cfg_for(**{"sim.shear": [0.05, 0.0]}), straight)
    run(cfg_for(**{"sim.shear": [0.05, 0.0], "sim.n_pairs": 25}), grown)
    run(cfg_for(**{"sim.shear": [0.05, 0.0]}), grown, extend=True)
    store = CampaignDir(str(grown))
    store.config()
    assert store.breaks == [25]
    d = compare_campaigns(straight, grown)
    # (0, 10), (10, 10), (30, 10), (40, 10), (50, 10); not (20, 10) against (20, 5), (25, 5)
    assert (d["n_tasks"], d["n_pairs"]) == (5, 50)
    assert d["dm"] == 0.0 and d["dm_err"] == 0.0
    assert d["m_a"] == d["m_b"]
    # the same breaks (none), one campaign's last task short: (50, 5) is not (50, 10)
    short = tmp_path / "short"
    run(cfg_for(**{"sim.shear": [0.05, 0.0], "sim.n_pairs": 55}), short)
    d = compare_campaigns(straight, short)
    assert (d["n_tasks"], d["n_pairs"]) == (5, 50)
    # a sums file that is not what its plan says is refused by name
    path = os.path.join(short, "sums", "task-000001.json")
    doc = read_json(path)
    doc["first_pair"] = 30
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(doc, fh)
    with pytest.raises(RunError, match="task 1 holds pairs 30..39, not 10..19"):
        compare_campaigns(straight, short)


def test_pair_streams_depend_on_the_global_pair_only():
    # pair j of standard task k draws from SeedSequence(seed, spawn_key=(k, j)): the k-th
    # child of the root, then its j-th child, whatever the number of tasks
    for n_tasks in (3, 50):
        kids = np.random.SeedSequence(42).spawn(n_tasks)[1].spawn(3)
        a = pair_rng(42, 100, 102).random(3)
        assert np.array_equal(a, np.random.default_rng(kids[2]).random(3))
    assert not np.array_equal(pair_rng(42, 100, 102).random(3), pair_rng(42, 100, 101).random(3))
    assert not np.array_equal(pair_rng(42, 100, 102).random(3), pair_rng(42, 50, 102).random(3))


# --------------------------------------------------------------------------- expansion
def _toy_ensemble(s2n, shear, n_pairs=300, seed=3):
    cfg = load_config(overrides={"sim.s2n": s2n, "sim.shear": list(shear)})
    objs = []
    for j in range(n_pairs):
        objs += fake_measure(cfg, j, pair_rng(seed, 10**6, j))
    return cfg, objs, np.repeat(np.arange(n_pairs), 2)


@pytest.mark.parametrize("s2n,shear", [(20.0, (0.08, 0.0)), (10.0, (0.2, 0.05))])
def test_stencil_iteration_matches_exact_reexpansion(s2n, shear):
    cfg, objs, pair = _toy_ensemble(s2n, shear)
    prior = BAPrior(0.3)
    pts = expansion_points(shear, 0.01)
    _, _, _, qp, curv, usable = terms(objs, pts)
    blocks = BlockSums.from_terms(pts, qp, curv, usable, np.zeros(len(objs), int), pair, 10)
    it = estimate_iterate(blocks, 0.01)
    g1 = np.stack([o.g1 for o in objs])
    g2 = np.stack([o.g2 for o in objs])
    exact = iterate_shear(lambda s0: galaxy_pqr(prior, g1, g2, expand=s0), start=shear,
                          tol=1e-12, pair_ids=pair)
    d = np.hypot(*(exact.shear - np.asarray(shear)))
    assert it["converged"] and not it["extrapolated"]
    # the degree-6 stencil fit: < 1e-7 in shear within four steps (pqrshear.estimate.stencil)
    assert np.all(np.abs(it["shear"] - exact.shear) < 1e-7)
    assert d > 1e-3  # the fixed point is not the centre handed back
    assert abs(it["n_iter"] - exact.n_iter) <= 1


def test_point_estimate_and_jackknife_match_estimate_module():
    cfg, objs, pair = _toy_ensemble(15.0, (0.08, 0.0), n_pairs=80)
    pts = expansion_points((0.08, 0.0), 0.01)
    P, Q, R, qp, curv, usable = terms(objs, pts)
    # one block per pair: the block jackknife is the pair jackknife of pqrshear.estimate
    blocks = BlockSums.from_terms(pts, qp, curv, usable, np.zeros(len(objs), int), pair, 80)
    for idx in (ZERO_INDEX, CENTER_INDEX):
        ours = estimate_at_point(blocks, idx)
        ref = jackknife_shear((P[:, idx], Q[:, idx], R[:, idx]), pair, expand=pts[idx])
        assert np.allclose(ours["shear"], ref.shear, rtol=0, atol=1e-14)
        assert np.allclose(ours["cov"], ref.cov, rtol=1e-10, atol=0)
        assert ours["n_groups"] == 80


def test_flagged_objects_drop_their_pair():
    cfg, objs, pair = _toy_ensemble(20.0, (0.08, 0.0), n_pairs=20)
    flags = np.zeros(len(objs), int)
    flags[3] = LM_NO_CONVERGE  # pair 1
    objs[10].g1[:] = 1.5  # pair 5: every sample outside the disk, P = 0
    objs[10].g2[:] = 0.0
    pts = expansion_points((0.08, 0.0), 0.01)
    _, _, _, qp, curv, usable = terms(objs, pts)
    b = BlockSums.from_terms(pts, qp, curv, usable, flags, pair, 4)
    assert b.n_used.sum(axis=0).tolist() == [36] * 10
    assert b.n_flagged.sum() == 1 and b.n_unusable[:, CENTER_INDEX].sum() == 1
    assert b.n_pairs.tolist() == [5, 5, 5, 5] and b.n_objects.sum() == 40
    assert b.n_rejected.sum() == 1
    back = BlockSums.from_dict(json.loads(json.dumps(b.to_dict())))
    assert all(np.array_equal(getattr(back, a), getattr(b, a)) for a in (
        "points", "sum_qp", "sum_curv", "n_used", "n_unusable", "n_objects", "n_flagged",
        "n_rejected", "n_pairs"))


# --------------------------------------------------------------------------- science
def test_zero_noise_campaign_quadratic_bias_about_zero(tmp_path):
    g = 0.08
    cfg = cfg_for(**{"sim.s2n": "inf", "sim.shear": [g, 0.0], "sim.n_pairs": 400,
                     "run.pairs_per_task": 100})
    run(cfg, tmp_path / "run")
    s = summarize(tmp_path / "run")
    m_zero = s["by_expand"]["zero"]["m"][0]
    assert abs(m_zero / (1.85 * g * g) - 1.0) < 0.1  # FACTS: Delta g/g ~ 1.85 g^2
    assert abs(s["by_expand"]["truth"]["m"][0]) < 1e-4
    assert abs(s["by_expand"]["iterate"]["m"][0]) < 1e-4
    assert s["by_expand"]["iterate"]["converged"]
    assert abs(s["by_expand"]["truth"]["c"][1]) < 1e-6


def test_noisy_campaign_recovers_shear_and_summary_keys(reference):
    s = summarize(reference)
    for key in ("shear", "shear_err", "shear_true", "m", "m_err", "c", "c_err", "n_objects",
                "n_used", "n_flagged", "s2n", "model", "backend", "sampler",
                "seconds_per_object", "iterations", "n_dropped"):
        assert key in s
    assert s["n_objects"] == 120 and s["n_used"] == 120 and s["n_flagged"] == 0
    assert s["shear_true"] == [0.08, 0.0] and s["s2n"] == 20.0 and s["model"] == "exp"
    assert abs(s["m"][0]) < 3 * s["m_err"][0] and abs(s["c"][1]) < 3 * s["c_err"][1]
    assert s["m"][1] is None and s["c"][0] is None
    assert s["jackknife_groups"] == 30 and s["seconds_per_object"] > 0
    on_disk = read_json(os.path.join(reference, "summary.json"))
    assert strip_timing(on_disk) == strip_timing(s)


def test_catalog_contents_and_sums_rebuilt_from_catalog(reference):
    store = CampaignDir(reference)
    rows, hdr = read_catalog(store.catalog_path(3))
    cfg = store.config()
    assert hdr["SEED"] == cfg.seed and hdr["TASK"] == 3 and hdr["CFGHASH"] == cfg.hash()
    assert hdr["PPT"] == 10
    assert hdr["EXPTRUTH"] == CENTER_INDEX and hdr["NPAIRS"] == 10
    assert rows.dtype.isnative and len(rows) == 20
    assert rows["pair_id"].tolist() == list(np.repeat(np.arange(30, 40), 2))
    assert rows["id"].tolist() == list(range(60, 80)) and rows["member"].tolist() == [0, 1] * 10
    assert np.allclose(rows["true_g01"][0::2], -rows["true_g01"][1::2])
    assert rows["P"].shape == (20, 10) and rows["R"].shape == (20, 10, 2, 2)
    conf, _ = read_catalog(store.catalog_path(3), "CONFIG")
    stored_cfg = json.loads(conf["json"][0].decode())
    assert stored_cfg == cfg.science_dict() and "n_pairs" not in stored_cfg["sim"]
    from pqrshear.config import stored_config

    assert stored_config(stored_cfg).hash() == hdr["CFGHASH"]
    expand, _ = read_catalog(store.catalog_path(3), "EXPAND")
    assert np.allclose(expand["s1"][CENTER_INDEX], 0.08)
    # the partial sums follow from the catalog alone: from its (bias-corrected) terms,
    # and without the per-galaxy correction from its plain P, Q, R as well
    rebuilt = BlockSums.from_terms(expand[["s1", "s2"]].tolist(), rows["qp"], rows["curv"],
                                   rows["usable"], rows["flags"], rows["pair_id"] - 30, 5)
    if cfg.estimate.correction is None:
        qp, curv, usable = pqr_terms(rows["P"].reshape(-1), rows["Q"].reshape(-1, 2),
                                     rows["R"].reshape(-1, 2, 2))
        np.testing.assert_array_equal(qp.reshape(20, 10, 2), rows["qp"])
    stored = store.read_task(3).sums
    assert np.array_equal(rebuilt.sum_qp, stored.sum_qp)
    assert np.array_equal(rebuilt.sum_curv, stored.sum_curv)


def test_task_outputs_are_independent_of_run_order():
    cfg = cfg_for()
    t = plan_tasks(60, 10)
    a = run_task(cfg, t[4], fake_measure)
    run_task(cfg, t[1], fake_measure)
    b = run_task(cfg, t[4], fake_measure)
    assert a.rows.tobytes() == b.rows.tobytes()


def test_correction_columns_and_flags(tmp_path):
    cfg = cfg_for(**{"estimate.correction": "jackknife", "sim.n_pairs": 28})
    run(cfg, tmp_path / "r", flagging_measure)
    rows, _ = read_catalog(CampaignDir(tmp_path / "r").catalog_path(0))
    assert "qp" in rows.dtype.names and "curv" in rows.dtype.names
    s = summarize(tmp_path / "r")
    # pairs 0, 7, 14, 21 rejected; 0, 5, 10, 15, 20, 25 flagged LOW_ESS (kept unless rejected)
    assert s["n_flagged"] == 10 and s["n_rejected"] == 4
    assert s["n_used"] == 48 and s["n_dropped_partner"] == 4
    cfg2 = cfg.replace(**{"estimate.drop_flags": ["EXCEPTION", "LOW_ESS"]})
    run(cfg2, tmp_path / "r2", flagging_measure)
    s2 = summarize(tmp_path / "r2")
    assert s2["n_rejected"] == 10 and s2["n_used"] == 56 - 2 * 9  # 9 pairs dropped


# --------------------------------------------------------------------------- executors
def test_process_pool_bit_identical_to_serial(reference, tmp_path):
    report = run(cfg_for(), tmp_path / "pool", executor=ProcessExecutor(2))
    assert report.complete and report.executor == "2 local processes"
    assert catalogs(tmp_path / "pool") == catalogs(reference)
    assert sums_without_timing(tmp_path / "pool") == sums_without_timing(reference)
    assert strip_timing(summarize(tmp_path / "pool")) == strip_timing(summarize(reference))


def _wait_for(pred, timeout, what):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _scheduler_address(path):
    """The address in a Dask scheduler file, or None while it is missing or incomplete."""
    try:
        return json.loads(path.read_text()).get("address")
    except (OSError, ValueError, AttributeError):
        return None


def test_dask_cli_scheduler_and_workers_bit_identical(reference, tmp_path):
    pytest.importorskip("distributed")
    dask_cli = shutil.which("dask")
    if dask_cli is None:
        pytest.skip("no dask command")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")]))
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen(
            [dask_cli, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(sched_file)], env=env, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True))
        _wait_for(sched_file.exists, 60, "the scheduler file")
        procs.append(subprocess.Popen(
            [dask_cli, "worker", "--scheduler-file", str(sched_file), "--nworkers", "2",
             "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"], env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
        # the scheduler writes the file in place: it may be empty or half written
        _wait_for(lambda: _scheduler_address(sched_file), 30, "address")
        address = _scheduler_address(sched_file)
        import distributed

        with distributed.Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        report = run_campaign(cfg_for(), tmp_path / "dask", scheduler=address,
                              measure=fake_measure)
        assert report.complete and "Dask" in report.executor
        assert catalogs(tmp_path / "dask") == catalogs(reference)
        assert sums_without_timing(tmp_path / "dask") == sums_without_timing(reference)
        # the real simulation and fit, too
        real = load_config(overrides=REAL)
        run_campaign(real, tmp_path / "real-dask", scheduler=address)
        run_campaign(real, tmp_path / "real-serial", executor=SerialExecutor())
        assert catalogs(tmp_path / "real-dask") == catalogs(tmp_path / "real-serial")
    finally:
        for p in reversed(procs):
            os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def test_dask_cluster_described_in_config(reference, tmp_path):
    pytest.importorskip("distributed")
    cluster = {"class": "distributed.LocalCluster",
               "kwargs": {"n_workers": 1, "threads_per_worker": 2, "processes": False,
                          "dashboard_address": None}, "scale": 1}
    cfg = cfg_for(**{"run.cluster": cluster, "sim.n_pairs": 30})
    report = run_campaign(cfg, tmp_path / "c", measure=fake_measure)
    assert report.complete and "distributed.LocalCluster" in report.executor
    ref = catalogs(reference)
    assert catalogs(tmp_path / "c") == {k: ref[k] for k in list(ref)[:3]}


def test_science_core_never_imports_dask(tmp_path):
    out = str(tmp_path / "r")
    code = (f"import sys; sys.path.insert(0, {TESTS!r})\n"
            "from pqrshear.campaign import run_campaign, summarize\n"
            "from pqrshear.config import load_config\n"
            "from pqrshear.runtime import SerialExecutor\n"
            "from helpers import fake_measure\n"
            "cfg = load_config(overrides={'sim.n_pairs': 10, 'run.pairs_per_task': 10})\n"
            f"run_campaign(cfg, {out!r}, executor=SerialExecutor(), measure=fake_measure)\n"
            f"summarize({out!r})\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


# --------------------------------------------------------------------------- resume, extend
def test_resume_after_sigkill_no_task_twice(reference, tmp_path):
    out = tmp_path / "killed"
    log = tmp_path / "pairs.log"
    args = [sys.executable, "-m", "pqrshear.cli", "run", "--out", str(out), "--no-progress",
            "--workers", "2", "--set", "sim.n_pairs=60", "--set", "sim.s2n=20",
            "--set", "run.pairs_per_task=10", "--measure", "helpers:fake_measure",
            "--set", "run.progress=false", "--set", "estimate.blocks_per_task=5"]
    # 2 s per task: the kill must land before the last tasks finish (4 tasks after the
    # first two, on 2 workers: 4 s), however slow a loaded machine is to poll and signal
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")]),
               PQR_TEST_LOG=str(log), PQR_TEST_SLEEP="0.2", PQR_TEST_TAG="first")
    proc = subprocess.Popen(args, env=env, cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        # finished tasks only: a sums file being written is a temporary (.NAME.tmp-PID-N)
        _wait_for(lambda: len(CampaignDir(out).done_indices()) >= 2, 90, "two tasks")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and its pool, like a lost node
        proc.wait()
    done_before = CampaignDir(out).done_indices()
    assert 2 <= len(done_before) < 6
    env.update(PQR_TEST_TAG="second", PQR_TEST_SLEEP="0")
    rc = subprocess.run(args, env=env, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert rc.returncode == 0, rc.stderr
    assert "already done" in rc.stdout
    second = [int(line.split()[1]) for line in log.read_text().splitlines()
              if line.startswith("second")]
    assert second and not {p // 10 for p in second} & done_before  # nothing done re-ran
    assert len(second) == len(set(second))
    assert catalogs(out) == catalogs(reference)
    assert sums_without_timing(out) == sums_without_timing(reference)
    assert strip_timing(summarize(out)) == strip_timing(summarize(reference))
    assert not [n for n in os.listdir(out / "catalogs") if n.startswith(".")]


def _all_rows(path):
    folder = os.path.join(path, "catalogs")
    rows = np.concatenate([read_catalog(os.path.join(folder, n))[0]
                           for n in sorted(os.listdir(folder))])
    rows = rows[np.argsort(rows["id"])]
    return {n: rows[n] for n in rows.dtype.names if n != "task"}


def test_extend_keeps_finished_tasks_and_the_galaxies(reference, tmp_path, monkeypatch):
    log = tmp_path / "log"
    monkeypatch.setenv("PQR_TEST_LOG", str(log))
    out = tmp_path / "grow"
    run(cfg_for(**{"sim.n_pairs": 25}), out)
    assert sorted(CampaignDir(out).done_indices()) == [0, 1, 2]
    short = read_bytes(CampaignDir(out).sums_path(2))
    log.write_text("")
    report = run(cfg_for(), out, extend=True)
    assert report.n_skipped == 3 and report.n_run == 4  # the short task 2 is kept
    assert read_bytes(CampaignDir(out).sums_path(2)) == short
    ran = sorted(int(line.split()[1]) for line in log.read_text().splitlines())
    assert ran == list(range(25, 60))  # each new pair once, none of the old
    # the same galaxies as a campaign of 60 pairs from the start, grouped differently
    ours, ref = _all_rows(out), _all_rows(reference)
    for name in ref:
        np.testing.assert_array_equal(ours[name], ref[name], err_msg=name)
    s, r = summarize(out), summarize(reference)
    assert s["n_objects"] == r["n_objects"] and s["n_tasks"] == 7
    np.testing.assert_allclose(s["shear"], r["shear"], rtol=0, atol=1e-14)


def test_resume_without_the_size_does_not_grow(tmp_path, monkeypatch):
    out = tmp_path / "g"
    run(cfg_for(**{"sim.n_pairs": 20}), out)
    report = run(cfg_for(), out)  # sim.n_pairs not given: resume at the campaign's size
    assert report.n_run == 0 and report.n_pairs == 20 and report.n_tasks == 2
    assert any("give sim.n_pairs=60" in n for n in report.notes)
    assert CampaignDir(out).config().sim.n_pairs == 20


def test_small_files_alone_resume_and_extend(reference, tmp_path, monkeypatch):
    """A campaign copied without its catalogs (manifest, config, sums: what results/
    commits) summarises identically, reruns nothing, and extends with new tasks only."""
    import shutil

    log = tmp_path / "log"
    monkeypatch.setenv("PQR_TEST_LOG", str(log))
    out = tmp_path / "small"
    run(cfg_for(**{"sim.n_pairs": 40}), out)
    before = strip_timing(summarize(out, write=False))
    shutil.rmtree(out / "catalogs")
    assert strip_timing(summarize(out, write=False)) == before
    log.write_text("")
    report = run(cfg_for(**{"sim.n_pairs": 40}), out)
    assert report.n_run == 0 and log.read_text() == ""
    report = run(cfg_for(), out, extend=True)
    assert report.n_run == 2  # tasks 4 and 5 of the full plan only
    assert sums_without_timing(out) == sums_without_timing(reference)



def test_changed_config_refused_and_directory_untouched(reference, tmp_path):
    out = tmp_path / "c"
    shutil.copytree(reference, out)
    before = tree(out)
    with pytest.raises(RunError) as err:
        run(cfg_for(**{"sim.s2n": 30}), out)
    assert "sim.s2n" in str(err.value)
    with pytest.raises(ConfigError) as err:
        run(cfg_for(**{"sim.n_pairs": 50}), out, extend=True)
    assert err.value.key == "sim.n_pairs"
    assert tree(out) == before
    # executor settings may change: nothing to run, nothing rewritten but the manifest
    report = run_campaign(cfg_for(**{"run.n_workers": 3}), out, measure=fake_measure)
    assert report.n_run == 0 and report.n_skipped == 6
    assert catalogs(out) == catalogs(reference)


def test_not_a_campaign_directory(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "other.txt").write_text("mine")
    with pytest.raises(RunError):
        run(cfg_for(), tmp_path / "x")
    assert os.listdir(tmp_path / "x") == ["other.txt"]


def test_failing_task_recorded_others_finish(tmp_path):
    out = tmp_path / "f"
    cfg = cfg_for()
    report = run(cfg, out, failing_measure)
    assert report.n_failed == 1 and list(report.failures) == [2]
    assert "boom in pair 20" in report.failures[2]
    man = read_json(out / "manifest.json")
    assert list(man["failed"]) == ["2"] and "RuntimeError" in man["failed"]["2"]
    assert sorted(CampaignDir(out).done_indices()) == [0, 1, 3, 4, 5]
    s = summarize(out)
    assert s["n_tasks_failed"] == 1 and not s["complete"] and s["n_objects"] == 100
    # a fixed measurement retries only the failed task
    report = run(cfg, out)
    assert report.n_run == 1 and report.complete
    assert read_json(out / "manifest.json")["failed"] == {}


def test_failing_task_in_process_pool(tmp_path):
    cfg = cfg_for(**{"sim.n_pairs": 40})
    report = run(cfg, tmp_path / "f", failing_measure, executor=ProcessExecutor(2))
    assert list(report.failures) == [2] and report.n_run == 4


def test_second_concurrent_run_refused(tmp_path):
    out = tmp_path / "l"
    run(cfg_for(**{"sim.n_pairs": 10}), out)
    store = CampaignDir(out)
    store.lock()
    try:
        with pytest.raises(RunError, match="another pqrshear run"):
            run(cfg_for(**{"sim.n_pairs": 10}), out)
    finally:
        store.unlock()


# --------------------------------------------------------------------------- pieces
def test_atomic_catalog_write_keeps_old_file(tmp_path, monkeypatch):
    rows = np.zeros(3, dtype=[("a", "f8"), ("b", "i4", (2,))])
    path = tmp_path / "c.fits"
    write_catalog(path, rows, {"SEED": 1})
    old = path.read_bytes()

    def broken(*a):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken)
    with pytest.raises(OSError):
        write_catalog(path, np.ones(3, dtype=rows.dtype), {"SEED": 2})
    assert path.read_bytes() == old and os.listdir(tmp_path) == ["c.fits"]


def test_measure_adapter_helpers():
    from dataclasses import dataclass
    from types import SimpleNamespace

    @dataclass
    class Spec:
        model: str
        s2n: float
        shear: tuple

    spec = _sim_spec(Spec, cfg_for(**{"sim.s2n": "inf"}))
    assert spec == Spec("exp", float("inf"), (0.08, 0.0))
    samples = np.arange(24.0).reshape(4, 6) / 100
    res = SimpleNamespace(flags=0, pars=np.ones(6), pars_err=np.ones(6), s2n=12.0, nlike=99,
                          samples=samples, weights=np.ones(4), ess=3.5)
    m = from_fit_result({"g1": 0.1}, res)
    assert np.array_equal(m.g1, samples[:, 2]) and np.array_equal(m.g2, samples[:, 3])
    assert m.nlike == 99 and m.ess == 3.5
    assert import_measure("helpers:fake_measure") is fake_measure
    for bad in ("no_such_module:f", "helpers:nothing", "helpers", "helpers:N_SAMPLES"):
        with pytest.raises(RunError):
            import_measure(bad)


# --------------------------------------------------------------------------- the real adapter
REAL = {"sim.n_pairs": 4, "run.pairs_per_task": 2, "fit.sampler": "isample",
        "fit.isample.n_samples": 200, "run.progress": False, "estimate.blocks_per_task": 2}


def test_real_measurement_wiring():
    from pqrshear.campaign.task import sim_spec
    from pqrshear.sim import simulate_pair

    cfg = load_config(overrides=REAL)
    out = run_task(cfg, plan_tasks(4, 2)[1])
    rows = out.rows
    pair = simulate_pair(sim_spec(cfg), pair_rng(cfg.seed, 2, 2))  # the first pair of task 1
    for m in (0, 1):
        t = pair.truth[m]
        assert rows["true_g1"][m] == t.g[0] and rows["true_g02"][m] == t.g0[1]
        assert rows["true_T"][m] == t.T_sheared and rows["true_noise"][m] == t.noise_sigma
    assert rows["true_g01"][0] == -rows["true_g01"][1]
    assert np.all(rows["n_samples"] == 200) and np.all(rows["nlike"] > 200)
    for p in ("v", "u", "g1", "g2", "T", "flux", "psf_T", "chi2per"):
        assert np.all(np.isfinite(rows[p])), p
    assert np.all(rows["ess"] > 0)
    assert np.all(rows["P"][:, CENTER_INDEX] > 0) and rows["usable"].all()
    assert np.all(np.abs(rows["g1"] - rows["true_g1"]) < 0.3)
    assert np.all(rows["n_epochs"] == 1) and not rows["epoch_flags_or"].any()


def test_campaign_catalog_counts_the_exposures():
    """With ``sim.n_epochs`` the catalog says how many exposures each fit used."""
    cfg = load_config(overrides={**REAL, "sim.n_epochs": 3, "fit.psf_fit": "lm",
                                 "fit.pixel_integration": "box"})
    rows = run_task(cfg, plan_tasks(4, 2)[0]).rows
    assert np.all(rows["n_epochs"] == 3) and not rows["epoch_flags_or"].any()


def test_real_campaign_serial_and_pool_identical(tmp_path):
    cfg = load_config(overrides=REAL)
    run_campaign(cfg, tmp_path / "s", executor=SerialExecutor())
    run_campaign(cfg, tmp_path / "p", executor=ProcessExecutor(2))
    assert catalogs(tmp_path / "s") == catalogs(tmp_path / "p")
    s = summarize(tmp_path / "p")
    assert s["n_objects"] == 8 and s["sampler"] == "isample" and s["seconds_per_object"] > 0


def test_simulation_checks_run_before_anything_is_written(tmp_path, monkeypatch):
    import importlib.util

    real_find_spec = importlib.util.find_spec

    def no_galsim(name, *args, **kw):
        return None if name == "galsim" else real_find_spec(name, *args, **kw)

    monkeypatch.setattr(importlib.util, "find_spec", no_galsim)
    cfg = load_config(overrides={**REAL, "sim.backend": "galsim"})
    with pytest.raises(ConfigError) as err:
        run_campaign(cfg, tmp_path / "g")
    assert err.value.key == "sim.backend" and "sim.backend" in str(err.value)
    assert not (tmp_path / "g").exists()


def test_read_catalog_decodes_logical_columns(tmp_path):
    """FITS logical columns come back as booleans, not as the bytes T/F (84/70)."""
    from pqrshear.io import read_catalog, write_catalog

    rows = np.zeros(3, dtype=[("a", "f8"), ("usable", "?", (10,))])
    rows["usable"][0, 3] = True
    rows["usable"][1] = True
    write_catalog(str(tmp_path / "x.fits"), rows)
    back, _ = read_catalog(str(tmp_path / "x.fits"))
    assert back["usable"].dtype == bool
    np.testing.assert_array_equal(back["usable"], rows["usable"])
