"""``kinemimic bench``: the quick run gives every key with finite, positive numbers (no timing assertions:
timings belong in the benchmark's output, not in a unit test); the floors are what they claim to be."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from kinemimic.bench import LIMB_GROUPS, StructuralFloor, numpy_floor_args, numpy_floor_frame
from kinemimic.bench.metrics import fidelity, joint_groups
from kinemimic.cli import main
from kinemimic.retarget import Retargeter
from kinemimic.robot import RobotModel

TIMING_KEYS = (
    "pipeline_ms_p50",
    "pipeline_ms_p99",
    "baseline_ms_p50",
    "baseline_ms_p99",
    "floor_ms_p50",
    "speedup",
    "batch_frames_per_s",
    "batch_speedup",
)


def _positive(x: object) -> bool:
    return isinstance(x, int | float) and math.isfinite(x) and x > 0


@pytest.mark.slow
def test_quick_bench_json_has_every_key_finite_and_positive(shared: Path, capsys) -> None:
    pytest.importorskip("mink")
    pytest.importorskip("daqp")
    rc = main(["bench", "--quick", "--json"])
    out = capsys.readouterr().out
    assert rc == 0
    result = json.loads(out)
    assert result["frames"] > 0
    assert "mbot" in result["robots"]
    assert "op3" in result["robots"], result["skipped"]  # the shared models folder has the OP3 MJCF
    for name, r in result["robots"].items():
        for key in TIMING_KEYS:
            assert _positive(r[key]), (name, key, r[key])
        fd = r["fidelity_deg"]
        for who in ("kinemimic", "baseline", "floor"):
            assert _positive(fd[who]["mean"]), (name, who)
            for g in LIMB_GROUPS:
                v = fd[who]["per_segment"][g]
                assert math.isfinite(v) and v >= 0, (name, who, g)
        for g in r["goals"].values():
            assert isinstance(g["met"], bool)
        # the baseline as servos bound to the profile's joint speeds follow it: never faster than they can move,
        # where the baseline's own frames are (its velocity limit bounds each iteration, not each frame)
        robot = RobotModel.load(name)
        d = r["delivered"]
        v_arms = float(np.rad2deg(robot.max_velocity_rad_s[joint_groups(robot)["arms"]].max()))
        assert d["baseline_servo"]["smoothness"]["arms"]["max_speed_deg_s"] <= v_arms + 0.5
        assert d["baseline"]["smoothness"]["arms"]["max_speed_deg_s"] > v_arms
        for key in ("fidelity_vs_baseline", "fidelity_vs_baseline_servo", "acc_arms_vs_baseline", "lag_arms_ms"):
            g = d["goals"][key]
            assert isinstance(g["met"], bool) and math.isfinite(g["value"]), (name, key, g)
    # the live loop ran on the real clock: at 50 Hz for 2 s (then its ramp to the safe pose)
    loop = result["loop"]
    assert loop["ticks"] >= 90 and 0 <= loop["missed_ticks"] < loop["ticks"]
    assert loop["jitter_ms_p99"] >= loop["jitter_ms_p50"] >= 0 and _positive(loop["compute_ms_p50"])


def test_bench_text_output_and_bad_options(shared: Path, capsys) -> None:
    pytest.importorskip("mink")
    assert main(["bench", "--quick", "--files", "0"]) == 2
    assert "--files 0" in capsys.readouterr().err
    assert main(["bench", "--robot", "no-such-robot", "--quick"]) == 2
    assert "no-such-robot" in capsys.readouterr().err
    assert main(["bench", "--quick", "--loop-seconds", "-1"]) == 2
    assert "--loop-seconds -1" in capsys.readouterr().err


def test_numpy_floor_frame_is_the_segment_directions(shared: Path) -> None:
    """The lean frame computes what the metric computes: segment directions in the hip frame (then one
    arctan2 per joint over their components)."""
    from kinemimic.bench.metrics import human_segments
    from kinemimic.sources import load

    p = np.asarray(load(shared / "data" / "msrc12" / "P1_2_3_p08.csv").only_tracked().positions)[::100]
    a, b, comp = numpy_floor_args(23)
    h = human_segments(p)
    names = (
        "l_upper_arm",
        "l_forearm",
        "r_upper_arm",
        "r_forearm",
        "l_thigh",
        "l_shank",
        "r_thigh",
        "r_shank",
    )
    for t in range(len(p)):
        seg = np.stack([h[n][t] for n in names])
        want = np.arctan2(seg[comp[:, 0, 0], comp[:, 0, 1]], seg[comp[:, 1, 0], comp[:, 1, 1]])
        assert np.allclose(numpy_floor_frame(p[t], a, b, comp), want, atol=1e-9)


def test_structural_floor_is_never_above_the_poses_it_starts_from(shared: Path) -> None:
    """Per limb and frame the floor's error is at most kinemimic's (it refines from it), and its forward
    kinematics is the metric's own."""
    from kinemimic.sources import load

    robot = RobotModel.load("mbot")
    p = np.asarray(load(shared / "data" / "msrc12" / "P3_1_9_p10.csv").only_tracked().positions)[::60]
    q = robot.clip(Retargeter(robot).solve(p).q)
    floor = StructuralFloor(robot, grid_size=2000)
    got = floor.errors_deg(p, starts=[q])
    ref = fidelity(robot, p, q).errors_deg
    for c in floor.chains:
        a, b = c.segments
        assert np.all(got[a] + got[b] <= ref[a] + ref[b] + 1e-4), c.segments
        # the floor's kinematics agrees with the metric's at kinemimic's pose
        from kinemimic.bench.metrics import human_segments

        h = human_segments(p)
        pair = floor.pair_errors(c, q[:, c.joints], floor.targets(c, h, floor.trunk_rotations(h["trunk"])))
        assert np.allclose(pair[:, 0], ref[a], atol=1e-4) and np.allclose(pair[:, 1], ref[b], atol=1e-4)


def test_floor_with_a_free_trunk_is_the_looser_bound(shared: Path) -> None:
    """Letting each arm turn the trunk its own way can only lower the arms' floor; the legs do not change."""
    from kinemimic.sources import load

    robot = RobotModel.load("mbot")
    p = np.asarray(load(shared / "data" / "msrc12" / "P3_1_9_p10.csv").only_tracked().positions)[::90]
    q = robot.clip(Retargeter(robot).solve(p).q)
    held = StructuralFloor(robot, grid_size=2000).errors_deg(p, starts=[q])
    free = StructuralFloor(robot, grid_size=2000, free_trunk=True).errors_deg(p, starts=[q])
    for s in ("l", "r"):
        arm_h = held[f"{s}_upper_arm"] + held[f"{s}_forearm"]
        arm_f = free[f"{s}_upper_arm"] + free[f"{s}_forearm"]
        assert np.all(arm_f <= arm_h + 1e-4)
        assert arm_f.mean() < arm_h.mean()
        assert np.allclose(held[f"{s}_thigh"] + held[f"{s}_shank"], free[f"{s}_thigh"] + free[f"{s}_shank"], atol=1e-3)
