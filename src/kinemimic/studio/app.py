"""The motion studio: a viser web app to see, record, edit, check and play a robot's motions.

:class:`Studio` builds the page on a :class:`viser.ViserServer` (the GUI is shared by every open tab; the
state lives in this process and in the library folder, so a closed tab loses nothing). The edits, the
library, the journal and the checks are :mod:`kinemimic.editing`'s; this module only wires them to widgets.
Every file the page reads or writes is inside the library folder.
"""

from __future__ import annotations

import contextlib
import io
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic.errors import KinemimicError
from kinemimic.motion import Motion
from kinemimic.robot import RobotModel
from kinemimic.studio import backend
from kinemimic.studio.live import (
    CHOREOGRAPHY,
    LiveSession,
    LiveState,
    PlaySession,
    PlayState,
    frame_with_landmarks,
)
from kinemimic.studio.scene import RobotView

FloatArray = NDArray[np.float64]

NO_CLIP = "(no clip)"
#: Colours of the curves (uPlot strokes).
CURVE_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b")
MARK_SYMBOL = {"fall": "✖ fall", "low_margin": "▲ low COM margin", "self_collision": "⚡ self-collision",
               "position_limit": "| limit", "velocity_limit": "» velocity limit"}  # fmt: skip


def thumbnail_png(robot: RobotModel, q: FloatArray, width: int = 160, height: int = 200) -> bytes | None:
    """A PNG of the robot at ``q`` (MuJoCo offscreen), or None where offscreen rendering is unavailable."""
    try:
        from PIL import Image

        from kinemimic.sim.report import RobotRenderer

        rr = RobotRenderer(robot, width, height)
        try:
            img = rr.render_q(np.asarray(q, np.float64))
        finally:
            rr.close()
        buf = io.BytesIO()
        Image.fromarray(img).save(buf, format="PNG")
        return buf.getvalue()
    except Exception:
        return None


