"""The run layer: progress output, the driver loop and Ctrl-C, executors, work directories."""

import io
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from pqrshear.errors import ConfigError, RunError
from pqrshear.runtime import Progress, SerialExecutor, WorkDir, drive
from pqrshear.runtime.executors import DaskExecutor, check_cluster_class
from pqrshear.runtime.progress import format_duration

TESTS = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(TESTS)


class TTY(io.StringIO):
    def isatty(self):
        return True


# --------------------------------------------------------------------------- progress
def test_progress_bar_on_a_terminal():
    tty = TTY()
    with Progress(4, "tasks", 20, stream=tty) as bar:
        bar.update()
        bar.update(failed=True)
        bar.write("a message")
    text = tty.getvalue()
    assert "2/4" in text and "obj/s" in text and "1 failed" in text and "a message" in text


def test_progress_plain_lines_when_not_a_terminal(monkeypatch):
    log = io.StringIO()
    clock = [100.0]
    monkeypatch.setattr(time, "monotonic", lambda: clock[0])
    bar = Progress(10, "chunks", 50, stream=log, interval=30.0)
    clock[0] = 160.0  # a minute of compiling before the first unit finished
    bar.update()
    assert "1/10 chunks" in log.getvalue() and "ETA ?" in log.getvalue()
    clock[0] = 170.0
    bar.update()  # within the interval: no line
    assert log.getvalue().count("\n") == 1
    clock[0] = 200.0
    bar.update()
    line = log.getvalue().splitlines()[-1]
    # the rate comes from finished work only: 2 units in the 40 s since the first
    assert line.startswith("pqrshear: 3/10 chunks (30 %)") and "2.5 objects/s" in line
    assert "ETA 2:20" in line  # 7 units at 0.05 per second, not counting the compile
    assert "\x1b" not in log.getvalue() and "\r" not in log.getvalue()


def test_progress_disabled_prints_nothing():
    for stream in (io.StringIO(), TTY()):
        with Progress(3, stream=stream, enabled=False) as bar:
            bar.update()
        assert stream.getvalue() == ""


def test_format_duration():
    assert format_duration(3725) == "1:02:05" and format_duration(65) == "1:05"
    assert format_duration(None) == "?" and format_duration(float("inf")) == "?"


# --------------------------------------------------------------------------- the driver
class ScriptedExecutor(SerialExecutor):
    """Runs units in order; raises KeyboardInterrupt in ``wait`` at the given calls."""

    n_workers = 2

    def __init__(self, interrupt_at=()):
        super().__init__()
        self.calls = 0
        self.interrupt_at = set(interrupt_at)
        self.terminated = False
        self.cancelled = []

    def wait(self, handles, timeout=None):
        self.calls += 1
        if self.calls in self.interrupt_at:
            raise KeyboardInterrupt
        return super().wait(handles, timeout)

    def cancel(self, handles):
        # the first pending unit counts as running: it cannot be cancelled
        out = super().cancel(sorted(handles)[1:])
        self.cancelled += out
        return out

    def terminate(self):
        self.terminated = True
        super().terminate()


def _unit(i):
    return "ok", i * i


def test_drive_runs_everything_and_checkpoints():
    got, checkpoints = {}, []
    n = drive(SerialExecutor(), _unit, ((i,) for i in range(7)),
              on_result=lambda i, status, payload: got.update({i: (status, payload)}),
              checkpoint=lambda: checkpoints.append(1), checkpoint_interval=0)
    assert n == 7 and got == {i: ("ok", i * i) for i in range(7)} and checkpoints


def test_first_ctrl_c_cancels_the_queue_and_keeps_running_results():
    ex = ScriptedExecutor(interrupt_at={2})
    got = []
    with pytest.raises(KeyboardInterrupt):
        drive(ex, _unit, ((i,) for i in range(20)), on_result=lambda i, s, p: got.append(i),
              checkpoint=lambda: None)
    # window of 4 (2 workers): unit 0 done, Ctrl-C; the queued units 2, 3 are cancelled,
    # unit 1 (the one the serial executor treats as running) still delivers a result
    assert got[0] == 0 and len(ex.cancelled) >= 1 and not ex.terminated
    assert max(got) < 4  # nothing beyond the first window was ever submitted


def test_second_ctrl_c_stops_the_workers():
    ex = ScriptedExecutor(interrupt_at={1, 2})
    with pytest.raises(KeyboardInterrupt):
        drive(ex, _unit, ((i,) for i in range(20)), on_result=lambda i, s, p: None)
    assert ex.terminated


