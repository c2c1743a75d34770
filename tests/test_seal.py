"""Sealed campaigns: a finished campaign's sums kept as its jackknife groups' alone.

A sealed campaign summarises to the bit as before (timings too), the seal is refused for
an unfinished campaign or one whose summary it does not reproduce (a corrupted seal is
caught before anything is removed), a damaged seal is a named error, and what sealing
drops (resuming, growing, packing, one task's sums, another number of groups, a part of
the tasks in a comparison) is refused in one line naming the way out.  Campaigns use
``helpers.fake_measure`` with 30 blocks merged into 7 jackknife groups.
"""

import json
import os
import shutil

import numpy as np
import pytest

from helpers import failing_measure, fake_measure, tree
from pqrshear.campaign import (
    CampaignDir,
    compare_campaigns,
    pack_campaign,
    run_campaign,
    seal_campaign,
    summarize,
)
from pqrshear.campaign import seal as seal_module
from pqrshear.campaign.pack import summary_differences
from pqrshear.campaign.sealed import SEAL_FILE, SealedSums, seal_bytes
from pqrshear.cli import main
from pqrshear.config import load_config
from pqrshear.errors import PackError, RunError, SealError
from pqrshear.runtime import SerialExecutor

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "results",
                       "validation")
GROUPS = 7


def cfg_for(**over):
    base = {"sim.n_pairs": 60, "sim.s2n": 20, "run.pairs_per_task": 10, "run.progress": False,
            "estimate.blocks_per_task": 5, "estimate.max_jackknife_groups": GROUPS}
    base.update(over)
    return load_config(overrides=base)


def run(cfg, out, measure=fake_measure, **kw):
    return run_campaign(cfg, out, measure=measure, executor=SerialExecutor(), **kw)


def texts_of(path):
    store = CampaignDir(path)
    return {k: store.task_text(k) for k in sorted(store.done_indices())}


@pytest.fixture
def campaign(tmp_path):
    out = str(tmp_path / "run")
    run(cfg_for(), out)
    summarize(out)
    return out


def test_a_sealed_campaign_summarises_identically(campaign):
    before = summarize(campaign, write=False)
    report = seal_campaign(campaign)
    assert report.written and (report.n_tasks, report.n_blocks, report.n_groups) == (6, 30, 7)
    assert report.n_files == 6 and report.seal_bytes == os.path.getsize(
        os.path.join(campaign, SEAL_FILE))
    assert not os.path.exists(os.path.join(campaign, "sums"))
    after = summarize(campaign, write=False)
    assert json.dumps(after) == json.dumps(before)  # every float bit, timings too
    assert after["jackknife_groups"] == GROUPS
    with np.load(os.path.join(campaign, SEAL_FILE)) as z:  # a standard .npz
        assert z["sums.sum_qp"].shape == (GROUPS, 10, 2) and int(z["sums.n_blocks"]) == 30
    kept = tree(campaign)
    again = seal_campaign(campaign)  # idempotent: checked again, nothing changed
    assert not again.written and again.n_files == 0 and again.n_groups == GROUPS
    assert tree(campaign) == kept


def test_the_group_sums_are_the_summarys_to_the_bit(campaign):
    store = CampaignDir(campaign)
    blocks, _, _ = store.combined_sums(sorted(store.done_indices()), GROUPS)
    merged = blocks.merged(GROUPS)
    qp, curv = blocks.grouped(GROUPS)
    assert np.array_equal(merged.sum_qp, qp) and np.array_equal(merged.sum_curv, curv)
    assert merged.n_objects.sum() == blocks.n_objects.sum()
    # the same sums give the same seal, whatever order they come in
    texts = texts_of(campaign)
    assert seal_bytes(texts, GROUPS) == seal_bytes(dict(reversed(texts.items())), GROUPS)


