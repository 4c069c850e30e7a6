"""``kinemimic batch`` on a real Dask cluster: a scheduler and two workers as separate processes on 127.0.0.1.

The batch's results equal ``retarget`` run file by file; a corrupt file is one error row among done ones; a
worker killed mid-run loses nothing; an interrupted run, resumed, does only what was left.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import kinemimic

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

pytestmark = pytest.mark.slow

SRC = str(Path(kinemimic.__file__).resolve().parents[1])


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.setdefault("MUJOCO_GL", "egl")
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _dask(*args: str) -> list[str]:
    exe = shutil.which("dask")
    return [exe, *args] if exe else [sys.executable, "-m", "dask", *args]


class Cluster:
    """A ``dask scheduler`` and ``dask worker`` processes (no nanny: killing one kills that worker)."""

    def __init__(self, n_workers: int) -> None:
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.procs: list[subprocess.Popen] = []
        self.scheduler = self._spawn(
            _dask("scheduler", "--host", "127.0.0.1", "--port", str(self.port), "--no-dashboard")
        )
        self.workers = [self.add_worker(i) for i in range(n_workers)]

    def _spawn(self, cmd: list[str]) -> subprocess.Popen:
        p = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.procs.append(p)
        return p

    def add_worker(self, i: int) -> subprocess.Popen:
        return self._spawn(
            _dask(
                "worker",
                self.address,
                "--nthreads",
                "1",
                "--no-nanny",
                "--host",
                "127.0.0.1",
                "--no-dashboard",
                "--name",
                f"w{i}-{time.monotonic_ns()}",
                "--death-timeout",
                "60",
            )  # fmt: skip
        )

    def wait_for_workers(self, n: int, timeout: float = 120.0) -> None:
        from distributed import Client

        with Client(self.address, timeout="60s") as c:
            c.wait_for_workers(n, timeout=timeout)

    def idle(self, timeout: float = 60.0) -> None:
        """Wait until no worker executes a task (tasks of a client that left still run to their end)."""
        from distributed import Client

        with Client(self.address, timeout="60s") as c:
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                busy = c.run(lambda dask_worker: dask_worker.state.executing_count)
                if not any(busy.values()):
                    return
                time.sleep(0.2)
        raise TimeoutError("workers still busy")

    def close(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=15)


@pytest.fixture(scope="module")
def cluster():  # type: ignore[no-untyped-def]
    c = Cluster(2)
    try:
        c.wait_for_workers(2)
        yield c
    finally:
        c.close()


def _ucla_files(shared: Path, n: int) -> list[Path]:
    d = shared / "data" / "nw-ucla"
    if not d.is_dir():
        pytest.skip("no N-UCLA samples in the shared folder")
    files = sorted(d.glob("*.json"), key=lambda f: (f.stat().st_size, f.name))
    return files[:n]


def _batch(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "kinemimic.cli", "batch", *args],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _interruptible() -> None:
    """In the child, before it starts: SIGINT does what Ctrl-C does (a shell starts background jobs with
    SIGINT ignored, and a child would inherit that and never see the interrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_batch(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "kinemimic.cli", "batch", *args],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_interruptible,
    )


def _records(out: Path) -> dict[str, tuple[int, bytes]]:
    return {
        str(p.relative_to(out)): (p.stat().st_mtime_ns, p.read_bytes())
        for p in (out / ".state").rglob("*.json")
        if not p.name.startswith(".")
    }


