"""Packed partial sums: a campaign's sums files in one ``sums.npz``, read like the files.

The packed campaign summarises identically, a damaged pack is a named error (never a
silent loss), packing refuses a campaign with a missing or altered sums file and leaves it
as it was, and a packed campaign resumes, grows and is packed again.  Campaigns use
``helpers.fake_measure`` (milliseconds per task), as in ``test_campaign.py``.
"""

import json
import os
import shutil

import numpy as np
import pytest

from helpers import fake_measure, tree
from pqrshear.campaign import CampaignDir, pack_campaign, run_campaign, summarize
from pqrshear.campaign.pack import summary_differences
from pqrshear.campaign.packed import PACK_FILE, PackedSums, pack_bytes
from pqrshear.campaign.summary import TIMING_KEYS
from pqrshear.cli import main
from pqrshear.config import load_config
from pqrshear.errors import PackError, RunError
from pqrshear.runtime import SerialExecutor

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "results",
                       "validation")


def cfg_for(**over):
    base = {"sim.n_pairs": 60, "sim.s2n": 20, "run.pairs_per_task": 10, "run.progress": False,
            "estimate.blocks_per_task": 5}
    base.update(over)
    return load_config(overrides=base)


def run(cfg, out, **kw):
    return run_campaign(cfg, out, measure=fake_measure, executor=SerialExecutor(), **kw)


def sums_files(path):
    folder = os.path.join(path, "sums")
    if not os.path.isdir(folder):
        return {}
    return {n: open(os.path.join(folder, n), "rb").read() for n in sorted(os.listdir(folder))}


def without_timing(s):
    return {k: v for k, v in s.items() if k not in TIMING_KEYS}


@pytest.fixture
def campaign(tmp_path):
    out = str(tmp_path / "run")
    run(cfg_for(), out)
    summarize(out)
    return out


def test_packed_campaign_summarises_identically(campaign):
    before = summarize(campaign, write=False)
    files = sums_files(campaign)
    report = pack_campaign(campaign)
    assert report.written and report.summary_checked
    assert (report.n_tasks, report.n_files) == (6, 6)
    assert report.file_bytes == sum(len(b) for b in files.values())
    assert report.pack_bytes == os.path.getsize(os.path.join(campaign, PACK_FILE))
    assert not os.path.exists(os.path.join(campaign, "sums"))
    after = summarize(campaign, write=False)
    assert json.dumps(after) == json.dumps(before)  # every float bit, timings too
    assert not summary_differences(after, before)
    store = CampaignDir(campaign)
    for name, text in files.items():  # each sums file rebuilt byte for byte
        assert store.task_text(int(name[5:11])) == text
    # a standard .npz: numpy reads it
    with np.load(os.path.join(campaign, PACK_FILE)) as z:
        assert z["sums.sum_qp"].dtype == np.float64 and list(z["task"]) == list(range(6))
    # packing again has nothing to do and rewrites nothing
    again = pack_campaign(campaign)
    assert not again.written and again.n_files == 0 and again.n_tasks == 6


def test_a_paired_campaign_packs_both_halves(tmp_path):
    out = str(tmp_path / "paired")
    run(cfg_for(**{"sim.paired_shear": True, "sim.shear": [0.02, 0.0]}), out)
    before = summarize(out)
    assert before["paired_shear"]
    pack_campaign(out)
    assert json.dumps(summarize(out, write=False)) == json.dumps(before)
    assert CampaignDir(out).read_task(3).sums_minus is not None


def test_a_committed_campaign_packs_and_reproduces_its_summary(tmp_path):
    src = os.path.join(RESULTS, "fig2-exp-s1000")
    dst = str(tmp_path / "copy")
    shutil.copytree(src, dst)
    with open(os.path.join(src, "summary.json")) as fh:
        committed = json.load(fh)
    report = pack_campaign(dst)
    assert report.summary_checked and report.pack_bytes < report.file_bytes / 2
    assert summary_differences(summarize(dst, write=False), committed) == []


