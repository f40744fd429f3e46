"""Robot and world files, read without pybullet (so errors reach the host before the heavy import).

The world format is documented in sim/worlds/door.toml; engine/core/src/world/ reads the same files and must agree
with the geometry here (frames, footprints). Unknown keys are errors on both sides.
"""
from __future__ import annotations

import math
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

WORLD_FORMAT = 1
DOOR_HINGE = "door/hinge"


class ConfigError(Exception):
    """A robot or world file that cannot be used; the message names the file and the field."""


# ---------------------------------------------------------------- robot


@dataclass
class RobotFile:
    """What the simulator takes from a robot file (engine/core/src/model/robot_file.rs reads the same keys and
    validates them in full; the checks here are those the simulator itself depends on)."""
    path: Path
    name: str
    urdf: Path
    base_link: str
    arm_joints: list[str]
    base_kind: str  # "diff-drive" or "omni"
    wheel_radius: float
    track_width: float
    wheel_joints: list[str]
    wheel_speed_max: float | None  # rad/s, diff-drive only
    ee_link: str
    gripper_joints: list[str]
    gripper_open: float
    gripper_closed: float
    ready_pose: list[float]
    ee_offset_xyz: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    ee_offset_rpy: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # [sim]: None = derived from the URDF by the simulator (physics.py)
    arm_kp: list[float] | None = None
    arm_kd: list[float] | None = None
    caster_links: list[str] | None = None
    gripper_force: float | None = None


def _get(table: dict, key: str, path: Path, where: str, kind=None, default=...):
    if key not in table:
        if default is ...:
            raise ConfigError(f"robot file '{path}': missing field '{where}{key}'")
        return default
    v = table[key]
    if kind is not None and (isinstance(v, bool) or not isinstance(v, kind)):
        raise ConfigError(f"robot file '{path}': field '{where}{key}' has the wrong type ({type(v).__name__})")
    return v


def _numbers(table: dict, key: str, path: Path, where: str, n: int | None, positive: bool = False):
    v = _get(table, key, path, where, list, None)
    if v is None:
        return None
    if any(isinstance(a, bool) or not isinstance(a, (int, float)) or not math.isfinite(a) for a in v):
        raise ConfigError(f"robot file '{path}': field '{where}{key}' must hold finite numbers")
    if n is not None and len(v) != n:
        raise ConfigError(f"robot file '{path}': field '{where}{key}' has {len(v)} values, expected {n}")
    if positive and any(a <= 0 for a in v):
        raise ConfigError(f"robot file '{path}': field '{where}{key}' must hold values > 0, got {v}")
    return [float(a) for a in v]


def links_without_inertial(urdf: Path) -> list[str]:
    """Links with no <inertial> element. pybullet gives such a link 1 kg, the engine 0 kg: both refuse them
    (engine/core/src/model/urdf.rs has the same rule)."""
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as e:
        raise ConfigError(f"URDF '{urdf}' is not valid XML: {e}") from e
    return [link.get("name", "?") for link in root.findall("link") if link.find("inertial") is None]


def inertial_message(link: str) -> str:
    return (f"link '{link}' has no <inertial> (pybullet would give it 1 kg, the engine 0 kg); fix: add one, "
            f"with <mass value=\"0\"/> for a frame without mass")


