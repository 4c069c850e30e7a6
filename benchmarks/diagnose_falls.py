"""Why the robot falls: for each recording (or UTKinect action segment) that falls with balance on, the time of
the fall, which criterion tripped, the support phase and the model's COM margin before it, the physics COM margin,
servo torque saturation and joints at their limits in the last second, and how fast the commanded COM moved.

Run: ``python benchmarks/diagnose_falls.py [--datasets msrc12,utkinect-seg,msr-action3d] [--files a,b] [--jobs 2]
[--robot mbot|op3]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from functools import partial
from multiprocessing import Pool

import numpy as np


def _items(datasets: list[str], files: list[str], limit: int) -> list[tuple[str, str, str]]:
    from kinemimic.shared import recordings, shared_dir

    root = shared_dir()
    assert root is not None
    out = []
    for ds in datasets:
        d = "utkinect" if ds == "utkinect-seg" else ds
        fs = recordings(root, d)
        if files:
            fs = [f for f in fs if any(k in f.name for k in files)]
        if limit:
            fs = fs[:limit]
        for f in fs:
            out.append((ds, str(f), ""))
    return out


def _sequences(ds: str, path: str):  # type: ignore[no-untyped-def]
    from kinemimic.sources import load, split_segments

    seq = load(path)
    if ds != "utkinect-seg":
        return [("", seq)]
    return [(lab, s) for lab, s in split_segments(seq) if len(s) >= 4 and s.tracked.any()]


def diagnose(
    item: tuple[str, str, str], balance_kw: dict | None = None, seed: int = 0, robot_name: str = "mbot"
) -> list[dict]:
    from dataclasses import replace
    from pathlib import Path

    from kinemimic.balance import BalanceSettings, settings_from_dict
    from kinemimic.bench.metrics import fidelity
    from kinemimic.pipeline import Pipeline, PipelineSettings
    from kinemimic.robot import RobotModel
    from kinemimic.sim import simulate_motion

    ds, path, _ = item
    robot = RobotModel.load(robot_name)
    s = replace(PipelineSettings(), balance=settings_from_dict(BalanceSettings(), balance_kw or {}))
    rows = []
    for label, seq in _sequences(ds, path):
        res = Pipeline(robot, s).run(seq)
        m = robot.model
        fr = m.actuator_forcerange[robot.actuator_index]
        sat: list[np.ndarray] = []
        crit: list[tuple] = []

        def cb(sim, t, sat=sat, crit=crit, fr=fr):  # type: ignore[no-untyped-def]
            f = sim.data.actuator_force[robot.actuator_index]
            sat.append(np.abs(f) >= 0.98 * fr[:, 1])
            crit.append((sim.tilt() - sim.intended_tilt, sim.height() / (sim.intended_height or sim.standing_height),
                         sim.body_on_floor()))  # fmt: skip

        rep = simulate_motion(res.motion, robot, seed=seed, frame_callback=cb)
        fid = fidelity(robot, res.positions_used, res.motion.q, "show", mask=res.tracked).summary()
        b = res.balance
        tm = res.motion.t
        row = {
            "dataset": ds,
            "file": Path(path).name,
            "label": label,
            "fell": rep.fell,
            "t_fall": rep.fall_time_s,
            "dur": round(float(tm[-1]), 2),
            "fid": round(fid["mean"], 2),
            "model_margin_p5_mm": round(float(np.percentile(b.margin_m, 5) * 1000), 1),
            "model_margin_min_mm": round(float(b.margin_m.min() * 1000), 1),
        }
        mg = rep.com_margin_m[np.isfinite(rep.com_margin_m)]
        row["phys_margin_p5_mm"] = round(float(np.percentile(mg, 5) * 1000), 1) if len(mg) else None
        if rep.fell:
            tf = rep.fall_time_s
            w = (tm > tf - 1.0) & (tm <= tf)
            if not w.any():
                w = tm <= tf + 1e-9
            names = robot.joint_names
            S = np.array(sat)
            last = S[-50:]
            satj = {names[j]: int(last[:, j].sum()) for j in range(len(names)) if last[:, j].sum() > 0}
            row["sat_last_s"] = satj
            q = res.motion.q[w]
            at = (q <= robot.lower_rad + 0.01) | (q >= robot.upper_rad - 0.01)
            row["at_limit"] = {names[j]: int(at[:, j].sum()) for j in range(len(names)) if at[:, j].sum() > 0}
            row["support_before"] = [int(x) for x in np.bincount(b.support[w], minlength=3)]
            row["model_margin_before_mm"] = round(float(b.margin_m[w].min() * 1000), 1)
            row["stab_before"] = [int(x) for x in np.bincount(b.stability[w], minlength=3)]
            c = b.com[w]
            if len(c) > 3:
                dtm = np.diff(tm[w])
                vel = np.diff(c, axis=0) / dtm[:, None]
                row["com_speed_max"] = round(float(np.linalg.norm(vel[:, :2], axis=1).max()), 3)
                row["com_z_range_mm"] = round(float((c[:, 2].max() - c[:, 2].min()) * 1000), 1)
            row["com_z_min_mm"] = round(float(b.com[w][:, 2].min() * 1000), 1)
            row["crit"] = [round(float(x), 3) for x in crit[-1]]
            row["phys_margin_last_mm"] = [round(float(x * 1000), 1) for x in rep.com_margin_m[-25::5]]
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--datasets", default="msrc12,utkinect-seg,msr-action3d")
    ap.add_argument("--files", default="")
    ap.add_argument("--limit", type=int, default=0)
    ap.add_argument("--robot", default="mbot")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json")
    ap.add_argument("--all", action="store_true", help="print the recordings that stand too")
    args = ap.parse_args(argv)
    items = _items(args.datasets.split(","), [x for x in args.files.split(",") if x], args.limit)
    with Pool(args.jobs) as pool:
        rows = [r for rs in pool.imap(partial(diagnose, robot_name=args.robot), items) for r in rs]
    for r in rows:
        if r["fell"] or args.all:
            print(json.dumps(r))
    for ds in args.datasets.split(","):
        r = [x for x in rows if x["dataset"] == ds]
        print(
            ds, "falls", sum(x["fell"] for x in r), "/", len(r), "fid", round(float(np.mean([x["fid"] for x in r])), 2)
        )
    if args.json:
        from kinemimic.atomic import write_json

        write_json(args.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