def test_a_packed_and_a_paired_campaign_seal(tmp_path, campaign):
    before = summarize(campaign, write=False)
    pack_campaign(campaign)
    report = seal_campaign(campaign)
    assert report.n_files == 1 and not os.path.exists(os.path.join(campaign, "sums.npz"))
    assert json.dumps(summarize(campaign, write=False)) == json.dumps(before)
    out = str(tmp_path / "paired")
    run(cfg_for(**{"sim.paired_shear": True, "sim.shear": [0.02, 0.0]}), out)
    paired = summarize(out)
    seal_campaign(out)
    assert json.dumps(summarize(out, write=False)) == json.dumps(paired)
    assert CampaignDir(out).sealed().combined(range(6), GROUPS)[1].n_blocks == GROUPS


# ---------------------------------------------------------------------- the checks
def test_sealing_refuses_an_unfinished_campaign(tmp_path):
    out = str(tmp_path / "half")
    run(cfg_for(), out, measure=failing_measure)  # task 2 fails
    summarize(out)
    kept = tree(out)
    with pytest.raises(SealError, match="not finished .5 of its 6 tasks are done"):
        seal_campaign(out)
    assert tree(out) == kept
    assert main(["seal", out]) == 2


def test_sealing_needs_a_summary_it_reproduces(campaign):
    path = os.path.join(campaign, "summary.json")
    with open(path) as fh:
        s = json.load(fh)
    s["shear"][0] += 1e-9
    with open(path, "w") as fh:
        json.dump(s, fh)
    kept = tree(campaign)
    with pytest.raises(SealError, match="summary.json is not reproduced"):
        seal_campaign(campaign)
    os.unlink(path)
    with pytest.raises(SealError, match="no summary.json"):
        seal_campaign(campaign)
    kept.pop("summary.json")
    assert tree(campaign) == kept


@pytest.mark.parametrize("rel", [1e-6, 1e-10])
def test_the_check_catches_a_corrupted_seal(campaign, monkeypatch, rel):
    """A seal with one task's sum off (by 1e-6: the summary moves by 5e-9; by 1e-10:
    within 1e-12 of summary.json, but not the bits the per-task sums give) is refused
    before anything is written or removed."""
    def corrupted(texts, max_groups, parts=()):
        d = json.loads(texts[3])
        d["sums"]["sum_qp"][1][5][0] *= 1 + rel
        return seal_bytes({**texts, 3: json.dumps(d).encode()}, max_groups, parts)

    monkeypatch.setattr(seal_module, "seal_bytes", corrupted)
    kept = tree(campaign)
    with pytest.raises(SealError, match="not reproduced|differs from the one") as err:
        seal_campaign(campaign)
    assert ("not reproduced" in str(err.value)) == (rel > 1e-8)
    assert tree(campaign) == kept


def test_a_seal_that_no_longer_reproduces_its_summary_is_caught(campaign):
    texts = texts_of(campaign)
    seal_campaign(campaign)
    d = json.loads(texts[0])
    d["sums"]["sum_curv"][0][5][0][0] *= 1.001
    with open(os.path.join(campaign, SEAL_FILE), "wb") as fh:
        fh.write(seal_bytes({**texts, 0: json.dumps(d).encode()}, GROUPS))
    with pytest.raises(SealError, match="summary.json is not reproduced"):
        seal_campaign(campaign)