def load_robot(path: str | Path) -> RobotFile:
    path = Path(path).resolve()
    try:
        data = tomllib.loads(path.read_text())
    except OSError as e:
        raise ConfigError(f"failed to read robot file '{path}': {e.strerror}") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"robot file '{path}' is not valid TOML: {e}") from e
    base = _get(data, "base", path, "", dict)
    kind = _get(base, "kind", path, "base.", str)
    if kind not in ("diff-drive", "omni"):
        raise ConfigError(f"robot file '{path}': field 'base.kind' must be 'diff-drive' or 'omni', got '{kind}'")
    ee = _get(data, "end_effector", path, "", dict)
    gripper = _get(data, "gripper", path, "", dict, {})
    sim = _get(data, "sim", path, "", dict, {})
    urdf = path.parent / _get(data, "urdf", path, "", str)
    if not urdf.is_file():
        raise ConfigError(f"robot file '{path}': field 'urdf' names '{urdf}', which does not exist")
    for link in links_without_inertial(urdf):
        raise ConfigError(f"failed to load robot '{urdf}': {inertial_message(link)}")
    arm_joints = list(_get(data, "arm_joints", path, "", list))
    n = len(arm_joints)
    if gripper:
        # unit suffix by joint kind: open_m/closed_m (prismatic fingers) or open_rad/closed_rad (revolute)
        unit = "rad" if "open_rad" in gripper or "closed_rad" in gripper else "m"
        g_open = float(_get(gripper, f"open_{unit}", path, "gripper.", (int, float)))
        g_closed = float(_get(gripper, f"closed_{unit}", path, "gripper.", (int, float)))
    else:
        g_open = g_closed = 0.0
    force = _get(gripper, "force_n", path, "gripper.", (int, float), None)
    return RobotFile(
        path=path,
        name=_get(data, "name", path, "", str),
        urdf=urdf,
        base_link=_get(data, "base_link", path, "", str),
        arm_joints=arm_joints,
        base_kind=kind,
        wheel_radius=float(_get(base, "wheel_radius_m", path, "base.", (int, float), 0.0)),
        track_width=float(_get(base, "track_width_m", path, "base.", (int, float), 0.0)),
        wheel_joints=list(_get(base, "wheel_joints", path, "base.", list, [])),
        wheel_speed_max=(float(_get(base, "wheel_speed_max_radps", path, "base.", (int, float), 10.0))
                         if kind == "diff-drive" else None),
        ee_link=_get(ee, "link", path, "end_effector.", str),
        ee_offset_xyz=_numbers(ee, "offset_xyz_m", path, "end_effector.", 3) or [0.0, 0.0, 0.0],
        ee_offset_rpy=_numbers(ee, "offset_rpy_rad", path, "end_effector.", 3) or [0.0, 0.0, 0.0],
        gripper_joints=list(_get(gripper, "joints", path, "gripper.", list, [])),
        gripper_open=g_open,
        gripper_closed=g_closed,
        gripper_force=float(force) if force is not None else None,
        ready_pose=[float(v) for v in _get(data, "ready_pose", path, "", list, [])],
        arm_kp=_numbers(sim, "arm_kp", path, "sim.", n, positive=True),
        arm_kd=_numbers(sim, "arm_kd", path, "sim.", n, positive=True),
        caster_links=(list(_get(sim, "caster_links", path, "sim.", list)) if "caster_links" in sim else None),
    )


# ---------------------------------------------------------------- world

NUM = (int, float)
GREY = [0.7, 0.7, 0.7, 1.0]

