"""Reports: PNG plots of joint trajectories, COM margin and stability, and pictures of the skeleton beside the
robot, rendered offscreen with MuJoCo (on a machine without a display, set ``MUJOCO_GL=egl`` before importing
mujoco; the ``kinemimic`` command does)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic.atomic import atomic_path
from kinemimic.errors import MissingExtraError
from kinemimic.motion import Motion
from kinemimic.robot.model import RobotModel
from kinemimic.skeleton import BONES, hip_frame

FloatArray = NDArray[np.float64]



def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_trajectories(motion: Motion, path: Path, marks: list[tuple[float, str]] | None = None) -> Path:
    """Joint angles (deg) over time, one panel per body part."""
    plt = _plt()
    groups = {
        "left leg": "l_hip l_knee l_ankle l_toe".split(),
        "right leg": "r_hip r_knee r_ankle r_toe".split(),
        "arms": ["l_shoulder", "l_elbow", "r_shoulder", "r_elbow"],
        "trunk & neck": ["trunk", "neck"],
    }
    fig, axes = plt.subplots(len(groups), 1, figsize=(11, 9), sharex=True)
    q = np.rad2deg(motion.q)
    for ax, (title, prefixes) in zip(axes, groups.items(), strict=True):
        for i, name in enumerate(motion.joint_names):
            if any(name.startswith(p) for p in prefixes):
                ax.plot(motion.t, q[:, i], lw=1, label=name)
        ax.set_title(title, fontsize=9, loc="left")
        ax.set_ylabel("deg")
        ax.legend(fontsize=6, ncol=4, loc="upper right")
        for t, _label in marks or []:
            ax.axvline(t, color="0.8", lw=0.8)
    for t, label in marks or []:
        axes[0].text(t, axes[0].get_ylim()[1], label, fontsize=7, va="bottom")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    return _save(fig, path)


def plot_balance(
    t: FloatArray,
    model_margin_m: FloatArray,
    stability: NDArray[np.int8],
    support: NDArray[np.int8],
    sim_t: FloatArray | None,
    sim_margin_m: FloatArray | None,
    path: Path,
) -> Path:
    """COM margin (model and physics) and the stability states over time."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(11, 5), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    a1.plot(t, 1000 * model_margin_m, lw=1, label="model margin (balance stage)")
    if sim_t is not None and sim_margin_m is not None:
        a1.plot(
            sim_t,
            1000 * np.where(np.isfinite(sim_margin_m), sim_margin_m, np.nan),
            lw=1,
            label="physics margin (MuJoCo)",
        )
    a1.axhline(0, color="k", lw=0.8)
    a1.set_ylabel("COM margin (mm)")
    a1.legend(fontsize=8)
    a2.step(t, stability, where="post", lw=1, label="stability: 0 stable, 1 limit, 2 corrected")
    a2.step(t, support, where="post", lw=1, label="support: 0 double, 1 left, 2 right")
    a2.set_yticks([0, 1, 2])
    a2.legend(fontsize=7, loc="upper right")
    a2.set_xlabel("time (s)")
    fig.tight_layout()
    return _save(fig, path)


def _save(fig: Any, path: Path) -> Path:
    plt = _plt()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


class RobotRenderer:
    """Offscreen MuJoCo renderer of the robot at given joint angles (standing on the floor)."""

    def __init__(self, robot: RobotModel, width: int = 320, height: int = 400) -> None:
        import mujoco

        self.robot = robot
        self.mujoco = mujoco
        self.data = mujoco.MjData(robot.model)
        self.renderer = mujoco.Renderer(robot.model, height, width)
        self.camera = mujoco.MjvCamera()
        self.camera.lookat[:] = (0.0, 0.0, 0.2)
        self.camera.distance = 0.95
        self.camera.azimuth = 180.0 + 20.0
        self.camera.elevation = -10.0

    def render_q(self, q: FloatArray) -> NDArray[np.uint8]:
        mj = self.mujoco
        d = self.data
        d.qpos[:] = self.robot.qpos(q)
        mj.mj_kinematics(self.robot.model, d)
        a = self.robot.root_joint_qpos
        if a is not None:
            soles = d.site_xpos[[self.robot.sites["l_sole"], self.robot.sites["r_sole"]]]
            d.qpos[a + 2] = -soles[:, 2].min()
        mj.mj_forward(self.robot.model, d)
        return self.render_data(d)

    def render_data(self, d: Any) -> NDArray[np.uint8]:
        self.renderer.update_scene(d, self.camera)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


def skeleton_beside_robot(
    p_cam: FloatArray,
    Q: FloatArray,
    times: FloatArray,
    robot: RobotModel,
    path: Path,
    labels: list[str] | None = None,
) -> Path:
    """For each chosen frame, the operator's skeleton (front view, as the sensor sees it) above the robot."""
    plt = _plt()
    k = len(Q)
    fig, axes = plt.subplots(2, k, figsize=(2.4 * k, 6.2))
    axes = np.atleast_2d(axes).reshape(2, k)
    rr = RobotRenderer(robot)
    try:
        for j in range(k):
            p = p_cam[j]
            R = hip_frame(p[None])[0]
            # front view as the sensor sees it: person's left on the image's right
            xy = np.stack([-(p[:, 0] - p[0, 0]), p[:, 1]], axis=1)
            ax = axes[0, j]
            for a, b in BONES:
                ax.plot(xy[[a, b], 0], xy[[a, b], 1], "-", color="tab:blue", lw=2)
            ax.plot(xy[:, 0], xy[:, 1], "o", ms=3, color="tab:red")
            ax.set_aspect("equal")
            ax.set_xlim(-1.0, 1.0)
            ax.axis("off")
            _ = R
            ax.set_title(f"t = {times[j]:.1f} s" + (f"\n{labels[j]}" if labels else ""), fontsize=8)
            axes[1, j].imshow(rr.render_q(Q[j]))
            axes[1, j].axis("off")
    finally:
        rr.close()
    fig.tight_layout()
    return _save(fig, path)


class VideoWriter:
    """Frames of a physics run into an MP4 (imageio with ffmpeg), at 25 fps."""

    def __init__(self, path: str | os.PathLike[str], robot: RobotModel, every: int = 2) -> None:
        try:
            import imageio.v2 as imageio
        except ImportError as exc:
            raise MissingExtraError("imageio", "video") from exc
        self.path = Path(path)
        self._tmp_ctx = atomic_path(self.path, suffix=self.path.suffix or ".mp4")
        self._tmp = self._tmp_ctx.__enter__()
        try:
            self.writer = imageio.get_writer(str(self._tmp), fps=50 // every, macro_block_size=8)
        except Exception as exc:  # imageio raises its own types when ffmpeg is missing
            self._tmp_ctx.__exit__(type(exc), exc, None)
            raise MissingExtraError("imageio-ffmpeg", "video") from exc
        self.rr = RobotRenderer(robot, 480, 480)
        self.every = every
        self._n = 0
        self._ok = True

    def frame(self, sim: Any, t: float) -> None:
        if self._n % self.every == 0:
            self.rr.camera.lookat[:2] = sim.data.xpos[sim.robot.root_body][:2]
            self.writer.append_data(self.rr.render_data(sim.data))
        self._n += 1

    def close(self) -> None:
        self.writer.close()
        self.rr.close()
        self._tmp_ctx.__exit__(None, None, None)