def test_ctrl_c_on_a_process_pool_run_keeps_finished_tasks(tmp_path):
    """The README's kind of run with long tasks: a Ctrl-C returns within about one task's
    time (the queue is cancelled), and the tasks that finished are stored."""
    out = tmp_path / "r"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")]),
               PQR_TEST_SLEEP="0.1")
    args = [sys.executable, "-m", "pqrshear.cli", "run", "--out", str(out), "--workers", "2",
            "--measure", "helpers:fake_measure", "--set", "sim.n_pairs=400",
            "--set", "run.pairs_per_task=20", "--no-progress"]
    # a Ctrl-C as a terminal sends it: SIGINT at its default in the child even where this
    # process ignores it (a shell starts background jobs that way; the child inherits it)
    proc = subprocess.Popen(args, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    sums = out / "sums"
    t0 = time.monotonic()
    while not (sums.is_dir() and len(os.listdir(sums)) >= 2):
        assert time.monotonic() - t0 < 120, "no task finished"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    t_int = time.monotonic()
    text, err = proc.communicate(timeout=60)
    waited = time.monotonic() - t_int
    assert proc.returncode == 130 and "interrupted" in err, (
        f"rc {proc.returncode} after {time.monotonic() - t0:.1f} s, "
        f"{len(os.listdir(sums))} tasks done; stdout: {text[-300:]!r}; stderr: {err[-300:]!r}")
    assert waited < 15  # a task takes 2 s; 20 tasks were left
    done = sorted(os.listdir(sums))
    man = json.loads((out / "manifest.json").read_text())
    assert 2 <= len(done) < 20 and man["n_done"] == len(done)
    # and the run resumes from there
    rc = subprocess.run(args[:-1] + ["--no-progress"], env=dict(env, PQR_TEST_SLEEP="0"),
                        cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert rc.returncode == 0 and f"{len(done)} already done" in rc.stdout


# --------------------------------------------------------------------------- executors
def test_cluster_classes_come_from_an_allowed_list():
    assert check_cluster_class("dask_jobqueue.SLURMCluster") == "dask_jobqueue.SLURMCluster"
    for bad in ("subprocess.Popen", "os.system", "builtins.eval", "distributed.Client"):
        with pytest.raises(ConfigError, match="not an allowed cluster class"):
            check_cluster_class(bad)
    with pytest.raises(ConfigError):
        DaskExecutor(cluster={"class": "subprocess.Popen", "kwargs": {"args": "true"}})


def test_local_cluster_dashboard_on_loopback():
    distributed = pytest.importorskip("distributed")
    ex = DaskExecutor(cluster={"class": "distributed.LocalCluster",
                               "kwargs": {"n_workers": 1, "threads_per_worker": 1,
                                          "processes": False}})
    with ex:
        sockets = ex._cluster.scheduler.http_server._sockets.values()
        hosts = {sock.getsockname()[0] for sock in sockets}
    assert hosts == {"127.0.0.1"}, hosts
    assert isinstance(distributed.__version__, str)


# --------------------------------------------------------------------------- work directories
def test_workdir_lock_and_unwritable_directory(tmp_path):
    a, b = WorkDir(tmp_path, 1, "test"), WorkDir(tmp_path, 1, "test")
    a.lock()
    try:
        with pytest.raises(RunError, match="another pqrshear run"):
            b.lock()
    finally:
        a.unlock()
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o500)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as a user who can write anywhere")
        with pytest.raises(RunError, match="writable"):
            WorkDir(ro, 1, "test").lock()
    finally:
        os.chmod(ro, 0o700)


def test_workdir_verifies_done_units(tmp_path):
    wd = WorkDir(tmp_path, 1, "test", unit="chunk")
    for k in range(3):
        (tmp_path / f"u{k}").write_text(f"unit {k}")
    for k in range(3):
        wd.record_done(k, [str(tmp_path / f"u{k}")])
    (tmp_path / "u1").write_text("damaged")  # after its checksum was recorded
    removed = []
    good = wd.verify_done({0, 1, 2}, lambda k: [str(tmp_path / f"u{k}")], lambda k: None,
                          removed.append)
    assert good == {0, 2} and removed == [1]
    assert "chunk 1" in wd.notes[0] and "checksum" in wd.notes[0]
    # a unit the manifest does not know is read back by the owner's check
    (tmp_path / "u3").write_text("")
    good = wd.verify_done({3}, lambda k: [str(tmp_path / f"u{k}")],
                          lambda k: "empty" if not (tmp_path / f"u{k}").read_text() else None,
                          removed.append)
    assert good == set() and removed == [1, 3]