def _wait_records(out: Path, n: int, proc: subprocess.Popen, timeout: float = 180.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if len(_records(out)) >= n:
            return
        if proc.poll() is not None:
            pytest.fail(f"batch ended before {n} jobs were done: {proc.stderr.read() if proc.stderr else ''}")
        time.sleep(0.05)
    proc.kill()
    pytest.fail("no job finished in time")


def _no_temporaries(out: Path) -> None:
    left = [p for p in out.rglob(".*") if p.is_file()]
    assert not left, f"temporary files left: {left}"


def _table(out: Path):  # type: ignore[no-untyped-def]
    import pandas as pd

    return pd.read_parquet(out / "results.parquet")


def test_cluster_equals_retarget_and_a_bad_file_is_a_row(cluster, shared: Path, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from kinemimic.cli import main
    from kinemimic.motion import Motion

    ds = tmp_path / "ds"
    (ds / "sub").mkdir(parents=True)
    good = [shutil.copy(f, ds / f.name) for f in _ucla_files(shared, 1)]
    ntu = shared / "data" / "ntu-rgbd" / "S001C001P001R001A011.skeleton"
    good.append(shutil.copy(ntu, ds / "sub" / ntu.name))
    lines = ntu.read_text().splitlines()
    (ds / "sub" / "broken.skeleton").write_text("\n".join(lines[:100]) + "\n")  # cut inside a frame
    out = tmp_path / "out"
    r = _batch(str(ds), "--out", str(out), "--scheduler", cluster.address, "--json")
    assert r.returncode == 1, r.stderr  # one file failed
    summary = json.loads(r.stdout)
    assert summary["jobs"] == 3 and summary["failed"] == 1 and summary["done"] == 3
    df = _table(out)
    assert len(df) == 3 and df["file"].is_unique
    bad = df[df["file"] == "ds/sub/broken.skeleton"].iloc[0]
    assert set(df["dataset"]) == {"ds", "sub"}
    assert bad["status"] == "error" and "broken.skeleton:100:" in bad["error"]
    assert (out / "results.csv").is_file() and (out / "report" / "index.html").is_file()
    for f in map(Path, good):
        rel = f.relative_to(tmp_path).as_posix()
        row = df[df["file"] == rel].iloc[0]
        assert row["status"] == "ok"
        ref = tmp_path / f"ref-{f.stem}.npz"
        capsys.readouterr()
        assert main(["retarget", str(f), "-o", str(ref), "--json"]) == 0
        js = json.loads(capsys.readouterr().out)
        assert row["frames"] == js["frames"] and row["limit_hits"] == js["limit_hits"]
        assert row["fidelity_mean_deg"] == js["fidelity_deg"]["mean"]
        assert row["fidelity_p95_deg"] == js["fidelity_deg"]["p95"]
        mine, theirs = Motion.load(out / row["motion"]), Motion.load(ref)
        np.testing.assert_array_equal(mine.q, theirs.q)
        np.testing.assert_array_equal(mine.t, theirs.t)
    _no_temporaries(out / "motions")
    # A changed recording is done again, nothing else (the failed one stays failed: same input, same settings).
    changed = Path(good[0])
    changed.write_text(changed.read_text() + "\n")
    r = _batch(str(ds), "--out", str(out), "--scheduler", cluster.address, "--json")
    s = json.loads(r.stdout)
    assert r.returncode == 1 and s["done"] == 1 and s["reused"] == 2 and s["failed"] == 1


def test_discovery_keys_and_progress(shared: Path, tmp_path: Path) -> None:
    import io

    from kinemimic.batch.jobs import discover, job_key
    from kinemimic.batch.runner import Progress

    ut = shared / "data" / "utkinect"
    found = discover([str(ut), str(shared / "data" / "msrc12" / "*.csv")])
    names = {Path(p).name for p, _ in found}
    assert "actionLabel.txt" not in names and not any(n.endswith(".tagstream") for n in names)
    assert (
        len([n for n in names if n.startswith("joints_")]) == 20 and len([n for n in names if n.endswith(".csv")]) == 24
    )
    rels = [rel for _, rel in found]
    assert all(r.startswith(("utkinect/", "msrc12/")) for r in rels) and len(set(rels)) == len(rels)
    base = {"robot": "mbot", "mode": "show", "simulate": False}
    assert job_key("a", base) == job_key("a", dict(base))
    assert job_key("b", base) != job_key("a", base)
    assert job_key("a", {**base, "simulate": True}) != job_key("a", base)
    buf = io.StringIO()
    prog = Progress(4, stream=buf, every_s=0.0)
    prog.update(1)
    prog.update(3, failed=1)
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("batch: 1/4 jobs") and "jobs/s" in lines[0] and "ETA" in lines[0]
    assert lines[-1].startswith("batch: 4/4 jobs, 1 failed")

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    bar = Progress(4, stream=tty)
    bar.update(4)
    bar.close()
    assert "4/4" in tty.getvalue() and "job/s" in tty.getvalue() and "\r" in tty.getvalue()  # a bar, redrawn


def test_interrupted_run_resumes_without_redoing(cluster, shared: Path, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    files = _ucla_files(shared, 7)
    out = tmp_path / "out"
    args = [*map(str, files), "--out", str(out), "--scheduler", cluster.address, "--simulate", "--chunk", "1"]
    proc = _start_batch(*args)
    _wait_records(out, 1, proc)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    assert proc.returncode == 130
    cluster.idle()  # tasks already running when the client left finish on their own
    first = _records(out)
    assert 1 <= len(first) < len(files), "the run was not interrupted in the middle"
    r = _batch(*args, "--json")
    assert r.returncode == 0, r.stderr + r.stdout
    s = json.loads(r.stdout)
    assert s["jobs"] == len(files) and s["reused"] == len(first) and s["done"] == len(files) - len(first)
    second = _records(out)
    assert len(second) == len(files)
    for k, v in first.items():
        assert second[k] == v, f"{k} was done again"
    df = _table(out)
    assert len(df) == len(files) and df["file"].is_unique and (df["status"] == "ok").all()
    assert df["fell"].notna().all() and df["sim_s"].notna().all()
    _no_temporaries(out)


def test_worker_killed_mid_run_loses_nothing(cluster, shared: Path, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    files = _ucla_files(shared, 5)
    out = tmp_path / "out"
    proc = _start_batch(
        *map(str, files), "--out", str(out), "--scheduler", cluster.address, "--simulate", "--chunk", "1", "--json"
    )
    try:
        _wait_records(out, 1, proc)
        victim = cluster.workers[0]
        assert len(_records(out)) < len(files) and proc.poll() is None
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=30)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
        cluster.workers[0] = cluster.add_worker(99)
    assert proc.returncode == 0, stderr
    s = json.loads(stdout)
    assert s["jobs"] == len(files) and s["failed"] == 0
    df = _table(out)
    assert len(df) == len(files) and df["file"].is_unique and (df["status"] == "ok").all()
    for m in df["motion"]:
        assert (out / m).is_file()
    assert len(_records(out)) == len(files)
    _no_temporaries(out)


def test_the_smoother_is_a_batch_option_and_part_of_the_key(cluster, shared: Path, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """``batch --filter zero_phase`` writes what ``retarget --filter zero_phase`` writes; the same batch with
    another smoother is not taken for done."""
    from kinemimic.cli import main
    from kinemimic.motion import Motion

    ds = tmp_path / "ds"
    ds.mkdir()
    f = Path(shutil.copy(_ucla_files(shared, 1)[0], ds))
    out = tmp_path / "out"
    r = _batch(str(ds), "--out", str(out), "--scheduler", cluster.address, "--json", "--filter", "zero_phase")
    assert r.returncode == 0, r.stderr
    row = _table(out).iloc[0]
    ref = tmp_path / "ref.npz"
    assert main(["retarget", str(f), "-o", str(ref), "--filter", "zero_phase"]) == 0
    zero = Motion.load(out / row["motion"])
    np.testing.assert_array_equal(zero.q, Motion.load(ref).q)
    r = _batch(str(ds), "--out", str(out), "--scheduler", cluster.address, "--json")  # the default, paper
    s = json.loads(r.stdout)
    assert r.returncode == 0 and s["done"] == 1 and s["reused"] == 0
    paper = Motion.load(out / _table(out).iloc[0]["motion"])
    assert np.abs(paper.q - zero.q).max() > 1e-3  # another smoother, another motion
