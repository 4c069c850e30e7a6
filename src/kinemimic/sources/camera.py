"""Skeletons from a camera or a video file through MediaPipe pose (``mediapipe.tasks`` ``PoseLandmarker``).

MediaPipe gives, per person, 33 BlazePose landmarks twice: ``pose_landmarks`` in the image (x, y normalised to
[0, 1] of the width and height, x to the image right, y down) and ``pose_world_landmarks`` in metres with the
origin between the hips, axes aligned with the camera: x to the image right, y down, z away from the camera
(smaller z is closer: the MediaPipe docs' convention, checked on ``bus.jpg``: the person's left shoulder, on
the image's right, has the larger x). That frame is right-handed, and the Kinect camera frame of
:mod:`kinemimic.skeleton` (x toward the sensor's left, y up, z away) is it turned 180° about z: ``p_kinect =
(-x, -y, z)``.

World landmarks have no absolute position; :func:`estimate_translation` places each body in the camera frame
from its image landmarks and an assumed field of view (``fov_deg``, horizontal, default 60°), solving the
pinhole projection of the metric landmarks for the translation by linear least squares, so that people side by
side get distinct positions.

The 20 Kinect joints (:func:`blazepose_to_kinect`): shoulders, elbows, wrists, hips, knees, ankles map one to
one; Hand is the mean of the index and pinky knuckles, Foot the mean of heel and toe tip, Head the mean of the
ears. HipCenter, Spine and ShoulderCenter are synthesised along the mid-hip → mid-shoulder vector: HipCenter
0.19 of it above the mid-hips and Spine 0.16 of the way from HipCenter to ShoulderCenter, Kinect's own
proportions (medians over the 24 MSRC-12 recordings); ShoulderCenter 0.10 of it above the mid-shoulders, the
neck base. (Kinect puts ShoulderCenter 0.30 above its own shoulders, which sit lower than BlazePose's: with
0.30 it came level with the ears on ``bus.jpg``.) State from MediaPipe's visibility: >= 0.5 tracked, >= 0.2
inferred, else not tracked (a synthesised joint takes the least visibility of its parts).

MediaPipe has no track ids; :class:`BodyTracker` keeps one id per person by nearest hip centre from frame.
The model file comes from the ``model`` option, else ``$KINEMIMIC_POSE_MODEL``, else the user cache, else the
shared folder's ``models/mediapipe``, else a download of the official ``pose_landmarker_full.task`` into the
cache (:func:`resolve_model`); nothing is downloaded at import.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
import threading
import time
import urllib.request
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic.atomic import atomic_path
from kinemimic.errors import ConfigError, InputFormatError, KinemimicError, MissingExtraError
from kinemimic.skeleton import INFERRED, N_JOINTS, NOT_TRACKED, TRACKED, Joint, Skeleton
from kinemimic.sources.base import DEFAULT_QUEUE_FRAMES, ThreadedSource
from kinemimic.timing import Clock

__all__ = [
    "DEFAULT_FOV_DEG",
    "DEFAULT_MAX_SIDE",
    "ENV_MODEL",
    "MODEL_URL",
    "BodyTracker",
    "CameraSource",
    "PoseEstimator",
    "VideoSource",
    "blazepose_to_kinect",
    "download_model",
    "estimate_translation",
    "model_places",
    "resolve_model",
    "user_cache_dir",
]

FloatArray = NDArray[np.float64]

#: The official model (BlazePose full, float16) of the MediaPipe Tasks pose landmarker.
MODEL_URL = (
    "https://storage.googleapis.com/mediapipe-models/pose_landmarker/pose_landmarker_full/float16/"
    "latest/pose_landmarker_full.task"
)
MODEL_FILENAME = "pose_landmarker_full.task"
ENV_MODEL = "KINEMIMIC_POSE_MODEL"
#: Video frames larger than this (px, longer side) are scaled down before the pose model (it sees 256 px).
DEFAULT_MAX_SIDE = 960
#: Assumed horizontal field of view of a camera (deg) when placing bodies in depth.
DEFAULT_FOV_DEG = 60.0
TRACKED_VISIBILITY = 0.5
INFERRED_VISIBILITY = 0.2
N_LANDMARKS = 33

# BlazePose landmark indices.
NOSE, L_EAR, R_EAR = 0, 7, 8
L_SHOULDER, R_SHOULDER, L_ELBOW, R_ELBOW, L_WRIST, R_WRIST = 11, 12, 13, 14, 15, 16
L_PINKY, R_PINKY, L_INDEX, R_INDEX = 17, 18, 19, 20
L_HIP, R_HIP, L_KNEE, R_KNEE, L_ANKLE, R_ANKLE = 23, 24, 25, 26, 27, 28
L_HEEL, R_HEEL, L_FOOT_INDEX, R_FOOT_INDEX = 29, 30, 31, 32

#: Each Kinect joint as the mean of these BlazePose landmarks (synthesised torso joints handled apart).
_FROM_LANDMARKS: dict[Joint, tuple[int, ...]] = {
    Joint.HEAD: (L_EAR, R_EAR),
    Joint.SHOULDER_LEFT: (L_SHOULDER,),
    Joint.ELBOW_LEFT: (L_ELBOW,),
    Joint.WRIST_LEFT: (L_WRIST,),
    Joint.HAND_LEFT: (L_INDEX, L_PINKY),
    Joint.SHOULDER_RIGHT: (R_SHOULDER,),
    Joint.ELBOW_RIGHT: (R_ELBOW,),
    Joint.WRIST_RIGHT: (R_WRIST,),
    Joint.HAND_RIGHT: (R_INDEX, R_PINKY),
    Joint.HIP_LEFT: (L_HIP,),
    Joint.KNEE_LEFT: (L_KNEE,),
    Joint.ANKLE_LEFT: (L_ANKLE,),
    Joint.FOOT_LEFT: (L_HEEL, L_FOOT_INDEX),
    Joint.HIP_RIGHT: (R_HIP,),
    Joint.KNEE_RIGHT: (R_KNEE,),
    Joint.ANKLE_RIGHT: (R_ANKLE,),
    Joint.FOOT_RIGHT: (R_HEEL, R_FOOT_INDEX),
}
# Torso joints as fractions of the mid-hip -> mid-shoulder vector (see the module docstring).
HIP_CENTER_ABOVE_HIPS = 0.19
SHOULDER_CENTER_ABOVE_SHOULDERS = 0.10
SPINE_FRACTION = 0.16

#: The Kinect frame from MediaPipe's camera-aligned frame: x and y flipped (a 180° turn about z).
_MP_TO_KINECT = np.array([-1.0, -1.0, 1.0])


# ------------------------------------------------------------------------------------------------------------
# The model file.


def user_cache_dir() -> Path:
    """kinemimic's per-user cache folder: ``$XDG_CACHE_HOME/kinemimic`` (``~/.cache``), ``~/Library/Caches``
    on macOS, ``%LOCALAPPDATA%`` on Windows."""
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "kinemimic"


def download_model(url: str, target: Path, timeout_s: float = 60.0) -> Path:
    """Fetch ``url`` to ``target`` atomically (a partial download never takes the name); the file must be a
    MediaPipe ``.task`` bundle (a zip archive). Raises KinemimicError with the URL when it fails."""
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as resp, atomic_path(target) as tmp:
            with open(tmp, "wb") as f:
                while chunk := resp.read(1 << 20):
                    f.write(chunk)
            with open(tmp, "rb") as f:
                if f.read(2) != b"PK":
                    raise KinemimicError(f"{url}: not a MediaPipe .task model (not a zip archive)")
    except OSError as exc:
        raise KinemimicError(
            f"cannot download the pose model from {url}: {exc}; pass ?model=PATH or set {ENV_MODEL}"
        ) from None
    return target


#: Where the shared folder (:func:`kinemimic.shared.shared_dir`) keeps the pose model.
SHARED_MODEL = Path("models") / "mediapipe" / MODEL_FILENAME
_AUTO: Any = object()


def model_places(cache_dir: Path | None = None, shared_root: Path | None = _AUTO) -> list[tuple[str, Path | None]]:
    """The places :func:`resolve_model` looks in after the option and ``$KINEMIMIC_POSE_MODEL``, in order:
    ``("cache", <cache>/models/pose_landmarker_full.task)`` and ``("shared", <shared>/models/mediapipe/...)``
    (path None when there is no shared folder)."""
    cache = (cache_dir if cache_dir is not None else user_cache_dir()) / "models" / MODEL_FILENAME
    if shared_root is _AUTO:
        from kinemimic.shared import shared_dir

        shared_root = shared_dir()
    return [("cache", cache), ("shared", None if shared_root is None else Path(shared_root) / SHARED_MODEL)]


def resolve_model(
    option: str | os.PathLike[str] | None = None,
    *,
    download: bool = True,
    url: str = MODEL_URL,
    cache_dir: Path | None = None,
    shared_root: Path | None = _AUTO,
) -> Path:
    """The pose model file, looked up in this order: ``option`` (``?model=PATH``), ``$KINEMIMIC_POSE_MODEL``,
    the user cache ``<cache>/models/pose_landmarker_full.task``, the shared folder's
    ``models/mediapipe/pose_landmarker_full.task`` (``shared_root``, default :func:`kinemimic.shared.shared_dir`;
    None: none), and only then a download from ``url`` into the cache (when ``download``).

    ConfigError naming the setting when a given path (option, variable) does not exist; when nothing is found
    (and the download is off or fails), ConfigError listing each place tried and what was there.
    """
    if option:
        p = Path(option).expanduser()
        if not p.is_file():
            raise ConfigError(f"model={option}: no such pose model file")
        return p
    env = os.environ.get(ENV_MODEL)
    if env:
        p = Path(env).expanduser()
        if not p.is_file():
            raise ConfigError(f"{ENV_MODEL}={env}: no such pose model file")
        return p
    tried = ["?model=PATH (not given)", f"${ENV_MODEL} (not set)"]
    places = model_places(cache_dir, shared_root)
    for name, path in places:
        if path is None:
            tried.append(f"the {name} folder (not found)")
        elif path.is_file():
            return path
        else:
            tried.append(f"{path} (no such file)")
    cached = places[0][1]
    assert cached is not None
    if not download:
        tried.append("download (off)")
        raise ConfigError("no pose model; tried: " + "; ".join(tried))
    try:
        return download_model(url, cached)
    except KinemimicError as exc:
        tried.append(f"download from {url} ({str(exc).split(': ', 1)[-1].split('; pass')[0]})")
        raise ConfigError("no pose model; tried: " + "; ".join(tried)) from None


def _import_mediapipe() -> Any:
    try:
        import mediapipe as mp
        from mediapipe.tasks.python import vision  # noqa: F401
    except ImportError:
        raise MissingExtraError("mediapipe", "camera") from None
    return mp


def _import_cv2() -> Any:
    try:
        import cv2
    except ImportError:
        raise MissingExtraError("opencv-python (cv2)", "camera") from None
    return cv2


@contextlib.contextmanager
def _captured_stderr() -> Iterator[list[str]]:
    """Silence the C++ log lines MediaPipe writes to fd 2 while a model loads; the text is kept (yielded list)
    so that a failure can quote it."""
    out: list[str] = []
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        yield out
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            yield out
        finally:
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            out.append(tmp.read().decode("utf-8", errors="replace"))


# ------------------------------------------------------------------------------------------------------------
# Geometry: BlazePose → Kinect.


def estimate_translation(
    world_m: FloatArray,
    image_px: FloatArray,
    weights: FloatArray,
    f_px: float,
    c_px: tuple[float, float],
    default_depth_m: float = 2.5,
) -> FloatArray:
    """The translation ``T`` (3,) m that puts hip-centred landmarks ``world_m`` (N, 3) (camera-aligned axes, x
    right, y down, z away) where the camera saw them, ``image_px`` (N, 2) pixels, for a pinhole camera of
    focal length ``f_px`` and principal point ``c_px``: weighted linear least squares on ``f (X + Tx) = (u -
    cx)(Z + Tz)`` and the same for y. Landmarks with weight 0 are ignored; with fewer than 3 usable ones, or a
    depth that is not in front of the camera, the body is put ``default_depth_m`` away."""
    w = np.asarray(weights, dtype=np.float64)
    m = w > 0
    du = image_px[m, 0] - c_px[0]
    dv = image_px[m, 1] - c_px[1]
    P = world_m[m]
    if m.sum() >= 3:
        n = int(m.sum())
        A = np.zeros((2 * n, 3))
        b = np.empty(2 * n)
        A[:n, 0] = f_px
        A[:n, 2] = -du
        b[:n] = du * P[:, 2] - f_px * P[:, 0]
        A[n:, 1] = f_px
        A[n:, 2] = -dv
        b[n:] = dv * P[:, 2] - f_px * P[:, 1]
        sw = np.sqrt(np.concatenate([w[m], w[m]]))
        T, *_ = np.linalg.lstsq(A * sw[:, None], b * sw, rcond=None)
        if np.all(np.isfinite(T)) and 0.3 < T[2] < 30.0:
            return T
    # Fallback: the hip centre (landmark origin) on the ray through the mean image point, at a default depth.
    if m.any():
        u0, v0 = float(du.mean()), float(dv.mean())
    else:
        u0 = v0 = 0.0
    return np.array([u0 * default_depth_m / f_px, v0 * default_depth_m / f_px, default_depth_m])


def _state_of(visibility: float) -> int:
    if visibility >= TRACKED_VISIBILITY:
        return TRACKED
    if visibility >= INFERRED_VISIBILITY:
        return INFERRED
    return NOT_TRACKED


def blazepose_to_kinect(
    world_m: FloatArray,
    image_norm: FloatArray,
    visibility: FloatArray,
    width: int,
    height: int,
    fov_deg: float = DEFAULT_FOV_DEG,
) -> tuple[FloatArray, NDArray[np.int8]]:
    """The 20 Kinect joints of one MediaPipe pose: ``(positions (20, 3) m, state (20,) int8)`` in the Kinect
    camera frame, from ``world_m`` (33, 3) world landmarks, ``image_norm`` (33, 2) normalised image landmarks,
    ``visibility`` (33,) in [0, 1], the image ``width`` x ``height`` px and its horizontal field of view."""
    world_m = np.asarray(world_m, dtype=np.float64).reshape(N_LANDMARKS, 3)
    image_norm = np.asarray(image_norm, dtype=np.float64).reshape(N_LANDMARKS, 2)
    vis = np.clip(np.nan_to_num(np.asarray(visibility, dtype=np.float64), nan=0.0), 0.0, 1.0)
    f_px = 0.5 * width / math.tan(math.radians(fov_deg) / 2.0)
    image_px = image_norm * np.array([width, height], dtype=np.float64)
    weights = np.where(vis >= TRACKED_VISIBILITY, vis, 0.0)
    T = estimate_translation(world_m, image_px, weights, f_px, (0.5 * width, 0.5 * height))
    cam = (world_m + T) * _MP_TO_KINECT  # (33, 3) in the Kinect camera frame

    p = np.zeros((N_JOINTS, 3))
    v = np.zeros(N_JOINTS)
    for joint, idx in _FROM_LANDMARKS.items():
        p[joint] = cam[list(idx)].mean(axis=0)
        v[joint] = vis[list(idx)].min()
    v[Joint.HEAD] = max(v[Joint.HEAD], min(vis[NOSE], vis[L_EAR : R_EAR + 1].max()))
    mid_hips = 0.5 * (cam[L_HIP] + cam[R_HIP])
    mid_shoulders = 0.5 * (cam[L_SHOULDER] + cam[R_SHOULDER])
    torso = mid_shoulders - mid_hips
    p[Joint.HIP_CENTER] = mid_hips + HIP_CENTER_ABOVE_HIPS * torso
    p[Joint.SHOULDER_CENTER] = mid_shoulders + SHOULDER_CENTER_ABOVE_SHOULDERS * torso
    p[Joint.SPINE] = p[Joint.HIP_CENTER] + SPINE_FRACTION * (p[Joint.SHOULDER_CENTER] - p[Joint.HIP_CENTER])
    v_hips = min(vis[L_HIP], vis[R_HIP])
    v_shoulders = min(vis[L_SHOULDER], vis[R_SHOULDER])
    v[Joint.HIP_CENTER] = v_hips
    v[Joint.SHOULDER_CENTER] = v_shoulders
    v[Joint.SPINE] = min(v_hips, v_shoulders)
    state = np.array([_state_of(x) for x in v], dtype=np.int8)
    return p, state


def _apart_m(a: FloatArray, b: FloatArray, depth_weight: float = 0.25) -> float:
    """How far apart two hip centres (3,) m are as a camera sees them: their bearings' difference times the
    mean depth, plus ``depth_weight`` of the depth difference. The depth of a monocular pose is the least sure
    coordinate (at 6 m it wanders by half a metre from frame to frame), the bearing the surest."""
    za, zb = max(float(a[2]), 0.1), max(float(b[2]), 0.1)
    z = 0.5 * (za + zb)
    dx = (a[0] / za - b[0] / zb) * z
    dy = (a[1] / za - b[1] / zb) * z
    return math.sqrt(dx * dx + dy * dy + (depth_weight * (za - zb)) ** 2)


#: Tracking: how far (m) a hip centre may move between frames, plus how fast (m/s) over a detection gap.
SAME_FRAME_M = 0.15
MAX_SPEED_M_S = 2.0
#: Tracking: the weight of a depth difference against a difference across the view.
DEPTH_WEIGHT = 0.1


class BodyTracker:
    """Stable body ids for detections without ids: each detection takes the id of the nearest body of the
    previous frames (HipCenter distance measured across the view with a tenth of the depth difference,
    :func:`_apart_m`; under ``SAME_FRAME_M`` plus ``MAX_SPEED_M_S`` times the time since that body was seen,
    at most ``max_jump_m``; seen within ``max_age_s``), greedily by distance; the rest get new ids (1, 2,
    ...). :meth:`unique` drops a second detection of one person (MediaPipe sometimes reports a body twice)."""

    def __init__(self, max_jump_m: float = 0.6, max_age_s: float = 1.0, same_person_m: float = 0.2) -> None:
        self.max_jump_m = float(max_jump_m)
        self.max_age_s = float(max_age_s)
        self.same_person_m = float(same_person_m)
        self._tracks: dict[int, tuple[FloatArray, float]] = {}
        self._next_id = 1

    def unique(self, points_m: list[FloatArray], scores: list[float]) -> list[int]:
        """Indices of the detections to keep: of two whose points (each (K, 3) m, e.g. HipCenter and Head)
        are all within ``same_person_m`` of each other across the view (depth ignored: two detections of one
        person can differ by a metre in depth), the one with the higher ``score`` (e.g. visible joints)."""
        order = sorted(range(len(points_m)), key=lambda i: -scores[i])
        keep: list[int] = []

        def same(a: FloatArray, b: FloatArray) -> bool:
            a, b = np.atleast_2d(a), np.atleast_2d(b)
            return all(_apart_m(pa, pb, 0.0) <= self.same_person_m for pa, pb in zip(a, b, strict=True))

        for i in order:
            if not any(same(points_m[i], points_m[k]) for k in keep):
                keep.append(i)
        return sorted(keep)

    def assign(self, hip_centers_m: list[FloatArray], t: float) -> list[int]:
        """Ids for the detections with HipCenter ``hip_centers_m`` (each (3,) m) at time ``t`` s."""
        self._tracks = {k: v for k, v in self._tracks.items() if t - v[1] <= self.max_age_s}
        pairs = sorted(
            (_apart_m(h, pos, DEPTH_WEIGHT), i, k, t - seen)
            for i, h in enumerate(hip_centers_m)
            for k, (pos, seen) in self._tracks.items()
        )
        ids: list[int | None] = [None] * len(hip_centers_m)
        used: set[int] = set()
        for d, i, k, age in pairs:
            if d > min(self.max_jump_m, SAME_FRAME_M + MAX_SPEED_M_S * max(age, 0.0)):
                continue
            if ids[i] is None and k not in used:
                ids[i] = k
                used.add(k)
        out = []
        for i, h in enumerate(hip_centers_m):
            k = ids[i]
            if k is None:
                k = self._next_id
                self._next_id += 1
            self._tracks[k] = (np.array(h, dtype=np.float64), t)
            out.append(k)
        return out


class PoseEstimator:
    """A MediaPipe ``PoseLandmarker`` returning Kinect skeletons: :meth:`detect` (``mode="image"``,
    independent images) or :meth:`detect_video` (``mode="video"``, frames of one stream in time order:
    MediaPipe tracks between them). ``num_poses`` people at most; ``fov_deg`` the camera's horizontal field of
    view (deg); ``max_side`` px: larger images are scaled down to it first (the model sees 256 px anyway;
    None: as given)."""

    def __init__(
        self,
        model: str | os.PathLike[str] | None = None,
        *,
        mode: str = "image",
        num_poses: int = 2,
        fov_deg: float = DEFAULT_FOV_DEG,
        min_detection_confidence: float = 0.5,
        min_presence_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        max_side: int | None = None,
    ) -> None:
        if mode not in ("image", "video"):
            raise ConfigError(f"PoseEstimator: mode must be 'image' or 'video', got {mode!r}")
        if num_poses < 1:
            raise ConfigError(f"num_poses={num_poses}: must be at least 1")
        self._mp = _import_mediapipe()
        from mediapipe.tasks.python import BaseOptions, vision

        if max_side is not None and max_side < 16:
            raise ConfigError(f"max_side={max_side}: must be at least 16 px")
        self.model_path = resolve_model(model)
        self.mode = mode
        self.max_side = max_side
        self.fov_deg = float(fov_deg)
        self.tracker = BodyTracker()
        self._last_ms = -1
        options = vision.PoseLandmarkerOptions(
            base_options=BaseOptions(model_asset_path=str(self.model_path)),
            running_mode=vision.RunningMode.IMAGE if mode == "image" else vision.RunningMode.VIDEO,
            num_poses=int(num_poses),
            min_pose_detection_confidence=min_detection_confidence,
            min_pose_presence_confidence=min_presence_confidence,
            min_tracking_confidence=min_tracking_confidence,
        )
        with _captured_stderr() as log:
            try:
                self._landmarker = vision.PoseLandmarker.create_from_options(options)
                failure: Exception | None = None
            except (RuntimeError, ValueError) as exc:
                failure = exc
        if failure is not None:
            detail = (log[0].strip().splitlines() or [""])[-1] if log else ""
            msg = f"model={self.model_path}: MediaPipe cannot load it: {failure} {detail}"
            raise ConfigError(msg.strip())

    def _image(self, rgb: NDArray[np.uint8]) -> tuple[Any, int, int]:
        a = np.ascontiguousarray(rgb, dtype=np.uint8)
        if a.ndim != 3 or a.shape[2] != 3:
            raise ValueError(f"PoseEstimator: an RGB image must have shape (H, W, 3), got {a.shape}")
        h, w = a.shape[:2]
        if self.max_side is not None and max(h, w) > self.max_side:
            cv2 = _import_cv2()
            k = self.max_side / max(h, w)
            a = cv2.resize(a, (max(1, round(w * k)), max(1, round(h * k))), interpolation=cv2.INTER_AREA)
            h, w = a.shape[:2]
        return self._mp.Image(image_format=self._mp.ImageFormat.SRGB, data=a), w, h

    def detect(self, rgb: NDArray[np.uint8], t: float = 0.0) -> list[Skeleton]:
        """The people in one RGB image (H, W, 3) uint8, as skeletons stamped ``t`` s (image mode)."""
        if self.mode != "image":
            raise ConfigError("PoseEstimator.detect needs mode='image'; use detect_video in video mode")
        image, w, h = self._image(rgb)
        return self._skeletons(self._landmarker.detect(image), w, h, t)

    def detect_video(self, rgb: NDArray[np.uint8], t: float) -> list[Skeleton]:
        """The people in one frame of a stream at ``t`` s (video mode; ``t`` must increase)."""
        if self.mode != "video":
            raise ConfigError("PoseEstimator.detect_video needs mode='video'")
        ms = max(int(round(t * 1000.0)), self._last_ms + 1)
        self._last_ms = ms
        image, w, h = self._image(rgb)
        return self._skeletons(self._landmarker.detect_for_video(image, ms), w, h, t)

    def _skeletons(self, result: Any, width: int, height: int, t: float) -> list[Skeleton]:
        poses = []
        for img_lms, world_lms in zip(result.pose_landmarks, result.pose_world_landmarks, strict=False):
            world = np.array([[lm.x, lm.y, lm.z] for lm in world_lms], dtype=np.float64)
            image = np.array([[lm.x, lm.y] for lm in img_lms], dtype=np.float64)
            vis = np.array([1.0 if lm.visibility is None else lm.visibility for lm in img_lms])
            if world.shape != (N_LANDMARKS, 3) or image.shape != (N_LANDMARKS, 2):
                continue
            poses.append(blazepose_to_kinect(world, image, vis, width, height, self.fov_deg))
        keep = self.tracker.unique(
            [p[[Joint.HIP_CENTER, Joint.HEAD]] for p, _ in poses], [float(np.sum(st)) for _, st in poses]
        )
        poses = [poses[i] for i in keep]
        ids = self.tracker.assign([p[Joint.HIP_CENTER] for p, _ in poses], t)
        return [Skeleton(t, p, s, bid) for (p, s), bid in zip(poses, ids, strict=True)]

    def close(self) -> None:
        lm, self._landmarker = getattr(self, "_landmarker", None), None
        if lm is not None:
            lm.close()


# ------------------------------------------------------------------------------------------------------------
# Live sources.


def _summary_ms(values_s: Any) -> dict[str, Any]:
    a = np.fromiter(values_s, dtype=np.float64)
    if a.size == 0:
        return {"n": 0, "p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(a, [50.0, 99.0]) * 1e3
    top = round(float(a.max()) * 1e3, 3)
    return {"n": int(a.size), "p50": round(float(p50), 3), "p99": round(float(p99), 3), "max": top}


class _PoseSource(ThreadedSource):
    """A source whose frames go through the pose model: it times the pose stage (colour conversion, scaling
    and inference) per frame, and stamps each frame with its capture time (``t_capture``) beside its arrival
    (``t_arrival``, when the pose model is done with it)."""

    def __init__(self, clock: Clock | None, queue_frames: int) -> None:
        super().__init__(clock, queue_frames)
        self.pose_s: deque[float] = deque(maxlen=100_000)

    def _pose(self, bgr: NDArray[np.uint8], t: float) -> list[Skeleton]:
        t0 = time.perf_counter()
        rgb = self._cv2.cvtColor(bgr, self._cv2.COLOR_BGR2RGB)  # type: ignore[attr-defined]
        out = self.estimator.detect_video(rgb, t)  # type: ignore[attr-defined]
        self.pose_s.append(time.perf_counter() - t0)
        return out

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        out["capture_time"] = True
        out["pose_ms"] = _summary_ms(list(self.pose_s))
        return out


class VideoSource(_PoseSource):
    """``video:PATH``: the people in a video file, frame by frame (MediaPipe video mode).

    With ``realtime`` (default) the frames are decoded at the video's own pace, as a camera delivers them, and
    the pose model takes the newest whenever it is free (frames it could not keep up with are skipped,
    ``frames_skipped``); without it every frame is processed as fast as possible. ``loop`` starts over
    at the end. Skeleton ``t`` is the frame's time in the video (s, increasing across loops); ``t_capture``
    the frame's capture time on the clock: when it is due at the video's pace (``realtime``), else when it
    was read. ``max_side`` px scales larger frames down before the pose model.
    """

    name = "video"

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        model: str | None = None,
        num_poses: int = 2,
        loop: bool = False,
        realtime: bool = True,
        fov_deg: float = DEFAULT_FOV_DEG,
        max_side: int | None = DEFAULT_MAX_SIDE,
        clock: Clock | None = None,
        queue_frames: int = DEFAULT_QUEUE_FRAMES,
    ) -> None:
        super().__init__(clock, queue_frames)
        self._cv2 = _import_cv2()
        self.path = Path(path)
        if not self.path.is_file():
            raise InputFormatError(self.path, None, "no such video file")
        self._cap = self._cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise InputFormatError(self.path, None, "cannot open as a video")
        try:
            self.estimator = PoseEstimator(model, mode="video", num_poses=num_poses, fov_deg=fov_deg, max_side=max_side)
        except BaseException:
            self._cap.release()
            raise
        fps = float(self._cap.get(self._cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps if 1.0 <= fps <= 1000.0 else 30.0
        self.loop = bool(loop)
        self.realtime = bool(realtime)
        self.frames_read = 0
        self.frames_skipped = 0
        self._cond = threading.Condition()
        self._slot: tuple[Any, float, float] | None = None
        self._decoded_all = False
        self._decode_error: Exception | None = None
        self._decoder: threading.Thread | None = None

    def _produce(self) -> None:
        if self.realtime:
            self._produce_paced()
            return
        i = 0  # frame number over all loops
        while not self.stopping:
            t_capture = self.clock.now()
            ok, bgr = self._cap.read()
            if not ok:
                if self.loop and self.frames_read > 0:
                    self._cap.set(self._cv2.CAP_PROP_POS_FRAMES, 0)
                    continue
                return
            self.frames_read += 1
            t = i / self.fps
            i += 1
            self._publish(self._pose(bgr, t), None, t_capture)

    def _produce_paced(self) -> None:
        """As a camera: a decoder thread reads the frames at the video's pace into a one-frame latest-wins slot
        (each due instant is the frame's capture time); this thread poses the newest frame whenever it is
        free, so a slow pose model skips frames instead of falling behind."""
        self._decoder = threading.Thread(target=self._decode_paced, name="kinemimic-video-decode", daemon=True)
        self._decoder.start()
        while not self.stopping:
            with self._cond:
                while self._slot is None and not self._decoded_all and not self.stopping:
                    self._cond.wait(0.05)
                item, self._slot = self._slot, None
            if item is None:
                if self._decode_error is not None:
                    raise self._decode_error
                return
            bgr, t, t_capture = item
            self.frames_read += 1
            self._publish(self._pose(bgr, t), None, t_capture)

    def _decode_paced(self) -> None:
        dt = 1.0 / self.fps
        t_start = self.clock.now()
        i = read = 0  # frame number over all loops; frames decoded
        try:
            while not self.stopping:
                if not self._wait_until(t_start + i * dt):
                    return
                behind = int((self.clock.now() - t_start) / dt) - i
                for _ in range(max(behind, 0)):  # decoding fell behind the video's pace: skip, as a camera drops
                    if not self._cap.grab():
                        break
                    i += 1
                    self.frames_skipped += 1
                ok, bgr = self._cap.read()
                if not ok:
                    if self.loop and read > 0:
                        self._cap.set(self._cv2.CAP_PROP_POS_FRAMES, 0)
                        continue
                    return
                read += 1
                with self._cond:
                    if self._slot is not None:
                        self.frames_skipped += 1
                    self._slot = (bgr, i * dt, t_start + i * dt)
                    self._cond.notify()
                i += 1
        except Exception as exc:  # the pose thread re-raises it: the source fails visibly
            self._decode_error = exc
        finally:
            with self._cond:
                self._decoded_all = True
                self._cond.notify()

    def _release(self) -> None:
        if self._decoder is not None:
            self._decoder.join(2.0)
        self._cap.release()
        self.estimator.close()


class CameraSource(_PoseSource):
    """``camera:INDEX``: the people in front of a camera (OpenCV capture, MediaPipe video mode), frames
    stamped with their capture time (``t_capture``: when the capture returned them). ``size`` (width,
    height) px asks the camera for a resolution. Skeleton ``t`` is the capture time (s, on the source's clock)."""

    name = "camera"

    def __init__(
        self,
        index: int = 0,
        *,
        model: str | None = None,
        num_poses: int = 2,
        fov_deg: float = DEFAULT_FOV_DEG,
        size: tuple[int, int] | None = None,
        max_side: int | None = None,
        clock: Clock | None = None,
        queue_frames: int = DEFAULT_QUEUE_FRAMES,
    ) -> None:
        super().__init__(clock, queue_frames)
        self._cv2 = _import_cv2()
        self._cap = self._cv2.VideoCapture(int(index))
        if not self._cap.isOpened():
            raise ConfigError(f"camera:{index}: cannot open camera {index}")
        try:
            self.estimator = PoseEstimator(model, mode="video", num_poses=num_poses, fov_deg=fov_deg, max_side=max_side)
        except BaseException:
            self._cap.release()
            raise
        if size is not None:
            self._cap.set(self._cv2.CAP_PROP_FRAME_WIDTH, int(size[0]))
            self._cap.set(self._cv2.CAP_PROP_FRAME_HEIGHT, int(size[1]))
        self.index = int(index)

    def _produce(self) -> None:
        failures = 0
        while not self.stopping:
            ok, bgr = self._cap.read()
            t = self.clock.now()
            if not ok:
                self.errors["read_failed"] += 1
                failures += 1
                if failures >= 50:  # the camera has gone away
                    raise KinemimicError(f"camera:{self.index}: no frames (50 reads failed in a row)")
                self._stop.wait(0.02)
                continue
            failures = 0
            self._publish(self._pose(bgr, t), None, t)

    def _release(self) -> None:
        self._cap.release()
        self.estimator.close()
