"""The command line: one-line errors with exit 2 and no output file, JSON summaries, the demo."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kinemimic.cli import main
from kinemimic.motion import Motion


def _real_lines(shared: Path) -> list[str]:
    return (shared / "data" / "msrc12" / "P3_2_1_p15.csv").read_text().splitlines()


BAD_VARIANTS = {
    "truncated": lambda lines: (lines[:100] + [" ".join(lines[100].split()[:40])] + lines[101:], 101),
    "extra_column": lambda lines: (lines[:70] + [lines[70] + " 1.0"] + lines[71:], 71),
    "nan": lambda lines: (lines[:80] + [lines[80].replace(lines[80].split()[5], "nan", 1)] + lines[81:], 81),
    "inf": lambda lines: (lines[:90] + [lines[90].replace(lines[90].split()[6], "inf", 1)] + lines[91:], 91),
    "text": lambda lines: (lines[:60] + [lines[60].replace(lines[60].split()[3], "abc", 1)] + lines[61:], 61),
}


@pytest.mark.parametrize("variant", sorted(BAD_VARIANTS))
def test_bad_input_is_one_line_exit_2_and_no_output(shared: Path, tmp_path: Path, capsys, variant: str) -> None:
    lines, bad_line = BAD_VARIANTS[variant](_real_lines(shared))
    src = tmp_path / "bad.csv"
    src.write_text("\r\n".join(lines) + "\r\n")
    out = tmp_path / "out.npz"
    rc = main(["retarget", str(src), "-o", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and f"{src}:{bad_line}" in err[0], err
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.npz")]


@pytest.mark.parametrize("content", [b"", b"\x00\x01\x02binary\xff\xfe junk\n"])
def test_empty_or_binary_file_is_rejected(tmp_path: Path, capsys, content: bytes) -> None:
    src = tmp_path / "junk.csv"
    src.write_bytes(content)
    rc = main(["retarget", str(src), "-o", str(tmp_path / "o.npz")])
    assert rc == 2
    assert str(src) in capsys.readouterr().err
    assert not (tmp_path / "o.npz").exists()


def test_bad_option_names_it(capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main(["retarget", "x.csv", "--mode", "sideways"])
    assert e.value.code == 2
    assert "--mode" in capsys.readouterr().err


def test_retarget_json_summary_and_motion_file(shared: Path, tmp_path: Path, capsys) -> None:
    src = shared / "data" / "msrc12" / "P3_2_1_p15.csv"
    out = tmp_path / "m.npz"
    rc = main(["retarget", str(src), "-o", str(out), "--mode", "mirror", "--json", "--csv", str(tmp_path / "m.csv")])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    for key in (
        "frames",
        "fps",
        "robot",
        "mode",
        "joint_names",
        "fidelity_deg",
        "limit_hits",
        "outliers_rejected",
        "ms_per_frame",
    ):
        assert key in s
    assert s["mode"] == "mirror" and s["robot"] == "mbot" and len(s["joint_names"]) == 23
    assert {"mean", "p95", "per_segment"} <= set(s["fidelity_deg"])
    m = Motion.load(out)
    assert len(m) == s["frames"] and m.mode == "mirror" and m.q.shape == (s["frames"], 23)
    header = (tmp_path / "m.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t_s" and "l_knee_deg" in header


def test_motion_file_errors(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.npz"
    np.savez(bad, t=np.arange(3.0))
    assert main(["simulate", str(bad)]) == 2
    assert "format_version" in capsys.readouterr().err or "missing" in capsys.readouterr().err


@pytest.mark.slow
def test_demo_writes_the_report(tmp_path: Path, capsys) -> None:
    rc = main(["demo", "--out", str(tmp_path / "demo"), "--json"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    for name in ("motion.npz", "joints.png", "balance.png", "poses.png", "summary.json"):
        f = tmp_path / "demo" / name
        assert f.exists() and f.stat().st_size > 1000, name
    assert s["fidelity_deg"]["mean"] < 5.0
    png = (tmp_path / "demo" / "poses.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_simulate_json_and_video(tmp_path: Path, capsys) -> None:
    from kinemimic.pipeline import Pipeline
    from kinemimic.robot import RobotModel
    from kinemimic.sources.choreography import MOVES, choreography

    robot = RobotModel.load("mbot")
    motion = Pipeline(robot).run(choreography([MOVES[1]])).motion
    m = motion.save(tmp_path / "wave.npz")
    video = tmp_path / "wave.mp4"
    assert main(["simulate", str(m), "--json", "--video", str(video)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["fell"] is False and s["fall_time_s"] is None
    assert s["duration_s"] == pytest.approx(motion.duration_s, abs=0.05)
    assert s["com_margin_m"]["min"] > 0 and set(s["stability"]) == {"stable", "limit", "corrected"}
    assert video.stat().st_size > 10_000 and video.read_bytes()[4:8] == b"ftyp"


@pytest.mark.slow
def test_calibrate_levels_the_simulated_robot_and_accepts_entered_offsets(tmp_path: Path, capsys) -> None:
    from kinemimic.calibration import Calibration

    out = tmp_path / "cal.toml"
    assert main(["calibrate", "-o", str(out), "--seed", "3", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["tilt_after_deg"] < s["tilt_before_deg"]
    assert set(Calibration.load(out).offsets_rad) == {"l_ankle_pitch", "l_ankle_roll", "r_ankle_pitch", "r_ankle_roll"}
    assert main(["calibrate", "-o", str(out), "--set", "l_ankle_pitch=1.5", "--set", "r_ankle_roll=-0.5"]) == 0
    cal = Calibration.load(out)
    assert cal.offsets_rad["l_ankle_pitch"] == pytest.approx(np.deg2rad(1.5))
    capsys.readouterr()
    assert main(["calibrate", "-o", str(out), "--set", "l_elbo=2"]) == 2
    assert "l_elbo" in capsys.readouterr().err


def test_output_cut_short_by_its_reader_is_no_error(shared: Path, tmp_path: Path) -> None:
    """``kinemimic retarget --json | head -c 0``: the reader is gone before the summary is written; the command
    still writes its motion file, exits 0 and prints no traceback."""
    import subprocess
    import sys

    out = tmp_path / "m.npz"
    cmd = [sys.executable, "-m", "kinemimic.cli", "retarget", str(shared / "data" / "msrc12" / "P3_2_1_p15.csv")]
    proc = subprocess.Popen([*cmd, "-o", str(out), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader goes away at once
    err = proc.stderr.read().decode()
    rc = proc.wait(timeout=120)
    assert rc == 0, err
    assert "Traceback" not in err, err
    assert Motion.load(out).q.shape[0] > 0