@pytest.mark.parametrize("how", ["truncated", "flipped"])
def test_a_damaged_seal_is_a_named_error(campaign, how, capsys):
    seal_campaign(campaign)
    path = os.path.join(campaign, SEAL_FILE)
    data = bytearray(open(path, "rb").read())
    if how == "truncated":
        data = data[: len(data) // 2]
    else:
        data[len(data) // 3] ^= 0xFF
    with open(path, "wb") as fh:
        fh.write(data)
    with pytest.raises(SealError, match="sealed.npz"):
        summarize(campaign, write=False)
    assert main(["summarize", campaign, "--no-write"]) == 2
    assert "sealed.npz" in capsys.readouterr().err


# ---------------------------------------------------------------------- what is lost
def test_what_sealing_drops_is_refused_in_one_line(campaign, capsys):
    seal_campaign(campaign)
    kept = tree(campaign)
    for extend, n in ((False, 60), (True, 95)):
        with pytest.raises(SealError, match="is sealed .*cannot be resumed or extended; "
                           "restore its per-task sums") as err:
            run(cfg_for(**{"sim.n_pairs": n}), campaign, extend=extend)
        assert "\n" not in str(err.value)
    with pytest.raises(SealError, match="no per-task sums to pack"):
        pack_campaign(campaign)
    assert main(["pack", campaign]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "is sealed" in lines[0] and "git checkout" in lines[0]
    store = CampaignDir(campaign)
    with pytest.raises(SealError, match="task 2 are not kept"):
        store.read_task(2)
    with pytest.raises(SealError, match="not of these 3"):
        store.combined_sums([0, 1, 2], GROUPS)
    with pytest.raises(SealError, match="sealed with 7 jackknife groups"):
        summarize(campaign, write=False, max_groups=5)
    assert isinstance(SealError("x"), RunError) and not isinstance(SealError("x"), PackError)
    assert tree(campaign) == kept


def test_an_interrupted_seal_is_refused_then_finished(campaign):
    before = summarize(campaign, write=False)
    files = {n: open(os.path.join(campaign, "sums", n), "rb").read()
             for n in os.listdir(os.path.join(campaign, "sums"))}
    seal_campaign(campaign)
    os.makedirs(os.path.join(campaign, "sums"))
    for n, b in files.items():  # as if killed before it removed them
        with open(os.path.join(campaign, "sums", n), "wb") as fh:
            fh.write(b)
    with pytest.raises(SealError, match="holds both sealed.npz and per-task sums"):
        summarize(campaign, write=False)
    report = seal_campaign(campaign)
    assert report.written and report.n_files == 6
    assert json.dumps(summarize(campaign, write=False)) == json.dumps(before)


def test_compared_campaigns_sealed_on_all_their_tasks(tmp_path, campaign):
    other = str(tmp_path / "other")
    run(cfg_for(**{"sim.s2n": 30, "sim.n_pairs": 95}), other)  # 4 tasks more
    summarize(other)
    before = compare_campaigns(campaign, other, max_groups=GROUPS)
    assert before["n_tasks"] == 6
    seal_campaign(campaign)
    assert compare_campaigns(campaign, other, max_groups=GROUPS) == before
    with pytest.raises(SealError, match="sealed with 7 jackknife groups"):
        compare_campaigns(campaign, other)  # 1000 groups: not what it keeps
    seal_campaign(other)  # 10 tasks, 6 in common: the seal keeps no part of them
    with pytest.raises(SealError, match="not of these 6"):
        compare_campaigns(campaign, other, max_groups=GROUPS)
    shutil.rmtree(other)
    run(cfg_for(**{"sim.s2n": 30, "sim.n_pairs": 95}), other)
    summarize(other)
    report = seal_campaign(other, compare_with=[campaign])  # keeps the 6 in common too
    assert report.n_parts == 1 and report.n_tasks == 10
    assert compare_campaigns(campaign, other, max_groups=GROUPS) == before
    assert SealedSums(os.path.join(other, SEAL_FILE)).parts() == [list(range(6))]
    assert not seal_campaign(other, compare_with=[campaign]).written


def test_the_cli_seals(campaign, capsys):
    assert main(["seal", "--dry-run", campaign]) == 0
    out = capsys.readouterr().out
    assert "would seal 6 tasks, 30 blocks in 7 jackknife groups" in out
    assert os.path.isdir(os.path.join(campaign, "sums"))
    assert main(["seal", campaign]) == 0
    assert "replacing 6 per-task sums files" in capsys.readouterr().out
    assert main(["seal", campaign]) == 0
    assert "already sealed" in capsys.readouterr().out


def test_a_committed_campaign_seals_and_reproduces_its_summary(tmp_path):
    src = os.path.join(RESULTS, "fig2-exp-s1000")
    dst = str(tmp_path / "copy")
    shutil.copytree(src, dst)
    with open(os.path.join(src, "summary.json")) as fh:
        committed = json.load(fh)
    report = seal_campaign(dst)
    assert report.written and report.seal_bytes < report.removed_bytes
    assert summary_differences(summarize(dst, write=False), committed) == []
    assert SealedSums(os.path.join(dst, SEAL_FILE)).n_groups == report.n_groups