# key -> (type, required, default, check) ; checks: "finite", "pos", "nonneg", "xy", "xyz+", "rgba", "name"
_TOP = {
    "format": (int, True, None, None),
    "name": (str, True, None, None),
    "description": (str, False, "", None),
    "floor": (dict, False, None, None),
    "robot_start": (dict, False, None, None),
    "boxes": (list, False, [], None),
    "cylinders": (list, False, [], None),
    "door": (dict, False, None, None),
    # ranges for `wbmpc run --seed`: the engine draws them and hands the simulator a perturbed copy of the
    # file without this table (engine/core/src/world/perturb.rs checks it); the physics ignores it
    "perturb": (dict, False, None, None),
}
_FLOOR = {"friction": (NUM, True, None, "nonneg")}
_START = {"xy_m": (list, True, None, "xy"), "yaw_rad": (NUM, False, 0.0, "finite")}
_BOX = {
    "name": (str, True, None, "name"),
    "center_xy_m": (list, True, None, "xy"),
    "yaw_rad": (NUM, False, 0.0, "finite"),
    "size_m": (list, True, None, "xyz+"),
    "color_rgba": (list, False, GREY, "rgba"),
}
_CYL = {
    "name": (str, True, None, "name"),
    "center_xy_m": (list, True, None, "xy"),
    "radius_m": (NUM, True, None, "pos"),
    "height_m": (NUM, True, None, "pos"),
    "color_rgba": (list, False, GREY, "rgba"),
}
_DOOR = {
    "hinge_xy_m": (list, True, None, "xy"),
    "closed_yaw_rad": (NUM, True, None, "finite"),
    "opens": (str, True, None, None),
    "width_m": (NUM, True, None, "pos"),
    "gap_m": (NUM, True, None, "nonneg"),
    "thickness_m": (NUM, True, None, "pos"),
    "height_m": (NUM, True, None, "pos"),
    "floor_clearance_m": (NUM, True, None, "nonneg"),
    "leaf_mass_kg": (NUM, True, None, "pos"),
    "angle_limits_rad": (list, True, None, "xy"),
    "initial_angle_rad": (NUM, False, 0.0, "finite"),
    "closer_stiffness_nm_per_rad": (NUM, True, None, "nonneg"),
    "closer_damping_nms_per_rad": (NUM, True, None, "nonneg"),
    "hinge_friction_nm": (NUM, False, 0.0, "nonneg"),
    "handle_height_m": (NUM, True, None, "pos"),
    "handle_offset_m": (NUM, True, None, "pos"),
    "handle_standoff_m": (NUM, True, None, "pos"),
    "handle_radius_m": (NUM, True, None, "pos"),
    "handle_length_m": (NUM, True, None, "pos"),
    "grasp_tolerance_m": (NUM, True, None, "pos"),
    "wall_thickness_m": (NUM, True, None, "pos"),
    "wall_height_m": (NUM, True, None, "pos"),
    "wall_extent_m": (list, True, None, "xy+"),
    "color_rgba": (list, False, GREY, "rgba"),
    "wall_color_rgba": (list, False, GREY, "rgba"),
}


class _Checker:
    def __init__(self, path: Path):
        self.path = path
        self.names: list[str] = []

    def err(self, where: str, msg: str) -> ConfigError:
        return ConfigError(f"world file '{self.path}': field '{where}' {msg}")

    def table(self, data: dict, schema: dict, prefix: str) -> dict:
        for key in data:
            if key not in schema:
                raise ConfigError(
                    f"world file '{self.path}': unknown field '{prefix}{key}' (expected one of {', '.join(schema)})"
                )
        out = {}
        for key, (kind, required, default, check) in schema.items():
            where = prefix + key
            if key not in data:
                if required:
                    raise ConfigError(f"world file '{self.path}': missing field '{where}'")
                out[key] = default
                continue
            v = data[key]
            if isinstance(v, bool) or not isinstance(v, kind):
                raise self.err(where, f"has the wrong type ({type(v).__name__})")
            out[key] = self.check(where, v, check)
        return out

    def check(self, where: str, v, check):
        if check is None:
            return v
        if check == "finite":
            if not math.isfinite(v):
                raise self.err(where, f"must be a finite number, got {v}")
            return float(v)
        if check == "pos":
            if not (math.isfinite(v) and v > 0):
                raise self.err(where, f"must be > 0, got {v}")
            return float(v)
        if check == "nonneg":
            if not (math.isfinite(v) and v >= 0):
                raise self.err(where, f"must be >= 0, got {v}")
            return float(v)
        if check in ("xy", "xy+", "xyz+"):
            n = 3 if check == "xyz+" else 2
            if len(v) != n or any(isinstance(a, bool) or not isinstance(a, NUM) for a in v):
                raise self.err(where, f"must be a list of {n} numbers")
            for i, a in enumerate(v):
                if not math.isfinite(a):
                    raise self.err(f"{where}", f"must hold finite numbers, got {v}")
                if check != "xy" and a <= 0:
                    raise self.err(f"{where}[{i}]", f"must be > 0, got {a}")
            return [float(a) for a in v]
        if check == "rgba":
            if len(v) != 4 or any(not isinstance(a, NUM) or not 0 <= a <= 1 for a in v):
                raise self.err(where, f"must hold 4 numbers in [0, 1], got {v}")
            return [float(a) for a in v]
        if check == "name":
            ok = v and all(c.isascii() and (c.isalnum() or c in "_-") for c in v)
            if not ok:
                raise self.err(where, f"must be a non-empty name of letters, digits, '_' or '-', got '{v}'")
            if v in ("floor", "door", "robot", "robot_start") or v in self.names:
                raise self.err(where, f"name '{v}' is reserved or already used")
            self.names.append(v)
            return v
        raise AssertionError(check)