class Studio:
    """The studio for ``robot`` on ``library_dir``, listening on ``host``:``port`` (0: a free port).

    ``source``: the live source preset in the page; ``sink``: the sink preset for playing. :attr:`url` is the
    page's address; :meth:`close` stops everything (a live run or a play ramps to the safe pose first)."""

    def __init__(
        self,
        robot: RobotModel,
        library_dir: str | Path,
        *,
        source: str | None = None,
        sink: str | None = None,
        host: str = "127.0.0.1",
        port: int = 8080,
    ) -> None:
        import viser

        self.robot = robot
        self.library = backend.open_library(library_dir)
        with contextlib.redirect_stdout(io.StringIO()):  # viser's own banner: the command prints the URL
            self.server = viser.ViserServer(host=host, port=port, label="kinemimic studio", verbose=False)
        self.host = host
        self.port = int(self.server.get_port())
        self.url = f"http://{host}:{self.port}"
        self._lock = threading.RLock()
        self.clip: str | None = None
        self.editor: Any = None
        self.t = 0.0
        self.playing = False
        self.marks: list[dict[str, Any]] = []
        self.live: LiveSession | None = None
        self.player: PlaySession | None = None
        self._closing = False
        self._suppress_scrub = False
        self._kf_suppress = False
        self._slider_q: FloatArray | None = None
        self._last_goto = 0.0

        scene = self.server.scene
        scene.set_up_direction("+z")
        scene.add_grid("/floor", width=2.0, height=2.0, cell_size=0.1, section_size=0.5, position=(0.0, 0.0, 0.0))
        self.view = RobotView(scene, robot)
        self.server.initial_camera.position = (0.95, -0.45, 0.42)
        self.server.initial_camera.look_at = (0.0, 0.2, 0.19)
        self._build_gui(source or f"{CHOREOGRAPHY}", sink or "sim")
        self.view.show(robot.standing_q, server=self.server)
        self._refresh_library()
        self._player_thread = threading.Thread(target=self._play_loop, name="studio-timeline", daemon=True)
        self._player_thread.start()

    # ------------------------------------------------------------------------------------------------- page

    def _build_gui(self, source: str, sink: str) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="medium", dark_mode=False, show_logo=False, show_share_button=False)
        gui.main_panel.dock_right()
        self.status = gui.add_markdown(f"**kinemimic studio** · robot **{self.robot.name}**")
        self.message = gui.add_markdown("")
        from kinemimic.robot import available_robots

        robots = tuple(dict.fromkeys((self.robot.name, *available_robots())))
        self.robot_dropdown = gui.add_dropdown("Robot", robots, initial_value=self.robot.name)
        self.show_robot = gui.add_checkbox("Show robot", initial_value=True)
        self.show_robot.on_update(lambda _: self.view.set_robot_visible(bool(self.show_robot.value)))

        with gui.add_folder("Live: imitate and record"):
            self.source_text = gui.add_text("Source", initial_value=source)
            self.btn_live = gui.add_button("Start live")
            self.btn_live_stop = gui.add_button("Stop live", disabled=True)
            self.imitate = gui.add_checkbox("Imitate", initial_value=True)
            self.mode = gui.add_dropdown("Mode", ("show", "mirror"), initial_value="show")
            self.btn_next_op = gui.add_button("Next operator")
            self.btn_record = gui.add_button("Record", color="red", disabled=True)
            self.btn_record_stop = gui.add_button("Stop recording", disabled=True)
            self.live_state = gui.add_markdown("live: off")
            self.video = gui.add_image(np.full((12, 16, 3), 255, np.uint8), label="camera", format="jpeg",
                                       visible=False)  # fmt: skip
            self._video_shown = 0
            self._video_t = 0.0

        with gui.add_folder("Library"):
            self.clip_dropdown = gui.add_dropdown("Clip", (NO_CLIP,), initial_value=NO_CLIP)
            self.clip_info = gui.add_markdown("")
            self.thumb = gui.add_image(np.full((20, 16, 3), 255, np.uint8), label="thumbnail", format="png")
            self.upload = gui.add_upload_button("Import file", hint="a recording (MSRC-12, UTKinect, MSR Action3D, "
                                                "BVH), a video or a motion file (.npz)")  # fmt: skip
            self.btn_delete = gui.add_button("Delete clip")
            self.library_problems = gui.add_markdown("")

        with gui.add_folder("Timeline"):
            self.btn_play = gui.add_button("Play")
            self.btn_pause = gui.add_button("Pause")
            self.loop = gui.add_checkbox("Loop", initial_value=True)
            self.time = gui.add_slider("Time (s)", min=0.0, max=1.0, step=0.02, initial_value=0.0)
            self.duration = gui.add_markdown("")
            self.curves_group = gui.add_dropdown("Curves of", tuple(backend.chain_names(self.robot)),
                                                 initial_value="left_arm")  # fmt: skip
            self.plot = gui.add_uplot(
                data=(np.zeros(2), np.zeros(2)),
                series=({"label": "t"}, {"label": "-", "stroke": CURVE_COLOURS[0]}),
                scales={"x": {"time": False}},
                aspect=2.0,
            )

        with gui.add_folder("Edit"):
            self.range_start = gui.add_number("Range start (s)", initial_value=0.0, min=0.0, step=0.01)
            self.range_end = gui.add_number("Range end (s)", initial_value=0.0, min=0.0, step=0.01)
            self.btn_trim = gui.add_button("Trim to range")
            self.btn_delete_range = gui.add_button("Delete range")
            self.btn_split = gui.add_button("Split at playhead")
            self.speed = gui.add_number("Speed factor", initial_value=1.0, min=0.05, max=10.0, step=0.05)
            self.btn_speed = gui.add_button("Change speed")
            self.btn_mirror = gui.add_button("Mirror")
            self.join_clip = gui.add_dropdown("Join with", (NO_CLIP,), initial_value=NO_CLIP)
            self.blend = gui.add_number("Blend (s)", initial_value=0.5, min=0.0, step=0.05)
            self.btn_join = gui.add_button("Join")
            self.btn_undo = gui.add_button("Undo")
            self.btn_redo = gui.add_button("Redo")
            self.edit_notes = gui.add_markdown("")

        with gui.add_folder("Joint groups and keyframe") as self.kf_folder:
            self.kf_window = gui.add_number("Keyframe window (s)", initial_value=0.5, min=0.05, step=0.05)
            self.drag_targets = gui.add_checkbox(
                "Drag hand and foot targets", initial_value=False, hint="its arm or leg follows a dragged gizmo"
            )
            self.targets: dict[str, Any] = {}
            self.btn_keyframe = gui.add_button("Set keyframe at playhead")
        self.joints_folder: Any = None
        self._build_joint_widgets()

        with gui.add_folder("Check"):
            self.btn_check = gui.add_button("Check")
            self.btn_stand = gui.add_button("Make it stand")
            self.check_text = gui.add_markdown("")
            self.mark_folder = gui.add_folder("Marks")
            self.mark_buttons: list[Any] = []

        with gui.add_folder("Play on robot"):
            self.sink_text = gui.add_text("Sink", initial_value=sink)
            self.program_dropdown = gui.add_dropdown("Program", (NO_CLIP,), initial_value=NO_CLIP)
            self.program_name = gui.add_text("Program name", initial_value="program")
            self.program_text = gui.add_text("Program steps", initial_value="clip NAME\npause 1\n", multiline=True,
                                             hint="one step a line: clip NAME [speed=X] [mirror]; pause S")  # fmt: skip
            self.btn_save_program = gui.add_button("Save program")
            self.btn_play_robot = gui.add_button("Play clip on robot")
            self.btn_play_program = gui.add_button("Play program on robot")
            self.btn_stop_robot = gui.add_button("STOP", color="red")
            self.play_state = gui.add_markdown("")

        self._wire()

    def _build_joint_widgets(self) -> None:
        """The robot's joint-group boxes and per-joint sliders (grouped by chain), in the keyframe folder."""
        gui = self.server.gui
        if self.joints_folder is not None:
            self.joints_folder.remove()
        self.group_boxes: dict[str, Any] = {}
        self.joint_sliders: dict[str, Any] = {}
        lo, hi = np.rad2deg(self.robot.lower_rad), np.rad2deg(self.robot.upper_rad)
        index = {n: i for i, n in enumerate(self.robot.joint_names)}
        with self.kf_folder, gui.add_folder("Joints", order=0) as self.joints_folder:
            for g in backend.chain_names(self.robot):
                self.group_boxes[g] = gui.add_checkbox(f"edit {g}", initial_value=True)
            for g, names in backend.chains(self.robot).items():
                if not names:
                    continue
                with gui.add_folder(g, expand_by_default=False):
                    for n in names:
                        i = index[n]
                        self.joint_sliders[n] = gui.add_slider(
                            n, min=float(np.floor(lo[i])), max=float(np.ceil(hi[i])), step=0.5,
                            initial_value=float(np.clip(np.rad2deg(self.robot.standing_q[i]), lo[i], hi[i])),
                        )  # fmt: skip
        for sl in self.joint_sliders.values():
            sl.on_update(self._guarded(lambda _: self._on_joint_slider()))
        self.curves_group.options = tuple(backend.chain_names(self.robot)) or ("all",)

    def switch_robot(self, name: str) -> None:
        """Work on another robot: live and play stop, the 3D view and the joint widgets are rebuilt, and the
        library's first clip for that robot opens."""
        if name == self.robot.name:
            return
        robot = RobotModel.load(name)
        self.stop_robot()
        if self.player is not None:
            self.player.stop(wait_s=5.0)
        self.playing = False
        self.robot = robot
        self.view.remove()
        self.view = RobotView(self.server.scene, robot)
        self._build_joint_widgets()
        self.clip, self.editor, self.marks = None, None, []
        self._show_marks()
        self.status.content = f"**kinemimic studio** · robot **{robot.name}**"
        self.view.show(robot.standing_q, server=self.server)
        mine = [c.name for c in self.library.scan().clips if c.robot == robot.name]
        self._refresh_library(select=mine[0] if mine else None)
        self.say(f"robot **{robot.name}**" + ("" if mine else ": no clip for it in the library yet"))

    def _wire(self) -> None:
        on = self._guarded
        self.btn_live.on_click(on(lambda _: self.start_live()))
        self.btn_live_stop.on_click(on(lambda _: self.stop_live()))
        self.imitate.on_update(on(lambda _: self._live_cmd("start" if self.imitate.value else "stop")))
        self.mode.on_update(on(lambda _: self._live_cmd(f"{self.mode.value}_mode")))
        self.btn_next_op.on_click(on(lambda _: self._live_cmd("switch_operator")))
        self.btn_record.on_click(on(lambda _: self.record()))
        self.btn_record_stop.on_click(on(lambda _: self.stop_recording()))
        self.clip_dropdown.on_update(on(lambda _: self._select_from_dropdown()))
        self.upload.on_upload(on(lambda _: self._on_upload()))
        self.btn_delete.on_click(on(lambda _: self.delete_clip()))
        self.btn_play.on_click(on(lambda _: self.play()))
        self.btn_pause.on_click(on(lambda _: self.pause()))
        self.time.on_update(on(lambda _: self._on_scrub()))
        self.curves_group.on_update(on(lambda _: self._update_curves()))
        self.btn_trim.on_click(on(lambda _: self.edit("trim", start=self.range_start.value, end=self.range_end.value)))
        self.btn_delete_range.on_click(
            on(lambda _: self.edit("delete_range", start=self.range_start.value, end=self.range_end.value))
        )
        self.btn_split.on_click(on(lambda _: self.split()))
        self.btn_speed.on_click(on(lambda _: self.edit("speed", factor=self.speed.value)))
        self.btn_mirror.on_click(on(lambda _: self.edit("mirror", groups=self.groups())))
        self.btn_join.on_click(on(lambda _: self.join(self.join_clip.value, self.blend.value)))
        self.btn_undo.on_click(on(lambda _: self.undo()))
        self.btn_redo.on_click(on(lambda _: self.redo()))
        self.btn_keyframe.on_click(on(lambda _: self.set_keyframe()))
        self.btn_check.on_click(on(lambda _: self.check()))
        self.btn_stand.on_click(on(lambda _: self.make_it_stand()))
        self.btn_play_robot.on_click(on(lambda _: self.play_on_robot()))
        self.btn_play_program.on_click(on(lambda _: self.play_program_on_robot(self.program_dropdown.value)))
        self.btn_stop_robot.on_click(on(lambda _: self.stop_robot()))
        self.btn_save_program.on_click(
            on(lambda _: self.save_program(self.program_name.value, self.program_text.value))
        )
        self.program_dropdown.on_update(on(lambda _: self._show_program()))
        self.robot_dropdown.on_update(on(lambda _: self.switch_robot(self.robot_dropdown.value)))
        self.drag_targets.on_update(on(lambda _: self._show_targets(bool(self.drag_targets.value))))

    def _guarded(self, fn: Any) -> Any:
        """``fn`` with any error shown on the page as one line (never a traceback to the browser)."""

        def wrapped(event: Any) -> None:
            try:
                fn(event)
            except KinemimicError as exc:
                self.say(f"⚠ {exc}")
            except (ValueError, OSError) as exc:
                self.say(f"⚠ {type(exc).__name__}: {exc}")

        return wrapped

    def say(self, text: str) -> None:
        self.message.content = text

    # -------------------------------------------------------------------------------------------- library

    def _refresh_library(self, select: str | None = None) -> None:
        scan = self.library.scan()
        names = [c.name for c in scan.clips]
        options = tuple(names) or (NO_CLIP,)
        with self._lock:
            self._suppress_select = True
            self.clip_dropdown.options = options
            self.join_clip.options = options
            progs = tuple(scan.programs) or (NO_CLIP,)
            self.program_dropdown.options = progs
            target = select if select in names else (self.clip if self.clip in names else None)
            self.clip_dropdown.value = target or options[0]
            self._suppress_select = False
        self.library_problems.content = "".join(f"⚠ {p}\n\n" for p in scan.problems)
        if target is None and names and self.clip is None:
            mine = [c.name for c in scan.clips if c.robot == self.robot.name]
            target = (mine or names)[0]
        if target is not None and target != self.clip:
            try:
                self.open_clip(target)
            except KinemimicError as exc:  # a clip for another robot: said, the rest of the library usable
                self.say(f"⚠ {exc}")

    def clip_names(self) -> list[str]:
        return [c.name for c in self.library.scan().clips]

    def _select_from_dropdown(self) -> None:
        if getattr(self, "_suppress_select", False):
            return
        name = self.clip_dropdown.value
        if name != NO_CLIP and name != self.clip:
            self.open_clip(name)

    def open_clip(self, name: str) -> None:
        """Make clip ``name`` the one the timeline edits (its journal replayed)."""
        with self._lock:
            self.playing = False
            self.editor = backend.open_editor(self.library, name, self.robot)
            self.clip = name
            self.marks = []
            self._suppress_select = True
            self.clip_dropdown.value = name
            self._suppress_select = False
        thumb = self.library.thumbnail(name)
        if thumb:
            from PIL import Image

            self.thumb.image = np.asarray(Image.open(io.BytesIO(thumb)).convert("RGB"))
        self._clip_changed(reset_time=True)
        self._show_marks()

    @property
    def motion(self) -> Motion | None:
        return None if self.editor is None else self.editor.motion

    def _clip_changed(self, reset_time: bool = False) -> None:
        m = self.motion
        if m is None:
            return
        d = max(float(m.duration_s), 0.02)
        step = 1.0 / m.fps if m.fps > 0 else 0.02
        with self._lock:
            self._suppress_scrub = True
            self.time.max = float(np.ceil(d * 100) / 100)
            self.time.step = round(step, 6)
            t = 0.0 if reset_time else min(self.t, d)
            self.time.value = t
            self._suppress_scrub = False
            self.range_end.max = round(d, 6)
            self.range_start.max = round(d, 6)
            if reset_time or self.range_end.value > d or self.range_end.value <= 0:
                self.range_start.value = 0.0
                self.range_end.value = round(d, 4)
        info = self.library.info(self.clip) if self.clip else None
        src = info.meta.get("source", "") if info else ""
        self.clip_info.content = (
            f"**{self.clip}** · {len(m)} frames · {m.duration_s:.2f} s at {m.fps:g} fps · {m.mode}"
            + (f" · from `{src}`" if src else "")
        )
        self.duration.content = f"duration **{m.duration_s:.2f} s**"
        self._update_curves()
        self.goto(t)

    def import_file(self, filename: str, content: bytes, name: str | None = None) -> str:
        """Import an uploaded recording or motion into the library as a new clip; returns its name. The bytes
        are written to a temporary file inside the library and removed after."""
        clip = backend.unique_name(self.library, name or Path(filename).stem)
        suffix = "".join(Path(Path(filename).name).suffixes[-1:]) or ".bin"
        with tempfile.TemporaryDirectory(dir=self.library.root / "trash", prefix=".upload-") as tmp:
            path = Path(tmp) / f"upload{suffix}"
            path.write_bytes(content)
            motion, seq = backend.read_import(path, self.robot, mode=self.mode.value, label=Path(filename).name)
        mid = motion.q[len(motion) // 2]
        self.library.save_clip(clip, motion, skeleton=seq, thumbnail_png=thumbnail_png(self.robot, mid),
                               source=f"import:{Path(filename).name}")  # fmt: skip
        self._refresh_library(select=clip)
        self.say(f"imported {Path(filename).name} as clip **{clip}** ({motion.duration_s:.2f} s)")
        return clip

    def _on_upload(self) -> None:
        f = self.upload.value
        self.import_file(f.name, f.content)

    def delete_clip(self) -> None:
        if self.clip is None:
            return
        name = self.clip
        self.library.delete(name)
        self.clip, self.editor = None, None
        self._refresh_library()
        self.say(f"clip **{name}** moved to the library's trash")

    # ----------------------------------------------------------------------------------------------- live

    def start_live(self, source: str | None = None) -> None:
        if self.live is not None and self.live.running:
            return
        spec = source or self.source_text.value
        self.playing = False
        self.live = LiveSession(self.robot, spec, mode=self.mode.value, on_update=self._on_live)
        self.live.start()
        if not self.imitate.value:
            self.live.command("stop")
        self.btn_live.disabled = True
        self.btn_live_stop.disabled = False
        self.btn_record.disabled = False
        self.say(f"live from `{spec}`")

    def stop_live(self) -> None:
        live = self.live
        if live is None:
            return
        if live.state.recording:
            self.stop_recording()
        live.stop()
        self.btn_live.disabled = False
        self.btn_live_stop.disabled = True
        self.btn_record.disabled = True
        self.btn_record_stop.disabled = True

    def _live_cmd(self, command: str) -> None:
        if self.live is not None and self.live.running:
            self.live.command(command)

    def record(self) -> None:
        if self.live is None or not self.live.running:
            self.say("⚠ start live first")
            return
        self.live.record()
        self.btn_record.disabled = True
        self.btn_record_stop.disabled = False

    def stop_recording(self, name: str | None = None) -> str | None:
        """End the take and put it in the library as a clip (motion, skeleton, thumbnail); its name."""
        live = self.live
        if live is None or not live.state.recording:
            return None
        motion, seq = live.stop_recording()
        self.btn_record.disabled = not live.running
        self.btn_record_stop.disabled = True
        if motion is None or len(motion) < 2:
            self.say("⚠ the take has no frames (is the operator in view?)")
            return None
        clip = backend.unique_name(self.library, name or time.strftime("take-%Y%m%d-%H%M%S"))
        self.library.save_clip(clip, motion, skeleton=seq, source=live.source_spec,
                               thumbnail_png=thumbnail_png(self.robot, motion.q[len(motion) // 2]))  # fmt: skip
        self._refresh_library(select=clip)
        self.say(f"recorded clip **{clip}**: {motion.duration_s:.2f} s")
        return clip

    def _on_live(self, st: LiveState) -> None:
        if self._closing:
            return
        margin = None
        if st.q is not None and not self.playing:
            margin = self.view.show(st.q, st.support, server=self.server)
            self.view.show_skeleton(st.skeleton, st.skeleton_state)
        stab = ("stable", "at the limit", "corrected")[st.stability] if 0 <= st.stability < 3 else str(st.stability)
        parts = [f"live: **{'running' if st.running else 'ended (' + str(st.ended) + ')'}**", f"control {st.control}",
                 f"mode {st.mode}", f"support **{st.support}**", f"stability **{stab}**"]  # fmt: skip
        if margin is not None:
            parts.append(f"COM margin **{1000 * margin:.0f} mm**")
        if st.recording:
            parts.append(f"● recording {st.frames_recorded} frames")
        if st.error:
            parts.append(f"⚠ {st.error}")
        self.live_state.content = " · ".join(parts)
        now = time.monotonic()
        if st.frame is not None and st.frame_count != self._video_shown and now - self._video_t > 0.2:
            self._video_shown, self._video_t = st.frame_count, now
            self.video.image = frame_with_landmarks(st.frame, st.frame_bodies, st.fov_deg or 60.0)
            if not self.video.visible:
                self.video.visible = True
        if not st.running:
            self.btn_live.disabled = False
            self.btn_live_stop.disabled = True
            self.btn_record.disabled = True

    # -------------------------------------------------------------------------------------------- timeline

    def goto(self, t: float) -> None:
        """Move the playhead to ``t`` s: the 3D view shows the clip's pose there."""
        m = self.motion
        if m is None:
            return
        t = float(np.clip(t, 0.0, m.duration_s))
        self.t = t
        q = m.sample(m.t[0] + t)
        self.view.show(q, server=self.server)
        seq = getattr(self.editor, "skeleton", None)
        if seq is not None and len(seq):
            i = int(np.clip(np.searchsorted(seq.t - seq.t[0], t, side="right") - 1, 0, len(seq) - 1))
            self.view.show_skeleton(seq.positions[i], seq.state[i])
        else:
            self.view.show_skeleton(None)
        # the keyframe sliders follow once the playhead rests (23 widgets a frame would halve the view's rate)
        self._slider_q = q
        self._last_goto = time.monotonic()

    def _on_scrub(self) -> None:
        if self._suppress_scrub:
            return
        self.goto(self.time.value)

    def _set_time_slider(self, t: float) -> None:
        with self._lock:
            self._suppress_scrub = True
            self.time.value = round(t, 4)
            self._suppress_scrub = False

    def play(self) -> None:
        if self.motion is not None:
            if self.t >= self.motion.duration_s - 1e-6:
                self.t = 0.0
            self.playing = True

    def pause(self) -> None:
        self.playing = False

    def _play_loop(self, rate_hz: float = 30.0) -> None:
        period = 1.0 / rate_hz
        last = time.monotonic()
        while not self._closing:
            time.sleep(period)
            now = time.monotonic()
            dt, last = now - last, now
            m = self.motion
            if self._slider_q is not None and not self.playing and now - self._last_goto > 0.2:
                q, self._slider_q = self._slider_q, None
                self._sync_joint_sliders(q)
            if not self.playing or m is None:
                continue
            t = self.t + dt
            if t > m.duration_s:
                if self.loop.value:
                    t = 0.0
                else:
                    t = m.duration_s
                    self.playing = False
            try:
                self.goto(t)
                self._set_time_slider(t)
            except Exception:  # a clip swapped under the loop: the next tick sees the new one
                continue

    def _update_curves(self) -> None:
        m = self.motion
        if m is None:
            return
        names = backend.chains(self.robot).get(self.curves_group.value, ())
        index = {n: i for i, n in enumerate(m.joint_names)}
        cols = [index[n] for n in names if n in index] or [0]
        step = max(1, len(m) // 600)
        t = np.asarray(m.t[::step] - m.t[0], np.float64)
        data = [t] + [np.rad2deg(m.q[::step, j]) for j in cols]
        series = [{"label": "t (s)"}] + [
            {"label": m.joint_names[j], "stroke": CURVE_COLOURS[k % len(CURVE_COLOURS)], "width": 1.5}
            for k, j in enumerate(cols)
        ]
        stood = getattr(self, "_stood", None)
        if stood is not None and stood[0] == id(m):
            other = stood[1]
            ts = np.asarray(other.t - other.t[0])
            for k, j in enumerate(cols):
                data.append(np.interp(t, ts, np.rad2deg(other.q[:, j])))
                series.append({"label": f"{m.joint_names[j]} standing", "stroke": CURVE_COLOURS[k % 7],
                               "width": 1.0, "dash": [4, 4]})  # fmt: skip
        self.plot.data = tuple(data)
        self.plot.series = tuple(series)

    # ----------------------------------------------------------------------------------------------- edits

    def groups(self) -> list[str] | None:
        on = [g for g, box in self.group_boxes.items() if box.value]
        return None if len(on) == len(self.group_boxes) else on

    def _require_clip(self) -> Any:
        if self.editor is None:
            raise KinemimicError("open a clip first (record one or import a file)")
        return self.editor

    def edit(self, op: str, **params: Any) -> None:
        """Apply edit ``op`` (see :func:`kinemimic.studio.backend.apply`) to the open clip, journalled."""
        ed = self._require_clip()
        with self._lock:
            self.playing = False
            notes = backend.apply(ed, op, self.robot, **params)
        self.marks = []
        self._show_marks()
        self._clip_changed()
        self.edit_notes.content = "\n\n".join(notes)
        self.say(f"{op}: {self.motion.duration_s:.2f} s")  # type: ignore[union-attr]

    def split(self) -> None:
        ed = self._require_clip()
        t = self.t
        head, tail = backend.split(ed.motion, t)
        name = backend.unique_name(self.library, f"{self.clip}-b")
        self.library.save_clip(name, tail, source=f"split:{self.clip}@{t:.2f}",
                               thumbnail_png=thumbnail_png(self.robot, tail.q[len(tail) // 2]))  # fmt: skip
        self.edit("trim", start=0.0, end=t)
        self._refresh_library()
        self.say(f"split at {t:.2f} s: the rest is clip **{name}**")

    def join(self, other: str, blend_s: float) -> None:
        if other in (NO_CLIP, None):
            raise KinemimicError("choose a clip to join")
        b = self.library.load_motion(other, self.robot)
        self.edit("join", other=b, other_name=other, blend_s=blend_s)

    def undo(self) -> None:
        ed = self._require_clip()
        if not ed.undo():
            self.say("nothing to undo")
            return
        self.marks = []
        self._show_marks()
        self._clip_changed()
        self.say(f"undone: {self.motion.duration_s:.2f} s")  # type: ignore[union-attr]

    def redo(self) -> None:
        ed = self._require_clip()
        if not ed.redo():
            self.say("nothing to redo")
            return
        self._clip_changed()
        self.say(f"redone: {self.motion.duration_s:.2f} s")  # type: ignore[union-attr]

    def _sync_joint_sliders(self, q: FloatArray) -> None:
        self._kf_suppress = True
        try:
            for i, n in enumerate(self.robot.joint_names):
                s = self.joint_sliders.get(n)
                if s is not None:
                    s.value = float(np.clip(round(float(np.rad2deg(q[i])) * 2) / 2, s.min, s.max))
        finally:
            self._kf_suppress = False

    def _on_joint_slider(self) -> None:
        """A slider moved by hand: show the pose it makes (the keyframe is set by its button)."""
        if self._kf_suppress:
            return
        self.playing = False
        self.view.show(self.slider_pose(), server=self.server)

    def slider_pose(self) -> FloatArray:
        q = np.array(self.robot.standing_q, np.float64)
        for i, n in enumerate(self.robot.joint_names):
            s = self.joint_sliders.get(n)
            if s is not None:
                q[i] = np.deg2rad(float(s.value))
        return q

    def _show_targets(self, on: bool) -> None:
        """Gizmos at the hands and soles (the pose of the sliders); dragging one solves its chain."""
        for h in self.targets.values():
            h.remove()
        self.targets = {}
        if not on:
            return
        q = self.slider_pose()
        pose = self.view.pose.at(q)
        self._target_lift = float(pose["lift"])
        d = self.view.pose.data
        for site in backend.TARGET_CHAINS:
            if site not in self.robot.sites:
                continue
            p = d.site_xpos[self.robot.sites[site]].copy()
            p[2] += self._target_lift
            h = self.server.scene.add_transform_controls(f"/targets/{site}", scale=0.08, disable_rotations=True,
                                                         position=p)  # fmt: skip
            h.on_update(self._guarded(lambda _, s=site: self.move_target(s, self.targets[s].position)))
            self.targets[site] = h

    def move_target(self, site: str, world: Any) -> None:
        """A hand or foot target moved to ``world`` (3,) m: its chain reaches for it; sliders and view follow."""
        target = np.asarray(world, np.float64) - np.array([0.0, 0.0, getattr(self, "_target_lift", 0.0)])
        q = backend.reach(self.robot, self.slider_pose(), site, target)
        self.playing = False
        self._sync_joint_sliders(q)
        self.view.show(q, server=self.server)

    def set_keyframe(self, pose_deg: dict[str, float] | None = None) -> None:
        """A keyframe at the playhead: the joints of the enabled groups take the sliders' angles (or
        ``pose_deg``) exactly at that time, blended over the keyframe window."""
        ed = self._require_clip()
        q = self.slider_pose()
        pose = pose_deg or {n: float(np.rad2deg(q[i])) for i, n in enumerate(self.robot.joint_names)}
        self.edit("keyframe", t=self.t, pose_deg=pose, window_s=self.kf_window.value, groups=self.groups())
        _ = ed

    # ----------------------------------------------------------------------------------------------- check

    def check(self) -> list[dict[str, Any]]:
        """Replay the clip in physics; marks (fall, low COM margin, self-collision, limits) on the timeline."""
        ed = self._require_clip()
        self.check_text.content = "checking in physics…"
        t0 = time.perf_counter()
        self.marks = backend.check(ed.motion, self.robot)
        dt = time.perf_counter() - t0
        self._show_marks()
        summary = backend.summarise_marks(self.marks)
        self.check_text.content = f"{summary} (checked in {dt:.1f} s)"
        return self.marks

    def _show_marks(self) -> None:
        for b in self.mark_buttons:
            b.remove()
        self.mark_buttons = []
        marks = []
        for mk in sorted(self.marks, key=lambda m: (m["kind"] != "fall", m["t"]))[:30]:
            label = f"{MARK_SYMBOL.get(mk['kind'], mk['kind'])} at {mk['t']:.2f} s" + (
                f" ({mk['detail']})" if mk.get("detail") and mk["kind"] != "fall" else ""
            )
            with self.mark_folder:
                btn = self.server.gui.add_button(label)
            btn.on_click(self._guarded(lambda _, t=mk["t"]: self._jump(t)))
            self.mark_buttons.append(btn)
            marks.append((round(float(mk["t"]), 3), MARK_SYMBOL.get(mk["kind"], mk["kind"]).split()[0]))
        if not self.marks:
            self.check_text.content = ""
        try:
            self.time.marks = tuple(marks) or None
        except Exception:
            pass

    def _jump(self, t: float) -> None:
        self.playing = False
        self.goto(t)
        self._set_time_slider(t)

    def make_it_stand(self) -> None:
        """Run the balance stage over the clip (journalled edit); the changed joints show as a second curve."""
        ed = self._require_clip()
        before = ed.motion
        with self._lock:
            notes = backend.apply(ed, "stand", self.robot)
        self._stood = (id(ed.motion), before)
        self._clip_changed()
        self.edit_notes.content = "\n\n".join(notes) or "make it stand: balance applied (dashed: before)"
        self.marks = []
        self._show_marks()

    # ------------------------------------------------------------------------------------------------ play

    def play_on_robot(self, motion: Motion | None = None) -> None:
        m = motion if motion is not None else self._require_clip().motion
        self._start_play(m, f"clip {self.clip}")

    def save_program(self, name: str, text: str) -> None:
        """Save a program (its text checked: syntax and every clip in the library for this robot)."""
        path = self.library.program_path(name)
        backend.save_program(self.library, path, text, self.robot)
        self._refresh_library()
        self.program_dropdown.value = path.stem
        self.say(f"program **{path.stem}** saved")

    def _show_program(self) -> None:
        name = self.program_dropdown.value
        if name in (NO_CLIP, None, ""):
            return
        path = self.library.program_path(name)
        if path.is_file():
            self.program_name.value = path.stem
            self.program_text.value = path.read_text(encoding="utf-8")

    def play_program_on_robot(self, program: str) -> None:
        if program in (NO_CLIP, None, ""):
            raise KinemimicError("no program in the library")
        m = backend.program_motion(self.library, program, self.robot)
        self._start_play(m, f"program {program}")

    def _start_play(self, m: Motion, what: str) -> None:
        if self.player is not None and self.player.running:
            raise KinemimicError("already playing: press STOP first")
        if self.live is not None and self.live.running:
            raise KinemimicError("stop live imitation first")
        specs = tuple(s.strip() for s in self.sink_text.value.split(",") if s.strip())
        self.player = PlaySession(m, self.robot, specs, on_update=self._on_play)
        self.player.start()
        self.play_state.content = f"playing {what} on {', '.join(specs)}"

    def stop_robot(self) -> None:
        """STOP: the robot ramps to the safe pose."""
        if self.player is not None and self.player.running:
            self.player.stop()
            self.play_state.content = "stopping: ramping to the safe pose"
        if self.live is not None and self.live.running:
            self.stop_live()

    def _on_play(self, st: PlayState) -> None:
        if self._closing:
            return
        if st.q is not None:
            self.playing = False
            self.view.show(st.q, server=self.server)
        if st.running:
            text = f"playing on {', '.join(st.sinks)} · {st.t:.1f} s"
        else:
            text = f"play ended: {st.reason}"
        if st.error:
            text += f" · ⚠ {st.error}; stopped, ramped to the safe pose"
        self.play_state.content = text

    # ----------------------------------------------------------------------------------------------- close

    def close(self) -> None:
        self._closing = True
        if self.player is not None:
            self.player.stop(wait_s=5.0)
        if self.live is not None:
            self.live.stop()
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()
