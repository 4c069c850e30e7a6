"""What a batch worker does with a chunk of jobs: :func:`run_jobs`, one table row per job.

Each job is :func:`kinemimic.batch.work.retarget_file` (and, with ``simulate``,
:func:`~kinemimic.batch.work.simulate_file`) as ``retarget`` and ``simulate`` run them; the motion and then
the job's state file are written atomically. A job that raises becomes a row with ``status`` "error" and the
message; it never stops the chunk.
"""

from __future__ import annotations

import os
import socket
import time
from dataclasses import asdict
from functools import lru_cache
from pathlib import Path
from typing import Any

from kinemimic.atomic import write_json
from kinemimic.batch.jobs import Job

__all__ = ["ROW_COLUMNS", "run_jobs", "run_one"]

#: Columns of the table, in order.
ROW_COLUMNS: tuple[str, ...] = (
    "dataset", "file", "format", "robot", "mode", "status", "error",
    "frames", "duration_s", "fps",
    "fidelity_mean_deg", "fidelity_p95_deg", "fidelity_upper_arm_mean_deg", "fidelity_forearm_mean_deg",
    "fidelity_thigh_mean_deg", "fidelity_shank_mean_deg", "fidelity_trunk_mean_deg", "fidelity_head_mean_deg",
    "limit_hits", "outliers_rejected", "ms_per_frame", "frames_stable", "frames_limit", "frames_corrected",
    "fell", "fall_time_s", "com_margin_min_m", "com_margin_p5_m", "max_tilt_deg", "foot_slip_m",
    "self_collision_ticks",
    "retarget_s", "sim_s", "work_s", "cpu_s",
    "motion", "input", "key", "worker",
)  # fmt: skip


@lru_cache(maxsize=8)
def _robot(name: str, mjcf: str | None) -> Any:
    from kinemimic.robot.model import RobotModel

    return RobotModel.load(name, mjcf=mjcf)


def _settings(options: dict[str, Any], mode: str) -> Any:
    from kinemimic.pipeline import settings_from_options

    keys = ("no_balance", "window", "leg_window", "trunk_window", "calibration", "filter")
    return settings_from_options(mode=mode, **{k: options[k] for k in keys if k in options})


def run_one(job: Job, out: Path, options: dict[str, Any], key: str) -> dict[str, Any]:
    """Do one job and write its motion and state file; return its row (:data:`ROW_COLUMNS`)."""
    from kinemimic.batch.work import retarget_file, simulate_file

    t0 = time.perf_counter()
    c0 = time.process_time()
    row: dict[str, Any] = {c: None for c in ROW_COLUMNS}
    motion_path = job.motion_path(out)
    row.update(
        dataset=job.dataset,
        file=job.rel,
        robot=job.robot,
        mode=job.mode,
        input=job.path,
        key=key,
        motion=motion_path.relative_to(out).as_posix(),
        worker=f"{socket.gethostname()}:{os.getpid()}",
    )
    try:
        robot = _robot(job.robot, options.get("mjcf"))
        settings = _settings(options, job.mode)
        motion_path.parent.mkdir(parents=True, exist_ok=True)
        r = retarget_file(job.path, motion_path, robot, settings, body=options.get("body"))
        s = r.summary
        fid = s["fidelity_deg"]
        per = fid.get("per_segment", {})
        m = r.result.motion
        row.update(
            status="ok",
            format=r.format,
            frames=s["frames"],
            duration_s=round(float(m.duration_s), 3),
            fps=s["fps"],
            fidelity_mean_deg=fid["mean"],
            fidelity_p95_deg=fid["p95"],
            limit_hits=s["limit_hits"],
            outliers_rejected=s["outliers_rejected"],
            ms_per_frame=s["ms_per_frame"],
            frames_stable=s["stability"]["stable"],
            frames_limit=s["stability"]["limit"],
            frames_corrected=s["stability"]["corrected"],
            retarget_s=round(r.seconds, 4),
        )
        for g in ("upper_arm", "forearm", "thigh", "shank", "trunk", "head"):
            if g in per:
                row[f"fidelity_{g}_mean_deg"] = per[g]["mean"]
        if options.get("simulate"):
            sim = simulate_file(m, robot, seed=int(options.get("seed", 0)), count_self_collisions=True)
            ss = sim.summary
            row.update(
                fell=bool(ss["fell"]),
                fall_time_s=ss["fall_time_s"],
                com_margin_min_m=ss["com_margin_m"]["min"],
                com_margin_p5_m=ss["com_margin_m"]["p5"],
                max_tilt_deg=round(ss["max_tilt_deg"], 3),
                foot_slip_m=ss["foot_slip_m"],
                self_collision_ticks=sim.self_collision_ticks,
                sim_s=round(sim.seconds, 4),
            )
    except Exception as e:  # a bad file is a row, never the end of the run
        from kinemimic.errors import KinemimicError

        row["status"] = "error"
        row["error"] = str(e) if isinstance(e, KinemimicError) else f"{type(e).__name__}: {e}"
        motion_path.unlink(missing_ok=True)
        # not the file's own fault (bad input is a KinemimicError): recorded, but done again on the next run
        transient = not isinstance(e, KinemimicError)
    else:
        transient = False
    row["work_s"] = round(time.perf_counter() - t0, 4)
    row["cpu_s"] = round(time.process_time() - c0, 4)
    write_json(job.record_path(out), {**row, "key": None} if transient else row)
    return row


def run_jobs(jobs: list[dict[str, Any]], out: str, options: dict[str, Any]) -> list[dict[str, Any]]:
    """Run a chunk: ``jobs`` as dicts (:class:`Job` fields and ``key``); the rows in the same order."""
    rows = []
    for j in jobs:
        j = dict(j)
        key = j.pop("key")
        rows.append(run_one(Job(**j), Path(out), options, key))
    return rows


def job_dict(job: Job, key: str) -> dict[str, Any]:
    return {**asdict(job), "key": key}