@dataclass
class Door:
    hinge_xy_m: list[float]
    closed_yaw_rad: float
    opens: str
    width_m: float
    gap_m: float
    thickness_m: float
    height_m: float
    floor_clearance_m: float
    leaf_mass_kg: float
    angle_limits_rad: list[float]
    initial_angle_rad: float
    closer_stiffness_nm_per_rad: float
    closer_damping_nms_per_rad: float
    hinge_friction_nm: float
    handle_height_m: float
    handle_offset_m: float
    handle_standoff_m: float
    handle_radius_m: float
    handle_length_m: float
    grasp_tolerance_m: float
    wall_thickness_m: float
    wall_height_m: float
    wall_extent_m: list[float]
    color_rgba: list[float]
    wall_color_rgba: list[float]

    @property
    def sign(self) -> float:
        return 1.0 if self.opens == "ccw" else -1.0

    @property
    def doorway_width_m(self) -> float:
        return self.width_m + 2.0 * self.gap_m

    def hinge_from_handle_position(self) -> list[float]:
        return [self.gap_m + self.width_m - self.handle_offset_m, self.sign * self.handle_standoff_m, self.handle_height_m]

    def hinge_from_handle_rotation(self) -> list[list[float]]:
        """Rows of the rotation hinge_from_handle: columns x_h = z, y_h = -s x, z_h = -s y (see world/door.rs)."""
        s = self.sign
        return [[0.0, -s, 0.0], [0.0, 0.0, -s], [1.0, 0.0, 0.0]]

    def leaf_center_in_hinge(self) -> list[float]:
        return [self.gap_m + 0.5 * self.width_m, -self.sign * 0.5 * self.thickness_m,
                self.floor_clearance_m + 0.5 * self.height_m]

    def world_from_hinge(self, angle: float) -> tuple[list[float], float]:
        """(position, yaw) of the hinge frame at a door angle."""
        return [self.hinge_xy_m[0], self.hinge_xy_m[1], 0.0], self.closed_yaw_rad + self.sign * angle

    def world_from_handle(self, angle: float) -> tuple[list[float], list[float]]:
        """(position, quaternion xyzw) of the grasp frame on the handle at a door angle (world/door.rs: same formula)."""
        pos = self.world_point(angle, self.hinge_from_handle_position())
        yaw = self.closed_yaw_rad + self.sign * angle
        m = self.hinge_from_handle_rotation()
        c, s = math.cos(yaw), math.sin(yaw)
        rz = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        r = [[sum(rz[i][k] * m[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
        return pos, _quat_from_rows(r)

    def world_point(self, angle: float, p_hinge: list[float]) -> list[float]:
        (hx, hy, _), yaw = self.world_from_hinge(angle)
        c, s = math.cos(yaw), math.sin(yaw)
        return [hx + c * p_hinge[0] - s * p_hinge[1], hy + s * p_hinge[0] + c * p_hinge[1], p_hinge[2]]


def _quat_from_rows(m) -> list[float]:
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        return [(m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s, 0.25 * s]
    if m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        s = math.sqrt(1.0 + m[0][0] - m[1][1] - m[2][2]) * 2
        return [0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s, (m[2][1] - m[1][2]) / s]
    if m[1][1] > m[2][2]:
        s = math.sqrt(1.0 + m[1][1] - m[0][0] - m[2][2]) * 2
        return [(m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s, (m[0][2] - m[2][0]) / s]
    s = math.sqrt(1.0 + m[2][2] - m[0][0] - m[1][1]) * 2
    return [(m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s, (m[1][0] - m[0][1]) / s]


@dataclass
class World:
    path: Path
    name: str
    description: str
    floor_friction: float
    start_xy: list[float]
    start_yaw: float
    boxes: list[dict] = field(default_factory=list)
    cylinders: list[dict] = field(default_factory=list)
    door: Door | None = None

    def joints(self) -> list[dict]:
        if self.door is None:
            return []
        lo, hi = self.door.angle_limits_rad
        return [{"name": DOOR_HINGE, "lower": lo, "upper": hi}]

    def describe(self) -> dict:
        return {
            "name": self.name,
            "path": str(self.path),
            "description": self.description,
            "joints": self.joints(),
            "objects": [b["name"] for b in self.boxes] + [c["name"] for c in self.cylinders]
            + (["door/wall", "door/leaf", "door/handle"] if self.door else []),
        }


def load_world(path: str | Path) -> World:
    path = Path(path).resolve()
    try:
        data = tomllib.loads(path.read_text())
    except OSError as e:
        raise ConfigError(f"failed to read world file '{path}': {e.strerror}") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"world file '{path}' is not valid TOML: {e}") from e
    c = _Checker(path)
    top = c.table(data, _TOP, "")
    if top["format"] != WORLD_FORMAT:
        raise c.err("format", f"must be {WORLD_FORMAT}, got {top['format']}")
    if not top["name"].strip():
        raise c.err("name", "must not be empty")
    floor = c.table(top["floor"], _FLOOR, "floor.") if top["floor"] is not None else {"friction": 0.9}
    start = c.table(top["robot_start"], _START, "robot_start.") if top["robot_start"] is not None else None
    boxes = []
    for i, b in enumerate(top["boxes"]):
        if not isinstance(b, dict):
            raise c.err(f"boxes[{i}]", "must be a table")
        boxes.append(c.table(b, _BOX, f"boxes[{i}]."))
    cyls = []
    for i, b in enumerate(top["cylinders"]):
        if not isinstance(b, dict):
            raise c.err(f"cylinders[{i}]", "must be a table")
        cyls.append(c.table(b, _CYL, f"cylinders[{i}]."))
    door = None
    if top["door"] is not None:
        d = c.table(top["door"], _DOOR, "door.")
        if d["opens"] not in ("ccw", "cw"):
            raise c.err("door.opens", f"must be \"ccw\" or \"cw\", got \"{d['opens']}\"")
        door = Door(**d)
        lo, hi = door.angle_limits_rad
        if not (lo <= 0.0 < hi <= math.pi):
            raise c.err("door.angle_limits_rad", f"must satisfy lower <= 0 < upper <= pi, got [{lo}, {hi}]")
        if not lo <= door.initial_angle_rad <= hi:
            raise c.err("door.initial_angle_rad",
                        f"must lie within angle_limits_rad [{lo}, {hi}], got {door.initial_angle_rad}")
        if door.handle_offset_m + door.handle_radius_m >= door.width_m:
            raise c.err("door.handle_offset_m", f"puts the handle off the leaf (width {door.width_m} m)")
        if door.handle_standoff_m <= door.handle_radius_m:
            raise c.err("door.handle_standoff_m", "must exceed handle_radius_m (the bar would cut the leaf)")
        top_edge = door.floor_clearance_m + door.height_m
        if (door.handle_height_m - 0.5 * door.handle_length_m <= door.floor_clearance_m
                or door.handle_height_m + 0.5 * door.handle_length_m >= top_edge):
            raise c.err("door.handle_height_m", "puts the handle bar beyond the leaf's top or bottom edge")
        if door.thickness_m > door.wall_thickness_m:
            raise c.err("door.thickness_m", "must not exceed wall_thickness_m")
        if door.wall_height_m < top_edge:
            raise c.err("door.wall_height_m", "must be at least the leaf's top edge (height_m + floor_clearance_m)")
    return World(
        path=path,
        name=top["name"],
        description=top["description"],
        floor_friction=floor["friction"],
        start_xy=start["xy_m"] if start else [0.0, 0.0],
        start_yaw=start["yaw_rad"] if start else 0.0,
        boxes=boxes,
        cylinders=cyls,
        door=door,
    )