def test_the_summary_comparison_can_fail():
    s = {"shear": [0.01, 0.0], "shear_err": [1e-3, 1e-3], "m": [0.0, None],
         "m_err": [1e-3, None], "c": [None, 0.0], "c_err": [None, 1e-3], "n_used": 10,
         "by_expand": {}}
    assert summary_differences(dict(s), s) == []
    assert summary_differences({**s, "shear": [0.01 + 2e-12, 0.0]}, s)
    assert summary_differences({**s, "m": [None, None]}, s)
    assert summary_differences({**s, "n_used": 11}, s)


def test_deterministic_bytes(campaign):
    store = CampaignDir(campaign)
    texts = {k: store.task_text(k) for k in store.done_indices()}
    assert pack_bytes(texts) == pack_bytes(dict(reversed(list(texts.items()))))


# ---------------------------------------------------------------------- damaged packs
def _damage(path, how):
    data = bytearray(open(path, "rb").read())
    if how == "truncated":
        data = data[: len(data) // 2]
    elif how == "flipped":
        data[len(data) // 3] ^= 0xFF
    else:
        data = bytearray(b"not a pack at all\n")
    with open(path, "wb") as fh:
        fh.write(data)


@pytest.mark.parametrize("how", ["truncated", "flipped", "garbage"])
def test_a_damaged_pack_is_a_named_error(campaign, how):
    pack_campaign(campaign)
    pack = os.path.join(campaign, PACK_FILE)
    _damage(pack, how)
    kept = tree(campaign)
    with pytest.raises(PackError, match="sums.npz") as err:
        summarize(campaign, write=False)
    assert isinstance(err.value, RunError)
    with pytest.raises(PackError, match="sums.npz"):
        run(cfg_for(), campaign)  # a run refuses; it never drops the pack's tasks
    assert main(["summarize", campaign, "--no-write"]) == 2
    assert tree(campaign) == kept


def test_a_pack_that_does_not_match_the_manifest_is_refused(campaign):
    """A readable pack whose sums differ from what the manifest recorded for the files."""
    pack_campaign(campaign)
    store = CampaignDir(campaign)
    texts = {k: store.task_text(k) for k in store.done_indices()}
    d = json.loads(texts[2])
    d["sums"]["sum_qp"][0][0][0] += 1e-9
    texts[2] = (json.dumps(d, separators=(",", ":")) + "\n").encode()
    with open(store.pack_path, "wb") as fh:
        fh.write(pack_bytes(texts))
    PackedSums(store.pack_path)  # consistent as a file
    with pytest.raises(PackError, match="task 2 do not match the checksum"):
        run(cfg_for(), campaign)


def test_a_pack_of_inconsistent_arrays_is_a_named_error(tmp_path, campaign):
    import io
    import zipfile

    pack_campaign(campaign)
    pack = os.path.join(campaign, PACK_FILE)
    with zipfile.ZipFile(pack) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist()}
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.zeros((3, 10, 2)))
    members["sums.sum_qp.npy"] = buf.getvalue()  # 3 blocks where there are 30
    with zipfile.ZipFile(pack, "w") as zf:
        for name, raw in members.items():
            zf.writestr(name, raw)
    with pytest.raises(PackError, match="not a consistent packed-sums file.*sums.sum_qp"):
        summarize(campaign, write=False)


# ---------------------------------------------------------------------- refusals
def test_packing_refuses_a_missing_sums_file(campaign):
    os.unlink(os.path.join(campaign, "sums", "task-000002.json"))
    kept = tree(campaign)
    with pytest.raises(PackError, match=r"sums/task-000002\.json"):
        pack_campaign(campaign)
    assert tree(campaign) == kept
    assert main(["pack", campaign]) == 2


