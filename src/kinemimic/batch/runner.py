"""Run batch jobs on Dask distributed: :func:`run_batch`.

The client (this process) finds the recordings, hashes them, skips the jobs already done with the same key
(:mod:`kinemimic.batch.jobs`), and submits the rest in chunks to a Dask cluster: a ``LocalCluster`` of this
machine's cores (one process per core, one thread each) unless ``scheduler`` names an existing one. Workers
run :func:`kinemimic.batch.task.run_jobs` and write the motions and state files into ``out`` themselves (the
folder must be shared with them). A task lost with its worker is run again by Dask elsewhere; one that has
killed too many workers becomes error rows. The table and report are written at the end, also after an
interruption (with what was done).
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kinemimic.batch.jobs import Job, discover, file_hash, job_key, load_record, sweep_temporaries
from kinemimic.batch.task import ROW_COLUMNS, job_dict, run_jobs
from kinemimic.errors import ConfigError, MissingExtraError

__all__ = ["BatchResult", "Progress", "run_batch", "MAX_TASKS"]

#: Tasks per run at most: jobs are chunked so that a run never has more (a scheduler handles tens of
#: thousands of tasks well; each costs it a few hundred microseconds and about a kilobyte).
MAX_TASKS = 20_000


@dataclass
class BatchResult:
    """What a run did: the table (``rows``, one dict per job, :data:`ROW_COLUMNS`), how many jobs were done
    now, reused from an earlier run, failed; wall time; the files written."""

    rows: list[dict[str, Any]]
    done: int
    reused: int
    failed: int
    wall_s: float
    workers: int
    files: dict[str, str] = field(default_factory=dict)
    interrupted: bool = False


class Progress:
    """Count, rate and time left: a tqdm bar on a terminal, else a plain line every ``every_s`` s and at the
    end."""

    def __init__(self, total: int, stream: Any = None, every_s: float = 5.0) -> None:
        self.total = total
        self.n = 0
        self.failed = 0
        self.stream = stream or sys.stderr
        self.every_s = every_s
        self.t0 = time.monotonic()
        self._last = 0.0
        self._bar = None
        if total and hasattr(self.stream, "isatty") and self.stream.isatty():
            try:
                from tqdm import tqdm

                try:
                    cols = os.get_terminal_size(self.stream.fileno()).columns
                except (OSError, ValueError, AttributeError):
                    cols = 0
                wide = {"dynamic_ncols": True} if cols > 0 else {"ncols": 100}  # a pty of size 0 x 0: still a bar
                self._bar = tqdm(total=total, file=self.stream, unit="job", **wide)
            except ImportError:
                self._bar = None

    def update(self, n: int, failed: int = 0) -> None:
        self.n += n
        self.failed += failed
        if self._bar is not None:
            self._bar.update(n)
            if failed:
                self._bar.set_postfix(failed=self.failed)
            return
        now = time.monotonic()
        if now - self._last >= self.every_s or self.n >= self.total:
            self._last = now
            el = now - self.t0
            rate = self.n / el if el > 0 else 0.0
            eta = (self.total - self.n) / rate if rate > 0 else float("nan")
            self.stream.write(
                f"batch: {self.n}/{self.total} jobs, {self.failed} failed, {rate:.2f} jobs/s, "
                f"{el:.0f} s elapsed, ETA {eta:.0f} s\n"
            )
            self.stream.flush()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _settings_for(options: dict[str, Any], robot: str, mode: str) -> dict[str, Any]:
    import kinemimic

    s = {k: v for k, v in options.items() if k not in ("simulate",)}
    s.update(robot=robot, mode=mode, simulate=bool(options.get("simulate")), version=kinemimic.__version__)
    if options.get("calibration"):
        s["calibration_sha256"] = file_hash(options["calibration"])
    robot_path = Path(robot)
    if robot_path.exists():
        prof = robot_path / "profile.toml" if robot_path.is_dir() else robot_path
        s["profile_sha256"] = file_hash(prof) if prof.is_file() else None
    return s


def _client(scheduler: str | None, workers: int | None) -> tuple[Any, Any]:
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise MissingExtraError("dask.distributed", "batch") from None
    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as e:
            raise ConfigError(f"--scheduler {scheduler}: cannot connect ({e})") from None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=":0",
        silence_logs=40,
    )
    return Client(cluster), cluster


def _chunks(items: list[dict[str, Any]], chunk: int) -> list[list[dict[str, Any]]]:
    return [items[i : i + chunk] for i in range(0, len(items), chunk)]


def run_batch(
    inputs: list[str],
    out: str | Path,
    robots: list[str],
    modes: list[str],
    options: dict[str, Any],
    scheduler: str | None = None,
    workers: int | None = None,
    chunk: int | None = None,
    progress: Callable[[int], Progress] | None = None,
    write_outputs: bool = True,
) -> BatchResult:
    """Every recording under ``inputs`` for each of ``robots`` x ``modes`` (see the module docstring).

    ``options``: the pipeline options of ``retarget`` (window, leg_window, trunk_window, no_balance,
    calibration, mjcf, body) and ``simulate``, ``seed``. ``chunk``: jobs per Dask task (default: 1, or as many
    as keep the run within :data:`MAX_TASKS` tasks). The table and report go to ``out`` when
    ``write_outputs``.
    """
    t0 = time.perf_counter()
    out = Path(out)
    files = discover(inputs)
    if not files:
        raise ConfigError(f"no recordings under {', '.join(inputs)}")
    out.mkdir(parents=True, exist_ok=True)
    sweep_temporaries(out)
    hashes = {str(p): file_hash(p) for p, _ in files}
    jobs: list[tuple[Job, str]] = []
    for robot in robots:
        for mode in modes:
            settings = _settings_for(options, robot, mode)
            for p, rel in files:
                parts = rel.split("/")
                dataset = parts[1] if len(parts) > 2 else parts[0] if len(parts) > 1 else ""
                job = Job(str(p.resolve()), rel, dataset, robot, mode)
                jobs.append((job, job_key(hashes[str(p)], settings)))
    rows: dict[int, dict[str, Any]] = {}
    todo: list[tuple[int, Job, str]] = []
    for i, (job, key) in enumerate(jobs):
        rec = load_record(job, out)
        if (
            rec is not None
            and rec.get("key") == key
            and (rec.get("status") == "error" or job.motion_path(out).is_file())
        ):
            rows[i] = rec
        else:
            todo.append((i, job, key))
    reused = len(rows)
    n_workers = 0
    interrupted = False
    if todo:
        # Longest recordings first: the last tasks to finish are then short ones.
        todo.sort(key=lambda x: -os.path.getsize(x[1].path))
        size = chunk or max(1, math.ceil(len(todo) / MAX_TASKS))
        index_chunks = _chunks([{"i": i, **job_dict(j, k)} for i, j, k in todo], size)
        client, cluster = _client(scheduler, workers)
        prog = progress(len(todo)) if progress else Progress(len(todo))
        try:
            n_workers = len(client.scheduler_info().get("workers", {}))
            futures = {}
            opts = {**options}
            for c in index_chunks:
                payload = [{k: v for k, v in d.items() if k != "i"} for d in c]
                fut = client.submit(run_jobs, payload, str(out), opts, pure=False)
                futures[fut] = c
            from distributed import as_completed

            for fut in as_completed(list(futures)):
                c = futures[fut]
                try:
                    got = fut.result()
                except Exception as e:  # the task itself failed (e.g. it killed too many workers)
                    got = [_lost_row(d, out, e) for d in c]
                for d, row in zip(c, got, strict=True):
                    rows[d["i"]] = row
                prog.update(len(c), sum(r.get("status") != "ok" for r in got))
        except KeyboardInterrupt:
            interrupted = True
        finally:
            prog.close()
            client.close()
            if cluster is not None:
                cluster.close()
        if not interrupted:
            # what a worker lost mid-job left behind; after an interruption, tasks still running on the
            # cluster may be writing theirs (the next run sweeps at its start)
            sweep_temporaries(out)
    ordered = [rows[i] for i in sorted(rows)]
    for r in ordered:
        for c in ROW_COLUMNS:
            r.setdefault(c, None)
    failed = sum(r.get("status") != "ok" for r in ordered)
    res = BatchResult(
        ordered, len(ordered) - reused, reused, failed, time.perf_counter() - t0, n_workers, interrupted=interrupted
    )
    if write_outputs and ordered:
        from kinemimic.batch.report import write_report, write_table

        res.files.update(write_table(ordered, out))
        res.files["report"] = str(write_report(ordered, out, simulate=bool(options.get("simulate"))))
    if interrupted:
        raise KeyboardInterrupt
    return res


def _lost_row(d: dict[str, Any], out: Path, e: BaseException) -> dict[str, Any]:
    from kinemimic.atomic import write_json

    job = Job(d["path"], d["rel"], d["dataset"], d["robot"], d["mode"])
    row = {c: None for c in ROW_COLUMNS}
    row.update(
        dataset=job.dataset,
        file=job.rel,
        robot=job.robot,
        mode=job.mode,
        input=job.path,
        key=d["key"],
        status="error",
        error=f"task failed on the cluster: {type(e).__name__}: {e}",
    )
    write_json(job.record_path(out), {**row, "key": None})  # not a result: done again on the next run
    return row
