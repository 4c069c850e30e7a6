"""``RobotModel``: a MuJoCo model plus its profile, with forward kinematics and COM through MuJoCo.

A robot is a folder with a profile (``profile.toml``) and the MJCF it names. The profile is the source of
truth for joint order (the command order), roles, limits, mirror map, velocity limits and servo maps; the
loader writes the limits into the MuJoCo model, so a model shipped without joint ranges (ROBOTIS OP3 in MuJoCo
Menagerie) works.

**Which MJCF.** The first of:

1. ``mjcf=`` given to :meth:`RobotModel.load` (the CLI's ``--mjcf``), relative to the working directory;
2. the environment variable ``KINEMIMIC_MJCF_<NAME>``, ``<NAME>`` the profile's robot name upper-cased with
   anything but letters and digits as ``_`` (``KINEMIMIC_MJCF_OP3``, ``KINEMIMIC_MJCF_MBOT``);
3. the profile's ``[robot] mjcf`` (relative to the profile's folder or absolute), when it exists;
4. ``<shared>/models/<shared_models_dir>/scene.xml`` when the profile names ``shared_models_dir`` and the
   shared data folder (:func:`kinemimic.shared.shared_dir`) is present;
5. ``mujoco_menagerie.get(<menagerie>).xml(<menagerie_entry>)`` when the profile names ``menagerie`` and the
   ``mujoco-menagerie`` package is installed (it downloads the model on first use; ``menagerie_entry``
   defaults to the robot's default scene).

A path given in 1 or 2 that does not exist is an error; when 3 to 5 all fail, one
:class:`~kinemimic.errors.RobotProfileError` line lists what was tried. ``$VARS`` and ``~`` are expanded.

**Added sites.** A profile's ``[add_sites]`` (``name = { body = "...", pos_m = [x, y, z] }``, the position in
that body's frame) names sites the MJCF may lack; the loader adds the missing ones through ``mujoco.MjSpec``
(asset paths resolve against the MJCF's own folder) and uses any already in the model as they are.

The **robot frame** of kinematic queries is the root body's frame (the pelvis: x forward, y left, z up) with
the root placed at the origin: ``com_robot``, ``sites_robot`` are in it.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinemimic.errors import RobotProfileError
from kinemimic.robot import fk_kernel
from kinemimic.shared import shared_dir

FloatArray = NDArray[np.float64]

#: The roles the retargeting knows. A profile maps each of its joints to one of these (default: its name).
ROLES: tuple[str, ...] = (
    "l_hip_yaw",
    "l_hip_roll",
    "l_hip_pitch",
    "l_knee",
    "l_ankle_pitch",
    "l_ankle_roll",
    "l_toe",
    "r_hip_yaw",
    "r_hip_roll",
    "r_hip_pitch",
    "r_knee",
    "r_ankle_pitch",
    "r_ankle_roll",
    "r_toe",
    "l_shoulder_pitch",
    "l_shoulder_roll",
    "l_elbow",
    "r_shoulder_pitch",
    "r_shoulder_roll",
    "r_elbow",
    "trunk_roll",
    "neck_pan",
    "neck_tilt",
)

#: Roles every robot must have (the toe, trunk and neck are optional).
REQUIRED_ROLES: tuple[str, ...] = tuple(
    r for r in ROLES if not r.endswith("_toe") and r not in ("trunk_roll", "neck_pan", "neck_tilt")
)
REQUIRED_SITES: tuple[str, ...] = ("l_hand", "r_hand", "l_sole", "r_sole")

ROBOTS_DIR = Path(__file__).resolve().parent.parent / "robots"


def available_robots() -> tuple[str, ...]:
    """Names of the robots shipped with kinemimic."""
    return tuple(sorted(p.parent.name for p in ROBOTS_DIR.glob("*/profile.toml")))


def _ro(a: Any, dtype: Any = np.float64) -> NDArray[Any]:
    a = np.array(a, dtype=dtype, copy=True)
    a.setflags(write=False)
    return a


def _expand(p: str | os.PathLike[str]) -> Path:
    return Path(os.path.expandvars(str(p))).expanduser()


def _resolve_profile(name_or_path: str | os.PathLike[str]) -> Path:
    s = str(name_or_path)
    cand = ROBOTS_DIR / s / "profile.toml"
    if "/" not in s and "\\" not in s and cand.exists():
        return cand
    p = Path(s)
    if p.is_dir():
        p = p / "profile.toml"
    if p.is_file():
        return p
    raise RobotProfileError(
        f"robot {s!r} not found: give a shipped robot ({', '.join(available_robots())}) "
        "or the path of a profile.toml or its folder"
    )


@dataclass(frozen=True)
class JointSpec:
    """One joint of the profile, in SI units."""

    name: str
    role: str
    lower_rad: float
    upper_rad: float
    mirror: str
    mirror_sign: float
    max_velocity_rad_s: float
    standing_rad: float
    servo: dict[str, Any]


class RobotModel:
    """A robot: its MuJoCo model (limits written in from the profile) and its profile facts.

    Arrays are (n,) in the profile's command order and read-only. Use :meth:`load`.
    """

    def __init__(self, profile_path: Path, profile: dict[str, Any], mjcf: str | os.PathLike[str] | None = None) -> None:
        self.profile_path = profile_path
        self.profile = profile
        robot = profile.get("robot")
        if not isinstance(robot, dict):
            raise RobotProfileError(f"{profile_path}: missing [robot] table")
        self.name: str = str(robot.get("name", profile_path.parent.name))
        self.mjcf_path = self._find_mjcf(robot, mjcf)
        self.model = self._compile(self.mjcf_path, profile.get("add_sites", {}))

        joints = profile.get("joints")
        if not isinstance(joints, list) or not joints:
            raise RobotProfileError(f"{profile_path}: no [[joints]] tables")
        specs = [self._joint_spec(j, i) for i, j in enumerate(joints)]
        self.joints: tuple[JointSpec, ...] = tuple(specs)
        self.joint_names: tuple[str, ...] = tuple(s.name for s in specs)
        self.n = len(specs)
        if len(set(self.joint_names)) != self.n:
            raise RobotProfileError(f"{profile_path}: duplicate joint names")
        self.roles: dict[str, int] = {}
        for i, s in enumerate(specs):
            if s.role not in ROLES:
                raise RobotProfileError(
                    f"{profile_path}: joint {s.name!r} has unknown role {s.role!r}; roles are {', '.join(ROLES)}"
                )
            if s.role in self.roles:
                raise RobotProfileError(f"{profile_path}: role {s.role!r} given to two joints")
            self.roles[s.role] = i
        missing = [r for r in REQUIRED_ROLES if r not in self.roles]
        if missing:
            raise RobotProfileError(f"{profile_path}: no joint has the role(s) {', '.join(missing)}")

        m = self.model
        jids = []
        for s in specs:
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, s.name)
            if jid < 0:
                raise RobotProfileError(f"{profile_path}: joint {s.name!r} is not in {self.mjcf_path.name}")
            if m.jnt_type[jid] != mujoco.mjtJoint.mjJNT_HINGE:
                raise RobotProfileError(f"{profile_path}: joint {s.name!r} is not a hinge")
            jids.append(jid)
        self.joint_ids = _ro(jids, np.int64)
        self.qpos_index = _ro(m.jnt_qposadr[self.joint_ids], np.int64)
        self.dof_index = _ro(m.jnt_dofadr[self.joint_ids], np.int64)
        self.lower_rad = _ro([s.lower_rad for s in specs])
        self.upper_rad = _ro([s.upper_rad for s in specs])
        self.max_velocity_rad_s = _ro([s.max_velocity_rad_s for s in specs])
        self.standing_q = _ro(np.clip([s.standing_rad for s in specs], self.lower_rad, self.upper_rad))
        index = {n: i for i, n in enumerate(self.joint_names)}
        try:
            self.mirror_index = _ro([index[s.mirror] for s in specs], np.int64)
        except KeyError as exc:
            raise RobotProfileError(f"{profile_path}: mirror joint {exc.args[0]!r} is not a joint") from None
        self.mirror_sign = _ro([s.mirror_sign for s in specs])
        mi = self.mirror_index
        if np.any(mi[mi] != np.arange(self.n)) or np.any(self.mirror_sign[mi] != self.mirror_sign):
            raise RobotProfileError(f"{profile_path}: the mirror map must pair joints both ways with one sign")

        # Write the profile's limits into the model (joint ranges and position actuator control ranges).
        m.jnt_range[self.joint_ids] = np.stack([self.lower_rad, self.upper_rad], axis=1)
        m.jnt_limited[self.joint_ids] = 1
        self.actuator_index = _ro(self._actuators(), np.int64)
        act = self.actuator_index
        m.actuator_ctrlrange[act] = np.stack([self.lower_rad, self.upper_rad], axis=1)
        m.actuator_ctrllimited[act] = 1

        root = robot.get("root_body")
        self.root_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, root) if root else 1
        if self.root_body < 0:
            raise RobotProfileError(f"{profile_path}: root_body {root!r} is not a body")
        self.root_joint_qpos = self._root_qpos_address()
        sites = profile.get("sites", {})
        self.sites: dict[str, int] = {}
        for key, site in sites.items():
            sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, str(site))
            if sid < 0:
                raise RobotProfileError(f"{profile_path}: site {site!r} for {key!r} is not in the model")
            self.sites[key] = sid
        missing_sites = [s for s in REQUIRED_SITES if s not in self.sites]
        if missing_sites:
            raise RobotProfileError(f"{profile_path}: [sites] needs {', '.join(missing_sites)}")
        self.height_m = self._fact(robot, "height_m", minimum=0.0)
        self.backlash_rad = float(np.deg2rad(self._fact(robot, "backlash_deg", minimum=0.0)))
        self.sole_half_length_m = self._fact(robot, "sole_half_length_m", minimum=1e-6)
        self.sole_half_width_m = self._fact(robot, "sole_half_width_m", minimum=1e-6)
        self.body_mass = _ro(m.body_mass)
        self.total_mass_kg = float(m.body_mass[1:].sum())
        self._data = mujoco.MjData(m)

    # ---------------------------------------------------------------------------------------------- loading

    @classmethod
    def load(
        cls, name_or_path: str | os.PathLike[str] = "mbot", mjcf: str | os.PathLike[str] | None = None
    ) -> RobotModel:
        """A shipped robot by name (``"mbot"``) or any profile by path (file or folder); ``mjcf``, when given,
        is the MJCF to use instead of the one the profile names (the module docstring gives the search when it
        is not given). The profile's ``[add_sites]`` the MJCF lacks are added."""
        path = _resolve_profile(name_or_path)
        try:
            with path.open("rb") as fh:
                profile = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise RobotProfileError(f"{path}: {exc}") from None
        version = profile.get("format_version", 1)
        if version != 1:
            raise RobotProfileError(f"{path}: format_version {version} is not supported (expected 1)")
        return cls(path, profile, mjcf)

    def mjcf_env_var(self) -> str:
        """The environment variable that names this robot's MJCF: ``KINEMIMIC_MJCF_<NAME>`` (``..._OP3``)."""
        return "KINEMIMIC_MJCF_" + re.sub(r"[^A-Z0-9]", "_", self.name.upper())

    def _fact(self, table: dict[str, Any], key: str, minimum: float) -> float:
        """The [robot] fact ``key``, a finite number of at least ``minimum``; RobotProfileError naming it."""
        if key not in table:
            raise RobotProfileError(f"{self.profile_path}: [robot] needs {key}")
        try:
            v = float(table[key])
        except (TypeError, ValueError):
            raise RobotProfileError(f"{self.profile_path}: [robot] {key} must be a number") from None
        if not (math.isfinite(v) and v >= minimum):
            raise RobotProfileError(f"{self.profile_path}: [robot] {key} = {v} must be at least {minimum}")
        return v

    @staticmethod
    def _joint_fact(j: dict[str, Any], where: str, name: str, key: str) -> float:
        """Joint ``name``'s fact ``key``, a positive finite number; RobotProfileError naming it."""
        if key not in j:
            raise RobotProfileError(f"{where} ({name}): needs {key}")
        try:
            v = float(j[key])
        except (TypeError, ValueError):
            raise RobotProfileError(f"{where} ({name}): {key} must be a number") from None
        if not (math.isfinite(v) and v > 0):
            raise RobotProfileError(f"{where} ({name}): {key} = {v} must be positive")
        return v

    def _find_mjcf(self, robot: dict[str, Any], mjcf: str | os.PathLike[str] | None) -> Path:
        """The MJCF to load, looked for in order (see the module docstring); one error line lists what was
        tried."""
        where = self.profile_path
        if mjcf is not None:
            # an MJCF given by the caller replaces the profile's mjcf key (relative to the working directory)
            p = _expand(mjcf).resolve()
            if not p.is_file():
                raise RobotProfileError(f"{where}: MJCF {p} (given instead of the profile's) not found")
            return p
        var = self.mjcf_env_var()
        env = os.environ.get(var)
        if env:
            p = _expand(env).resolve()
            if not p.is_file():
                raise RobotProfileError(f"{where}: MJCF {p} (from ${var}) not found")
            return p
        tried: list[str] = [f"${var} (not set)"]
        rel = robot.get("mjcf")
        if rel:
            p = _expand(rel)
            if not p.is_absolute():
                p = (self.profile_path.parent / p).resolve()
            if p.is_file():
                return p
            tried.append(f"mjcf {p} (not found)")
        else:
            tried.append("no mjcf in [robot]")
        sub = robot.get("shared_models_dir")
        if sub:
            sd = shared_dir()
            if sd is None:
                tried.append("the shared models folder (no shared folder: set KINEMIMIC_SHARED)")
            else:
                p = sd / "models" / str(sub) / "scene.xml"
                if p.is_file():
                    return p
                tried.append(f"{p} (not found)")
        name = robot.get("menagerie")
        if name:
            found = self._menagerie(str(name), robot.get("menagerie_entry"), tried)
            if found is not None:
                return found
        raise RobotProfileError(
            f"{where}: no MJCF found; tried "
            + "; ".join(tried)
            + " (give one with RobotModel.load(..., mjcf=PATH) or --mjcf PATH, or set $"
            + var
            + ")"
        )

    @staticmethod
    def _menagerie(name: str, entry: Any, tried: list[str]) -> Path | None:
        """``mujoco_menagerie.get(name).xml(entry)`` (downloads the model on first use), or None with why in
        ``tried``. ``name`` may be ``"robot/file.xml"``: the file's stem is then the entry point."""
        if "/" in name and entry is None:
            name, _, file = name.partition("/")
            entry = Path(file).stem or None
        label = f"mujoco-menagerie {name!r}" + (f" entry {entry!r}" if entry else "")
        try:
            import mujoco_menagerie  # type: ignore[import-not-found]
        except ImportError:
            tried.append(f"{label} (package not installed: pip install mujoco-menagerie)")
            return None
        errors = (getattr(mujoco_menagerie, "MenagerieError", OSError), OSError, LookupError, ValueError)
        try:
            p = Path(mujoco_menagerie.get(name).xml(None if entry is None else str(entry)))
        except errors as exc:
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            tried.append(f"{label} ({msg})")
            return None
        if p.is_file():
            return p
        tried.append(f"{label} ({p} not found)")
        return None

    def _compile(self, mjcf_path: Path, add_sites: Any) -> mujoco.MjModel:
        """The model of ``mjcf_path``, with the profile's ``[add_sites]`` it lacks added (through MjSpec)."""
        where = self.profile_path
        #: the sites the loader added to the MJCF: name -> (body name, position (3,) m in that body)
        self.added_sites: dict[str, tuple[str, tuple[float, float, float]]] = {}
        if not isinstance(add_sites, dict):
            raise RobotProfileError(
                f'{where}: [add_sites] must be a table of name = {{ body = "...", pos_m = [x, y, z] }}'
            )
        if not add_sites:
            try:
                return mujoco.MjModel.from_xml_path(str(mjcf_path))
            except (ValueError, OSError) as exc:
                raise RobotProfileError(f"{mjcf_path}: MuJoCo cannot load it: {str(exc).splitlines()[0]}") from exc
        spec = self._parse(mjcf_path)
        for name, site in add_sites.items():
            key = f"{where}: add_sites.{name}"
            if not isinstance(site, dict) or "body" not in site or "pos_m" not in site:
                raise RobotProfileError(f'{key}: needs {{ body = "...", pos_m = [x, y, z] }}')
            body = spec.body(str(site["body"]))
            if body is None:
                raise RobotProfileError(f"{key}: body {site['body']!r} is not in {mjcf_path.name}")
            try:
                pos = tuple(float(v) for v in site["pos_m"])
            except (TypeError, ValueError):
                pos = ()
            if len(pos) != 3:
                raise RobotProfileError(f"{key}: pos_m must be three numbers (m)")
            if spec.site(str(name)) is not None:
                continue  # the model has it already: used as it is
            body.add_site(name=str(name), pos=list(pos))
            self.added_sites[str(name)] = (str(site["body"]), (pos[0], pos[1], pos[2]))
        try:
            return spec.compile()
        except ValueError as exc:
            raise RobotProfileError(
                f"{mjcf_path}: MuJoCo cannot compile it with [add_sites]: {str(exc).splitlines()[0]}"
            ) from exc

    @staticmethod
    def _parse(mjcf_path: Path) -> mujoco.MjSpec:
        try:
            return mujoco.MjSpec.from_file(str(mjcf_path))
        except (ValueError, OSError) as exc:
            raise RobotProfileError(f"{mjcf_path}: MuJoCo cannot load it: {str(exc).splitlines()[0]}") from exc

    def spec(self) -> mujoco.MjSpec:
        """A fresh, editable ``mujoco.MjSpec`` of the robot: :attr:`mjcf_path` with :attr:`added_sites` added
        (the model as compiled before the profile's limits are written in). Build derived models from this,
        not from :attr:`mjcf_path`, which lacks the added sites."""
        spec = self._parse(self.mjcf_path)
        for name, (body, pos) in self.added_sites.items():
            spec.body(body).add_site(name=name, pos=list(pos))
        return spec

    def _joint_spec(self, j: dict[str, Any], i: int) -> JointSpec:
        where = f"{self.profile_path}: joints[{i}]"
        try:
            name = str(j["name"])
            lo, hi = (float(v) for v in j["range_deg"])
        except (KeyError, TypeError, ValueError) as exc:
            raise RobotProfileError(f"{where}: needs name and range_deg = [lo, hi] ({exc})") from None
        if not lo < hi:
            raise RobotProfileError(f"{where} ({name}): range_deg must be [lo, hi] with lo < hi")
        return JointSpec(
            name=name,
            role=str(j.get("role", name)),
            lower_rad=float(np.deg2rad(lo)),
            upper_rad=float(np.deg2rad(hi)),
            mirror=str(j.get("mirror", name)),
            mirror_sign=float(j.get("mirror_sign", 1)),
            max_velocity_rad_s=float(np.deg2rad(self._joint_fact(j, where, name, "max_velocity_deg_s"))),
            standing_rad=float(np.deg2rad(j.get("standing_deg", 0.0))),
            servo=dict(j.get("servo", {})),
        )

    def _actuators(self) -> list[int]:
        m = self.model
        by_joint = {
            int(m.actuator_trnid[a, 0]): a for a in range(m.nu) if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        }
        out = []
        for name, jid in zip(self.joint_names, self.joint_ids, strict=True):
            if int(jid) not in by_joint:
                raise RobotProfileError(f"{self.profile_path}: joint {name!r} has no actuator in the model")
            out.append(by_joint[int(jid)])
        return out

    def _root_qpos_address(self) -> int | None:
        m = self.model
        for j in range(m.njnt):
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE and m.jnt_bodyid[j] == self.root_body:
                return int(m.jnt_qposadr[j])
        return None

    # ---------------------------------------------------------------------------------------------- queries

    def role(self, role: str) -> int | None:
        """Command index of the joint with ``role``, or None when the robot lacks it."""
        return self.roles.get(role)

    def clip(self, q_rad: FloatArray) -> FloatArray:
        """``q_rad`` (..., n) clamped to the joint limits (paper eq. 1)."""
        return np.clip(q_rad, self.lower_rad, self.upper_rad)

    def mirror(self, q_rad: FloatArray) -> FloatArray:
        """Face-to-face mirror of ``q_rad`` (..., n): left and right swapped, signs flipped where axes need
        it."""
        return q_rad[..., self.mirror_index] * self.mirror_sign

    def qpos(
        self, q_rad: FloatArray, base_pos: FloatArray | None = None, base_quat: FloatArray | None = None
    ) -> FloatArray:
        """A full ``qpos`` for joint angles ``q_rad`` (n,), the root at ``base_pos``/``base_quat`` (default
        origin)."""
        qpos = self.model.qpos0.copy()
        qpos[self.qpos_index] = q_rad
        if self.root_joint_qpos is not None:
            a = self.root_joint_qpos
            qpos[a : a + 3] = 0.0 if base_pos is None else base_pos
            qpos[a + 3 : a + 7] = (1.0, 0.0, 0.0, 0.0) if base_quat is None else base_quat
        return qpos

    def kinematics(self, q_rad: FloatArray) -> mujoco.MjData:
        """MjData after forward kinematics at ``q_rad`` with the root at the origin (robot frame = world)."""
        d = self._data
        d.qpos[:] = self.qpos(q_rad)
        mujoco.mj_kinematics(self.model, d)
        return d

    def com(self, q_rad: FloatArray) -> FloatArray:
        """Whole-body COM (3,) m in the robot frame at ``q_rad`` (n,) — paper eq. 2, masses from the model."""
        d = self.kinematics(q_rad)
        return (self.body_mass[:, None] * d.xipos).sum(axis=0) / self.body_mass.sum()

    def site(self, key: str, q_rad: FloatArray) -> FloatArray:
        """Position (3,) of the profile site ``key`` in the robot frame at ``q_rad``."""
        return self.kinematics(q_rad).site_xpos[self.sites[key]].copy()

    def com_and_anchors(self, Q_rad: FloatArray, joints: FloatArray) -> tuple[FloatArray, FloatArray]:
        """COM (T, 3) and the anchors (T, k, 3) of command joints ``joints`` (k,) in the robot frame, for each
        row of ``Q_rad`` (T, n) — the model's forward kinematics (compiled), the COM by eq. (2) from its masses."""
        Q_rad = np.atleast_2d(np.asarray(Q_rad, dtype=np.float64))
        T = Q_rad.shape[0]
        qpos = np.tile(self.qpos(self.standing_q), (T, 1))
        qpos[:, self.qpos_index] = Q_rad
        com = np.empty((T, 3))
        anchors = np.empty((T, len(joints), 3))
        f = self._fk
        fk_kernel.com_and_anchors(
            qpos, f["parent"], f["pos"], f["R"], f["ipos"], f["mass"], f["jnt0"], f["jntn"], f["hinge"],
            f["jpos"], f["jaxis"], f["qadr"], self.joint_ids[np.asarray(joints, dtype=np.int64)], com, anchors,
        )  # fmt: skip
        return com, anchors

    @cached_property
    def fk_params(self) -> tuple[Any, ...]:
        """The compiled forward kinematics' model arrays, in :func:`fk_kernel.fk_frame`'s order (parent … qadr),
        then the standing ``qpos`` and where the command joints sit in it."""
        f = self._fk
        return (
            f["parent"], f["pos"], f["R"], f["ipos"], f["mass"], f["jnt0"], f["jntn"], f["hinge"], f["jpos"],
            f["jaxis"], f["qadr"], np.asarray(self.qpos(self.standing_q), np.float64),
            np.asarray(self.qpos_index, np.int64),
        )  # fmt: skip

    @cached_property
    def _fk(self) -> dict[str, NDArray[Any]]:
        m = self.model
        return {
            "parent": np.asarray(m.body_parentid, np.int64),
            "pos": np.asarray(m.body_pos, np.float64),
            "R": fk_kernel.quat_to_mat(np.asarray(m.body_quat, np.float64)),
            "ipos": np.asarray(m.body_ipos, np.float64),
            "mass": np.asarray(m.body_mass, np.float64),
            "jnt0": np.asarray(m.body_jntadr, np.int64),
            "jntn": np.asarray(m.body_jntnum, np.int64),
            "hinge": np.asarray(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE, np.bool_),
            "jpos": np.asarray(m.jnt_pos, np.float64),
            "jaxis": np.asarray(m.jnt_axis, np.float64),
            "qadr": np.asarray(m.jnt_qposadr, np.int64),
        }

    @cached_property
    def rest(self) -> RestGeometry:
        """Joint anchors, axes and site positions at the zero configuration, in the robot frame."""
        d = self.kinematics(np.zeros(self.n))
        return RestGeometry(
            anchor=_ro(d.xanchor[self.joint_ids]),
            axis=_ro(d.xaxis[self.joint_ids]),
            site={k: _ro(d.site_xpos[s]) for k, s in self.sites.items()},
            body_frame={int(b): _ro(d.xmat[b].reshape(3, 3)) for b in range(self.model.nbody)},
        )

    def standing_base_height(self) -> float:
        """Root height above a flat floor when standing at ``standing_q`` with the soles flat."""
        d = self.kinematics(self.standing_q)
        soles = d.site_xpos[[self.sites["l_sole"], self.sites["r_sole"]]]
        return float(-soles[:, 2].min())


@dataclass(frozen=True)
class RestGeometry:
    """The robot at q = 0: ``anchor`` (n, 3) m and ``axis`` (n, 3) unit per command joint, ``site``
    positions."""

    anchor: FloatArray
    axis: FloatArray
    site: dict[str, FloatArray]
    body_frame: dict[int, FloatArray]