@pytest.mark.parametrize("with_checksums", [True, False])
def test_packing_refuses_a_corrupted_sums_file(campaign, with_checksums):
    path = os.path.join(campaign, "sums", "task-000004.json")
    if not with_checksums:  # a task done after the last manifest write
        man_path = os.path.join(campaign, "manifest.json")
        with open(man_path) as fh:
            man = json.load(fh)
        man["checksums"] = {}
        with open(man_path, "w") as fh:
            json.dump(man, fh)
    text = open(path, "rb").read()
    with open(path, "wb") as fh:
        fh.write(text[: len(text) // 2])
    kept = tree(campaign)
    with pytest.raises(PackError, match=r"task-000004\.json"):
        pack_campaign(campaign)
    assert tree(campaign) == kept


def test_packing_refuses_a_stale_summary(campaign):
    path = os.path.join(campaign, "summary.json")
    with open(path) as fh:
        s = json.load(fh)
    s["shear"][0] += 1e-9
    with open(path, "w") as fh:
        json.dump(s, fh)
    kept = tree(campaign)
    with pytest.raises(PackError, match="summary.json is not reproduced"):
        pack_campaign(campaign)
    assert tree(campaign) == kept


def test_a_sums_file_beside_the_pack_is_read_and_a_conflict_refused(campaign):
    before = summarize(campaign, write=False)
    pack_campaign(campaign)
    store = CampaignDir(campaign)
    d = json.loads(store.task_text(0))
    d["sums"]["sum_qp"] = (np.array(d["sums"]["sum_qp"]) + 1e-3).tolist()
    os.makedirs(os.path.join(campaign, "sums"))
    with open(os.path.join(campaign, "sums", "task-000000.json"), "w") as fh:
        json.dump(d, fh)
    assert summarize(campaign, write=False)["shear"] != before["shear"]  # the file wins
    kept = tree(campaign)
    with pytest.raises(PackError, match=r"task-000000\.json (does not match|differs)"):
        pack_campaign(campaign)
    assert tree(campaign) == kept


def test_a_dry_run_writes_nothing(campaign):
    kept = tree(campaign)
    report = pack_campaign(campaign, dry_run=True)
    assert not report.written and report.n_files == 6 and report.pack_bytes > 0
    assert tree(campaign) == kept


def test_packing_refuses_a_campaign_in_use(campaign):
    store = CampaignDir(campaign)
    store.lock()
    try:
        with pytest.raises(RunError, match="another pqrshear run"):
            pack_campaign(campaign)
    finally:
        store.unlock()


# ---------------------------------------------------------------------- resume and grow
def test_a_packed_campaign_resumes_grows_and_packs_again(tmp_path, campaign):
    pack_campaign(campaign)
    again = run(cfg_for(), campaign)  # resume: nothing to do
    assert (again.n_skipped, again.n_run) == (6, 0)
    grown = run(cfg_for(**{"sim.n_pairs": 95}), campaign, extend=True)
    assert (grown.n_skipped, grown.n_run) == (6, 4)  # 95 pairs: 9 tasks of 10 and one of 5
    assert sorted(sums_files(campaign)) == [f"task-{k:06d}.json" for k in range(6, 10)]
    mixed = summarize(campaign)
    fresh = str(tmp_path / "fresh")
    run(cfg_for(**{"sim.n_pairs": 95}), fresh)
    assert without_timing(mixed) == without_timing(summarize(fresh, write=False))
    report = pack_campaign(campaign)
    assert (report.n_tasks, report.n_files) == (10, 4) and report.summary_checked
    assert json.dumps(summarize(campaign, write=False)) == json.dumps(mixed)
    assert CampaignDir(campaign).packed().indices() == set(range(10))


def test_a_packed_campaign_rebuilds_its_manifest(campaign):
    pack_campaign(campaign)
    os.unlink(os.path.join(campaign, "manifest.json"))
    report = run(cfg_for(), campaign)
    assert report.n_skipped == 6 and any("rebuilt" in n for n in report.notes)
    man = CampaignDir(campaign).manifest()
    store = CampaignDir(campaign)
    for k in range(6):  # the sums files' checksums, from the bytes the pack rebuilds
        assert man["checksums"][str(k)][store.sums_key(k)]


def test_the_cli_packs(campaign, capsys):
    assert main(["pack", "--dry-run", campaign]) == 0
    assert "would pack 6 sums files" in capsys.readouterr().out
    assert main(["pack", campaign]) == 0
    assert "packed 6 sums files" in capsys.readouterr().out
    assert main(["pack", campaign]) == 0
    assert "nothing to pack" in capsys.readouterr().out
