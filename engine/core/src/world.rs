//! World files (sim/worlds/*.toml): the static objects and the self-closing door the robot works in.
//! The same file is read by the pybullet server (sim/wbmpc_sim/world.py builds the bodies from it) and here, where it
//! gives named frames (`door/handle`, `door/hinge`, ...) and the floor-plane footprint the distance field is built
//! from, both as functions of the world's joint angles. The geometry formulas mirror world.py exactly.
use std::fmt;
use std::path::{Path, PathBuf};

use nalgebra::{
    Isometry3, Matrix3, Point2, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3,
};
use serde::Deserialize;

/// The world file format this code reads.
pub const WORLD_FORMAT: u32 = 1;
/// Name of the door's hinge joint, as reported by the simulator.
pub const DOOR_HINGE: &str = "door/hinge";

/// Why a world file could not be used. The message names the file and, when known, the field.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WorldError {
    #[error("failed to read world file '{path}': {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("world file '{path}' is not valid: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("world file '{path}': field '{field}' {message}")]
    Invalid {
        path: PathBuf,
        field: String,
        message: String,
    },
}

/// Joint angles of world objects by name, e.g. ("door/hinge", 0.5). A joint not listed is at its rest angle (0).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WorldJoints {
    angles: Vec<(String, f64)>,
}

impl WorldJoints {
    pub fn new() -> Self {
        Self::default()
    }
    /// Build from (name, angle) pairs as the simulator reports them.
    pub fn from_pairs(pairs: &[(String, f64)]) -> Self {
        Self {
            angles: pairs.to_vec(),
        }
    }
    /// Set (or add) one joint angle, rad.
    pub fn set(&mut self, name: &str, angle_rad: f64) {
        match self.angles.iter_mut().find(|(n, _)| n == name) {
            Some((_, a)) => *a = angle_rad,
            None => self.angles.push((name.to_string(), angle_rad)),
        }
    }
    /// Update the angles in place from the simulator's pairs (no allocation once every name is known).
    pub fn update_from(&mut self, pairs: &[(String, f64)]) {
        for (name, angle) in pairs {
            self.set(name, *angle);
        }
    }
    pub fn get(&self, name: &str) -> Option<f64> {
        self.angles.iter().find(|(n, _)| n == name).map(|(_, a)| *a)
    }
    pub fn as_slice(&self) -> &[(String, f64)] {
        &self.angles
    }
    /// The angle of `name`, or 0 (rest) when not listed.
    fn angle(&self, name: &str) -> f64 {
        self.get(name).unwrap_or(0.0)
    }
}

impl From<&[(String, f64)]> for WorldJoints {
    fn from(pairs: &[(String, f64)]) -> Self {
        Self::from_pairs(pairs)
    }
}

/// A floor-plane footprint (world frame, m). `Box` is a rectangle, `Segment` a capsule (points within `radius` of
/// the segment a-b).
#[derive(Clone, Debug, PartialEq)]
pub enum Shape2 {
    Circle {
        center: Point2<f64>,
        radius: f64,
    },
    Box {
        center: Point2<f64>,
        half_extents: Vector2<f64>,
        yaw: f64,
    },
    Segment {
        a: Point2<f64>,
        b: Point2<f64>,
        radius: f64,
    },
}

impl Shape2 {
    /// Signed distance from `p` to the shape (negative inside), m.
    pub fn signed_distance(&self, p: &Point2<f64>) -> f64 {
        match self {
            Shape2::Circle { center, radius } => (p - center).norm() - radius,
            Shape2::Box {
                center,
                half_extents,
                yaw,
            } => {
                let (s, c) = yaw.sin_cos();
                let d = p - center;
                let local = Vector2::new(c * d.x + s * d.y, -s * d.x + c * d.y);
                let q = Vector2::new(
                    local.x.abs() - half_extents.x,
                    local.y.abs() - half_extents.y,
                );
                let outside = Vector2::new(q.x.max(0.0), q.y.max(0.0)).norm();
                outside + q.x.max(q.y).min(0.0)
            }
            Shape2::Segment { a, b, radius } => {
                let ab = b - a;
                let len2 = ab.norm_squared();
                let t = if len2 > 0.0 {
                    ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (p - (a + ab * t)).norm() - radius
            }
        }
    }
}

/// Which way the door swings, seen from above.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Swing {
    /// counter-clockwise: toward +y of the door frame
    Ccw,
    /// clockwise: toward -y of the door frame
    Cw,
}

impl Swing {
    /// +1 for ccw, -1 for cw: the door angle is a rotation of `sign() * angle` about +z.
    pub fn sign(self) -> f64 {
        match self {
            Swing::Ccw => 1.0,
            Swing::Cw => -1.0,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Floor {
    pub friction: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct RobotStart {
    pub xy_m: Vector2<f64>,
    pub yaw_rad: f64,
}

/// A static box standing on the floor.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxObject {
    pub name: String,
    pub center_xy_m: Vector2<f64>,
    pub yaw_rad: f64,
    /// full extents (x, y, z) in the box frame
    pub size_m: Vector3<f64>,
    pub color_rgba: [f64; 4],
}

/// A static vertical cylinder standing on the floor.
#[derive(Clone, Debug, PartialEq)]
pub struct CylinderObject {
    pub name: String,
    pub center_xy_m: Vector2<f64>,
    pub radius_m: f64,
    pub height_m: f64,
    pub color_rgba: [f64; 4],
}

/// The wall with a doorway and its hinged self-closing door (see sim/worlds/door.toml for the geometry).
#[derive(Clone, Debug, PartialEq)]
pub struct Door {
    pub hinge_xy_m: Vector2<f64>,
    pub closed_yaw_rad: f64,
    pub opens: Swing,
    pub width_m: f64,
    pub gap_m: f64,
    pub thickness_m: f64,
    pub height_m: f64,
    pub floor_clearance_m: f64,
    pub leaf_mass_kg: f64,
    pub angle_limits_rad: [f64; 2],
    /// The door angle when the world starts (0 = closed), within `angle_limits_rad`.
    pub initial_angle_rad: f64,
    pub closer_stiffness_nm_per_rad: f64,
    pub closer_damping_nms_per_rad: f64,
    pub hinge_friction_nm: f64,
    pub handle_height_m: f64,
    pub handle_offset_m: f64,
    pub handle_standoff_m: f64,
    pub handle_radius_m: f64,
    pub handle_length_m: f64,
    pub grasp_tolerance_m: f64,
    pub wall_thickness_m: f64,
    pub wall_height_m: f64,
    pub wall_extent_m: [f64; 2],
    pub color_rgba: [f64; 4],
    pub wall_color_rgba: [f64; 4],
}

impl Door {
    /// Width of the gap in the wall, m.
    pub fn doorway_width_m(&self) -> f64 {
        self.width_m + 2.0 * self.gap_m
    }

    /// The door frame F: on the hinge axis at floor height, x along the closed leaf, z up.
    pub fn world_from_frame(&self) -> Isometry3<f64> {
        planar(self.hinge_xy_m, self.closed_yaw_rad)
    }

    /// F rotated about the hinge axis by the door angle (x along the leaf).
    pub fn world_from_hinge(&self, angle_rad: f64) -> Isometry3<f64> {
        self.world_from_frame() * rot_z(self.opens.sign() * angle_rad)
    }

    /// Centre of the leaf box, axes of the hinge frame.
    pub fn world_from_leaf(&self, angle_rad: f64) -> Isometry3<f64> {
        let s = self.opens.sign();
        let hinge_from_leaf = Translation3::new(
            self.gap_m + 0.5 * self.width_m,
            -s * 0.5 * self.thickness_m,
            self.floor_clearance_m + 0.5 * self.height_m,
        );
        self.world_from_hinge(angle_rad)
            * Isometry3::from_parts(hinge_from_leaf, UnitQuaternion::identity())
    }

    /// The handle's position in the hinge frame (bar axis, at handle height).
    pub fn hinge_from_handle_position(&self) -> Vector3<f64> {
        let s = self.opens.sign();
        Vector3::new(
            self.gap_m + self.width_m - self.handle_offset_m,
            s * self.handle_standoff_m,
            self.handle_height_m,
        )
    }

    /// The grasp frame on the handle: z points at the leaf, x up along the bar, y along the leaf.
    pub fn world_from_handle(&self, angle_rad: f64) -> Isometry3<f64> {
        let s = self.opens.sign();
        // columns: x_h = z_leaf, y_h = -s x_leaf, z_h = -s y_leaf (a proper rotation for both signs)
        let m = Matrix3::new(0.0, -s, 0.0, 0.0, 0.0, -s, 1.0, 0.0, 0.0);
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
        let hinge_from_handle = Isometry3::from_parts(
            Translation3::from(self.hinge_from_handle_position()),
            rotation,
        );
        self.world_from_hinge(angle_rad) * hinge_from_handle
    }

    /// Centre of the doorway on the hinge-axis plane at floor height, axes of F.
    pub fn world_from_doorway(&self) -> Isometry3<f64> {
        self.world_from_frame()
            * Isometry3::from_parts(
                Translation3::new(0.5 * self.doorway_width_m(), 0.0, 0.0),
                UnitQuaternion::identity(),
            )
    }

    /// The leaf's inertia about the hinge axis (leaf box only), kg m^2.
    pub fn leaf_inertia_about_hinge(&self) -> f64 {
        let (w, t) = (self.width_m, self.thickness_m);
        let d2 = (self.gap_m + 0.5 * w).powi(2) + (0.5 * t).powi(2);
        self.leaf_mass_kg * ((w * w + t * t) / 12.0 + d2)
    }

    /// Closer damping over critical damping 2 sqrt(k I) (leaf box only).
    pub fn damping_ratio(&self) -> f64 {
        let k = self.closer_stiffness_nm_per_rad;
        if k <= 0.0 {
            return f64::INFINITY;
        }
        self.closer_damping_nms_per_rad / (2.0 * (k * self.leaf_inertia_about_hinge()).sqrt())
    }

    fn push_shapes(&self, angle_rad: f64, out: &mut Vec<Shape2>) {
        let s = self.opens.sign();
        let frame = self.world_from_frame();
        let yaw_f = self.closed_yaw_rad;
        let wt = self.wall_thickness_m;
        let [e0, e1] = self.wall_extent_m;
        let d = self.doorway_width_m();
        // wall on the non-swing side of the hinge-axis plane, on both sides of the doorway
        let wall_hinge_side = frame * nalgebra::Point3::new(-0.5 * e0, -s * 0.5 * wt, 0.0);
        out.push(Shape2::Box {
            center: Point2::new(wall_hinge_side.x, wall_hinge_side.y),
            half_extents: Vector2::new(0.5 * e0, 0.5 * wt),
            yaw: yaw_f,
        });
        let wall_latch_side = frame * nalgebra::Point3::new(d + 0.5 * e1, -s * 0.5 * wt, 0.0);
        out.push(Shape2::Box {
            center: Point2::new(wall_latch_side.x, wall_latch_side.y),
            half_extents: Vector2::new(0.5 * e1, 0.5 * wt),
            yaw: yaw_f,
        });
        // the leaf at its angle
        let leaf = self.world_from_leaf(angle_rad);
        out.push(Shape2::Box {
            center: Point2::new(leaf.translation.x, leaf.translation.y),
            half_extents: Vector2::new(0.5 * self.width_m, 0.5 * self.thickness_m),
            yaw: yaw_f + s * angle_rad,
        });
        // the handle bar and its standoffs (between the leaf face and the bar axis)
        let hinge = self.world_from_hinge(angle_rad);
        let h = self.hinge_from_handle_position();
        let bar = hinge * nalgebra::Point3::new(h.x, h.y, 0.0);
        out.push(Shape2::Circle {
            center: Point2::new(bar.x, bar.y),
            radius: self.handle_radius_m,
        });
        let standoff = hinge * nalgebra::Point3::new(h.x, 0.5 * h.y, 0.0);
        out.push(Shape2::Box {
            center: Point2::new(standoff.x, standoff.y),
            half_extents: Vector2::new(self.handle_radius_m, 0.5 * self.handle_standoff_m),
            yaw: yaw_f + s * angle_rad,
        });
    }
}

/// A loaded, validated world file.
#[derive(Clone, Debug, PartialEq)]
pub struct World {
    pub name: String,
    pub description: String,
    pub path: PathBuf,
    pub floor: Floor,
    pub robot_start: RobotStart,
    pub boxes: Vec<BoxObject>,
    pub cylinders: Vec<CylinderObject>,
    pub door: Option<Door>,
}

impl World {
    /// Read and validate a world file.
    pub fn load(path: impl AsRef<Path>) -> Result<World, WorldError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Resolve `--world NAME|PATH`: a path to a .toml file, or a name looked up as `<worlds_dir>/<NAME>.toml`.
    pub fn resolve(name_or_path: &str, worlds_dir: &Path) -> Result<World, WorldError> {
        let p = Path::new(name_or_path);
        if p.extension().is_some_and(|e| e == "toml") || p.components().count() > 1 {
            return Self::load(p);
        }
        let candidate = worlds_dir.join(format!("{name_or_path}.toml"));
        if !candidate.is_file() {
            let mut known: Vec<String> = std::fs::read_dir(worlds_dir)
                .map(|rd| {
                    rd.filter_map(|e| e.ok())
                        .filter_map(|e| {
                            e.file_name()
                                .to_str()
                                .and_then(|n| n.strip_suffix(".toml"))
                                .map(String::from)
                        })
                        .collect()
                })
                .unwrap_or_default();
            known.sort();
            return Err(WorldError::Io {
                path: candidate,
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!(
                        "no world named '{name_or_path}' (known: {})",
                        known.join(", ")
                    ),
                ),
            });
        }
        Self::load(candidate)
    }

    /// Parse and validate world TOML; `path` is used in messages and as `World::path`.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<World, WorldError> {
        let raw: RawWorld = toml::from_str(text).map_err(|e| WorldError::Parse {
            path: path.to_path_buf(),
            message: e.to_string().trim().to_string(),
        })?;
        raw.validate(path)
    }

    /// Names of the world's joints (e.g. "door/hinge").
    pub fn joint_names(&self) -> Vec<&'static str> {
        if self.door.is_some() {
            vec![DOOR_HINGE]
        } else {
            Vec::new()
        }
    }

    /// Every world joint at its angle when the world starts (the door at `initial_angle_rad`): what the
    /// simulators start from and what a behaviour's `frame(...)` sees at compile time.
    pub fn initial_joints(&self) -> WorldJoints {
        let mut j = WorldJoints::new();
        if let Some(d) = &self.door {
            j.set(DOOR_HINGE, d.initial_angle_rad);
        }
        j
    }

    /// Position limits of a world joint, rad.
    pub fn joint_limits(&self, name: &str) -> Option<[f64; 2]> {
        match (name, &self.door) {
            (DOOR_HINGE, Some(door)) => Some(door.angle_limits_rad),
            _ => None,
        }
    }

    /// Names `frame` answers.
    pub fn frame_names(&self) -> Vec<String> {
        let mut names = Vec::new();
        if self.door.is_some() {
            for f in [
                "door/frame",
                "door/hinge",
                "door/leaf",
                "door/handle",
                "door/doorway",
            ] {
                names.push(f.to_string());
            }
        }
        names.extend(self.boxes.iter().map(|b| b.name.clone()));
        names.extend(self.cylinders.iter().map(|c| c.name.clone()));
        names.push("robot_start".to_string());
        names
    }

    /// A named frame at the given world joint angles: `door/frame`, `door/hinge` (on the hinge axis at floor
    /// height, x along the leaf), `door/leaf`, `door/handle` (grasp point), `door/doorway`, `robot_start`, or the
    /// name of a box or cylinder (its footprint centre at floor height). None for an unknown name.
    pub fn frame(&self, name: &str, joints: &WorldJoints) -> Option<Isometry3<f64>> {
        if let Some(door) = &self.door {
            let angle = joints.angle(DOOR_HINGE);
            match name {
                "door/frame" => return Some(door.world_from_frame()),
                "door/hinge" => return Some(door.world_from_hinge(angle)),
                "door/leaf" => return Some(door.world_from_leaf(angle)),
                "door/handle" => return Some(door.world_from_handle(angle)),
                "door/doorway" => return Some(door.world_from_doorway()),
                _ => {}
            }
        }
        if name == "robot_start" {
            return Some(planar(self.robot_start.xy_m, self.robot_start.yaw_rad));
        }
        if let Some(b) = self.boxes.iter().find(|b| b.name == name) {
            return Some(planar(b.center_xy_m, b.yaw_rad));
        }
        self.cylinders
            .iter()
            .find(|c| c.name == name)
            .map(|c| planar(c.center_xy_m, 0.0))
    }

    /// The floor-plane footprint of every obstacle at the given joint angles: boxes, cylinders, the wall on both
    /// sides of the doorway, the door leaf at its angle and its handle.
    pub fn shapes_2d(&self, joints: &WorldJoints) -> Vec<Shape2> {
        let mut out = Vec::new();
        self.shapes_2d_into(joints, &mut out);
        out
    }

    /// The object each shape of `shapes_2d_into` belongs to, index by index (the count does not depend on the
    /// joints): a box's or cylinder's name, `door/wall` (both wall pieces), `door/leaf`, `door/handle` (bar and
    /// standoff). Behaviours name these to switch obstacles off in a stage.
    pub fn shape_names(&self) -> Vec<String> {
        let mut names: Vec<String> = self.boxes.iter().map(|b| b.name.clone()).collect();
        names.extend(self.cylinders.iter().map(|c| c.name.clone()));
        if self.door.is_some() {
            // the order of Door::push_shapes
            for n in [
                "door/wall",
                "door/wall",
                "door/leaf",
                "door/handle",
                "door/handle",
            ] {
                names.push(n.to_string());
            }
        }
        names
    }

    /// `shapes_2d` into a reused buffer (cleared first).
    pub fn shapes_2d_into(&self, joints: &WorldJoints, out: &mut Vec<Shape2>) {
        out.clear();
        for b in &self.boxes {
            out.push(Shape2::Box {
                center: Point2::from(b.center_xy_m),
                half_extents: Vector2::new(0.5 * b.size_m.x, 0.5 * b.size_m.y),
                yaw: b.yaw_rad,
            });
        }
        for c in &self.cylinders {
            out.push(Shape2::Circle {
                center: Point2::from(c.center_xy_m),
                radius: c.radius_m,
            });
        }
        if let Some(door) = &self.door {
            door.push_shapes(joints.angle(DOOR_HINGE), out);
        }
    }

    /// Signed distance from a floor point to the nearest obstacle (f64::INFINITY in an empty world), m.
    pub fn distance_2d(&self, p: &Point2<f64>, joints: &WorldJoints) -> f64 {
        self.shapes_2d(joints)
            .iter()
            .map(|s| s.signed_distance(p))
            .fold(f64::INFINITY, f64::min)
    }
}

impl fmt::Display for World {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "world '{}' ({}): {} boxes, {} cylinders{}",
            self.name,
            self.path.display(),
            self.boxes.len(),
            self.cylinders.len(),
            if self.door.is_some() { ", a door" } else { "" }
        )
    }
}

fn rot_z(angle: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle),
    )
}

fn planar(xy: Vector2<f64>, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xy.x, xy.y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

// ---- the file format (serde) and its validation ----

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWorld {
    format: u32,
    name: String,
    #[serde(default)]
    description: String,
    floor: Option<RawFloor>,
    robot_start: Option<RawStart>,
    #[serde(default)]
    boxes: Vec<RawBox>,
    #[serde(default)]
    cylinders: Vec<RawCylinder>,
    door: Option<RawDoor>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFloor {
    friction: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStart {
    xy_m: [f64; 2],
    #[serde(default)]
    yaw_rad: f64,
}

const GREY: [f64; 4] = [0.7, 0.7, 0.7, 1.0];
fn grey() -> [f64; 4] {
    GREY
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    name: String,
    center_xy_m: [f64; 2],
    #[serde(default)]
    yaw_rad: f64,
    size_m: [f64; 3],
    #[serde(default = "grey")]
    color_rgba: [f64; 4],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCylinder {
    name: String,
    center_xy_m: [f64; 2],
    radius_m: f64,
    height_m: f64,
    #[serde(default = "grey")]
    color_rgba: [f64; 4],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDoor {
    hinge_xy_m: [f64; 2],
    closed_yaw_rad: f64,
    opens: String,
    width_m: f64,
    gap_m: f64,
    thickness_m: f64,
    height_m: f64,
    floor_clearance_m: f64,
    leaf_mass_kg: f64,
    angle_limits_rad: [f64; 2],
    #[serde(default)]
    initial_angle_rad: f64,
    closer_stiffness_nm_per_rad: f64,
    closer_damping_nms_per_rad: f64,
    #[serde(default)]
    hinge_friction_nm: f64,
    handle_height_m: f64,
    handle_offset_m: f64,
    handle_standoff_m: f64,
    handle_radius_m: f64,
    handle_length_m: f64,
    grasp_tolerance_m: f64,
    wall_thickness_m: f64,
    wall_height_m: f64,
    wall_extent_m: [f64; 2],
    #[serde(default = "grey")]
    color_rgba: [f64; 4],
    #[serde(default = "grey")]
    wall_color_rgba: [f64; 4],
}

/// Collects the first validation error with its field path.
struct Check<'a> {
    path: &'a Path,
}

impl Check<'_> {
    fn err(&self, field: &str, message: impl Into<String>) -> WorldError {
        WorldError::Invalid {
            path: self.path.to_path_buf(),
            field: field.to_string(),
            message: message.into(),
        }
    }
    fn finite(&self, field: &str, v: f64) -> Result<f64, WorldError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(field, format!("must be a finite number, got {v}")))
        }
    }
    fn positive(&self, field: &str, v: f64) -> Result<f64, WorldError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, format!("must be > 0, got {v}")))
        }
    }
    fn non_negative(&self, field: &str, v: f64) -> Result<f64, WorldError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, format!("must be >= 0, got {v}")))
        }
    }
    fn xy(&self, field: &str, v: [f64; 2]) -> Result<Vector2<f64>, WorldError> {
        if v.iter().all(|x| x.is_finite()) {
            Ok(Vector2::new(v[0], v[1]))
        } else {
            Err(self.err(field, format!("must hold finite numbers, got {v:?}")))
        }
    }
    fn color(&self, field: &str, v: [f64; 4]) -> Result<[f64; 4], WorldError> {
        if v.iter().all(|c| (0.0..=1.0).contains(c)) {
            Ok(v)
        } else {
            Err(self.err(field, format!("must hold 4 numbers in [0, 1], got {v:?}")))
        }
    }
    fn name(&self, field: &str, v: &str, taken: &mut Vec<String>) -> Result<String, WorldError> {
        let ok = !v.is_empty()
            && v.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !ok {
            return Err(self.err(
                field,
                format!("must be a non-empty name of letters, digits, '_' or '-', got '{v}'"),
            ));
        }
        if ["floor", "door", "robot", "robot_start"].contains(&v) || taken.iter().any(|t| t == v) {
            return Err(self.err(field, format!("name '{v}' is reserved or already used")));
        }
        taken.push(v.to_string());
        Ok(v.to_string())
    }
}

impl RawWorld {
    fn validate(self, path: &Path) -> Result<World, WorldError> {
        let c = Check { path };
        if self.format != WORLD_FORMAT {
            return Err(c.err(
                "format",
                format!("must be {WORLD_FORMAT}, got {}", self.format),
            ));
        }
        if self.name.trim().is_empty() {
            return Err(c.err("name", "must not be empty"));
        }
        let floor = match self.floor {
            Some(f) => Floor {
                friction: c.non_negative("floor.friction", f.friction)?,
            },
            None => Floor { friction: 0.9 },
        };
        let robot_start = match self.robot_start {
            Some(s) => RobotStart {
                xy_m: c.xy("robot_start.xy_m", s.xy_m)?,
                yaw_rad: c.finite("robot_start.yaw_rad", s.yaw_rad)?,
            },
            None => RobotStart {
                xy_m: Vector2::zeros(),
                yaw_rad: 0.0,
            },
        };
        let mut taken = Vec::new();
        let mut boxes = Vec::with_capacity(self.boxes.len());
        for (i, b) in self.boxes.into_iter().enumerate() {
            let f = |k: &str| format!("boxes[{i}].{k}");
            let mut size = Vector3::zeros();
            for (j, s) in b.size_m.iter().enumerate() {
                size[j] = c.positive(&format!("{}[{j}]", f("size_m")), *s)?;
            }
            boxes.push(BoxObject {
                name: c.name(&f("name"), &b.name, &mut taken)?,
                center_xy_m: c.xy(&f("center_xy_m"), b.center_xy_m)?,
                yaw_rad: c.finite(&f("yaw_rad"), b.yaw_rad)?,
                size_m: size,
                color_rgba: c.color(&f("color_rgba"), b.color_rgba)?,
            });
        }
        let mut cylinders = Vec::with_capacity(self.cylinders.len());
        for (i, y) in self.cylinders.into_iter().enumerate() {
            let f = |k: &str| format!("cylinders[{i}].{k}");
            cylinders.push(CylinderObject {
                name: c.name(&f("name"), &y.name, &mut taken)?,
                center_xy_m: c.xy(&f("center_xy_m"), y.center_xy_m)?,
                radius_m: c.positive(&f("radius_m"), y.radius_m)?,
                height_m: c.positive(&f("height_m"), y.height_m)?,
                color_rgba: c.color(&f("color_rgba"), y.color_rgba)?,
            });
        }
        let door = match self.door {
            Some(d) => Some(d.validate(&c)?),
            None => None,
        };
        Ok(World {
            name: self.name,
            description: self.description,
            path: path.to_path_buf(),
            floor,
            robot_start,
            boxes,
            cylinders,
            door,
        })
    }
}

impl RawDoor {
    fn validate(self, c: &Check<'_>) -> Result<Door, WorldError> {
        let opens = match self.opens.as_str() {
            "ccw" => Swing::Ccw,
            "cw" => Swing::Cw,
            other => {
                return Err(c.err(
                    "door.opens",
                    format!("must be \"ccw\" or \"cw\", got \"{other}\""),
                ))
            }
        };
        let d = Door {
            hinge_xy_m: c.xy("door.hinge_xy_m", self.hinge_xy_m)?,
            closed_yaw_rad: c.finite("door.closed_yaw_rad", self.closed_yaw_rad)?,
            opens,
            width_m: c.positive("door.width_m", self.width_m)?,
            gap_m: c.non_negative("door.gap_m", self.gap_m)?,
            thickness_m: c.positive("door.thickness_m", self.thickness_m)?,
            height_m: c.positive("door.height_m", self.height_m)?,
            floor_clearance_m: c.non_negative("door.floor_clearance_m", self.floor_clearance_m)?,
            leaf_mass_kg: c.positive("door.leaf_mass_kg", self.leaf_mass_kg)?,
            angle_limits_rad: [
                c.finite("door.angle_limits_rad[0]", self.angle_limits_rad[0])?,
                c.finite("door.angle_limits_rad[1]", self.angle_limits_rad[1])?,
            ],
            initial_angle_rad: c.finite("door.initial_angle_rad", self.initial_angle_rad)?,
            closer_stiffness_nm_per_rad: c.non_negative(
                "door.closer_stiffness_nm_per_rad",
                self.closer_stiffness_nm_per_rad,
            )?,
            closer_damping_nms_per_rad: c.non_negative(
                "door.closer_damping_nms_per_rad",
                self.closer_damping_nms_per_rad,
            )?,
            hinge_friction_nm: c.non_negative("door.hinge_friction_nm", self.hinge_friction_nm)?,
            handle_height_m: c.positive("door.handle_height_m", self.handle_height_m)?,
            handle_offset_m: c.positive("door.handle_offset_m", self.handle_offset_m)?,
            handle_standoff_m: c.positive("door.handle_standoff_m", self.handle_standoff_m)?,
            handle_radius_m: c.positive("door.handle_radius_m", self.handle_radius_m)?,
            handle_length_m: c.positive("door.handle_length_m", self.handle_length_m)?,
            grasp_tolerance_m: c.positive("door.grasp_tolerance_m", self.grasp_tolerance_m)?,
            wall_thickness_m: c.positive("door.wall_thickness_m", self.wall_thickness_m)?,
            wall_height_m: c.positive("door.wall_height_m", self.wall_height_m)?,
            wall_extent_m: [
                c.positive("door.wall_extent_m[0]", self.wall_extent_m[0])?,
                c.positive("door.wall_extent_m[1]", self.wall_extent_m[1])?,
            ],
            color_rgba: c.color("door.color_rgba", self.color_rgba)?,
            wall_color_rgba: c.color("door.wall_color_rgba", self.wall_color_rgba)?,
        };
        let [lo, hi] = d.angle_limits_rad;
        if !(lo <= 0.0 && 0.0 < hi && hi <= std::f64::consts::PI) {
            return Err(c.err(
                "door.angle_limits_rad",
                format!("must satisfy lower <= 0 < upper <= pi, got [{lo}, {hi}]"),
            ));
        }
        if !(lo..=hi).contains(&d.initial_angle_rad) {
            return Err(c.err(
                "door.initial_angle_rad",
                format!(
                    "must lie within angle_limits_rad [{lo}, {hi}], got {}",
                    d.initial_angle_rad
                ),
            ));
        }
        if d.handle_offset_m + d.handle_radius_m >= d.width_m {
            return Err(c.err(
                "door.handle_offset_m",
                format!("puts the handle off the leaf (width {} m)", d.width_m),
            ));
        }
        if d.handle_standoff_m <= d.handle_radius_m {
            return Err(c.err(
                "door.handle_standoff_m",
                "must exceed handle_radius_m (the bar would cut the leaf)",
            ));
        }
        let handle_top = d.handle_height_m + 0.5 * d.handle_length_m;
        let handle_bottom = d.handle_height_m - 0.5 * d.handle_length_m;
        if handle_bottom <= d.floor_clearance_m || handle_top >= d.floor_clearance_m + d.height_m {
            return Err(c.err(
                "door.handle_height_m",
                "puts the handle bar beyond the leaf's top or bottom edge",
            ));
        }
        if d.thickness_m > d.wall_thickness_m {
            return Err(c.err("door.thickness_m", "must not exceed wall_thickness_m"));
        }
        if d.wall_height_m < d.height_m + d.floor_clearance_m {
            return Err(c.err(
                "door.wall_height_m",
                "must be at least the leaf's top edge (height_m + floor_clearance_m)",
            ));
        }
        Ok(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn worlds_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/worlds")
    }

    fn door_world() -> World {
        World::load(worlds_dir().join("door.toml")).expect("door.toml loads")
    }

    fn at(angle: f64) -> WorldJoints {
        let mut j = WorldJoints::new();
        j.set(DOOR_HINGE, angle);
        j
    }

    fn door_text() -> String {
        std::fs::read_to_string(worlds_dir().join("door.toml")).unwrap()
    }

    fn err_of(text: &str) -> String {
        World::from_toml_str(text, Path::new("bad.toml"))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn shipped_worlds_load() {
        for name in ["empty", "obstacles", "door"] {
            let w = World::load(worlds_dir().join(format!("{name}.toml"))).unwrap();
            assert_eq!(w.name, name);
        }
        let obstacles = World::load(worlds_dir().join("obstacles.toml")).unwrap();
        assert_eq!(obstacles.shapes_2d(&WorldJoints::new()).len(), 4);
        assert!(World::load(worlds_dir().join("empty.toml"))
            .unwrap()
            .shapes_2d(&WorldJoints::new())
            .is_empty());
    }

    #[test]
    fn worlds_resolve_by_name_or_path() {
        assert_eq!(World::resolve("door", &worlds_dir()).unwrap().name, "door");
        let by_path = worlds_dir().join("obstacles.toml");
        assert_eq!(
            World::resolve(by_path.to_str().unwrap(), Path::new("/nowhere"))
                .unwrap()
                .name,
            "obstacles"
        );
        let e = World::resolve("kitchen", &worlds_dir())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("kitchen") && e.contains("door") && e.contains("empty"),
            "{e}"
        );
    }

    #[test]
    fn missing_file_names_the_file() {
        let e = World::load("/nonexistent/w.toml").unwrap_err().to_string();
        assert!(e.contains("/nonexistent/w.toml"), "{e}");
    }

    #[test]
    fn unknown_key_is_rejected_with_its_name() {
        let text = door_text().replace("gap_m = 0.005", "gap_m = 0.005\ncolour = 3");
        let e = err_of(&text);
        assert!(e.contains("bad.toml") && e.contains("colour"), "{e}");
        let e = err_of("format = 1\nname = \"x\"\nflor = 1\n");
        assert!(e.contains("flor"), "{e}");
    }

    #[test]
    fn bad_values_name_their_field() {
        let e = err_of(&door_text().replace("width_m = 0.97", "width_m = -0.97"));
        assert!(e.contains("door.width_m") && e.contains("bad.toml"), "{e}");
        let e = err_of(&door_text().replace("opens = \"ccw\"", "opens = \"left\""));
        assert!(e.contains("door.opens"), "{e}");
        let e = err_of(&door_text().replace(
            "angle_limits_rad = [-0.1, 1.9]",
            "angle_limits_rad = [0.5, 1.9]",
        ));
        assert!(e.contains("door.angle_limits_rad"), "{e}");
        let e = err_of(&door_text().replace("format = 1", "format = 2"));
        assert!(e.contains("format"), "{e}");
        let e = err_of("format = 1\nname = \"x\"\n[[boxes]]\nname = \"a\"\ncenter_xy_m = [0, 0]\nsize_m = [1, 0, 1]\n");
        assert!(e.contains("boxes[0].size_m[1]"), "{e}");
        let e = err_of(
            "format = 1\nname = \"x\"\n[[cylinders]]\nname = \"a\"\ncenter_xy_m = [0, 0]\nradius_m = 1\nheight_m = 1\n\
             [[cylinders]]\nname = \"a\"\ncenter_xy_m = [3, 0]\nradius_m = 1\nheight_m = 1\n",
        );
        assert!(e.contains("cylinders[1].name"), "{e}");
        let e = err_of(&door_text().replace("handle_offset_m = 0.09", "handle_offset_m = 0.99"));
        assert!(e.contains("door.handle_offset_m"), "{e}");
    }

    #[test]
    fn initial_door_angle_is_read_validated_and_seen_by_the_frames() {
        const KEY: &str = "initial_angle_rad = 0.0";
        let with = |v: &str| door_text().replace(KEY, &format!("initial_angle_rad = {v}"));
        assert!(door_text().contains(KEY));
        // the shipped door starts closed, and so does a file without the key
        let w = door_world();
        assert_eq!(w.initial_joints().get(DOOR_HINGE), Some(0.0));
        let without =
            World::from_toml_str(&door_text().replace(KEY, ""), Path::new("a.toml")).unwrap();
        assert_eq!(without.door.as_ref().unwrap().initial_angle_rad, 0.0);
        let ajar = World::from_toml_str(&with("0.07"), Path::new("ajar.toml")).unwrap();
        assert_eq!(ajar.door.as_ref().unwrap().initial_angle_rad, 0.07);
        let j = ajar.initial_joints();
        assert_eq!(j.get(DOOR_HINGE), Some(0.07));
        // the start frames are those of the door at its initial angle; door/frame stays the closed hinge frame
        let handle = ajar.frame("door/handle", &j).unwrap();
        let want = w.frame("door/handle", &at(0.07)).unwrap();
        assert!((handle.translation.vector - want.translation.vector).norm() < 1e-12);
        assert_eq!(
            ajar.frame("door/frame", &j),
            w.frame("door/hinge", &at(0.0))
        );
        // a world without a door has no joints to start
        let empty = World::load(worlds_dir().join("empty.toml")).unwrap();
        assert!(empty.initial_joints().as_slice().is_empty());
        // NaN, infinite, outside the hinge limits, or not a number: one message naming the field and file
        for bad in ["nan", "inf", "1.95", "-0.2", "\"ajar\""] {
            let e = err_of(&with(bad));
            assert!(
                e.contains("initial_angle_rad") && e.contains("bad.toml"),
                "{bad}: {e}"
            );
        }
        let e = err_of(&with("1.95"));
        assert!(e.contains("[-0.1, 1.9]") && e.contains("1.95"), "{e}");
        let e = err_of(&with("nan"));
        assert!(e.contains("finite"), "{e}");
    }

    #[test]
    fn hinge_frame_is_on_the_axis_at_floor_and_turns_with_the_door() {
        let w = door_world();
        let closed = w.frame("door/hinge", &at(0.0)).unwrap();
        assert!((closed.translation.vector - Vector3::new(1.5, -0.49, 0.0)).norm() < 1e-12);
        // closed leaf along +y
        assert!((closed.rotation * Vector3::x() - Vector3::y()).norm() < 1e-12);
        let open = w.frame("door/hinge", &at(FRAC_PI_2)).unwrap();
        assert!((open.translation.vector - closed.translation.vector).norm() < 1e-12);
        // opened 90 degrees ccw: the leaf points at -x, toward the robot's start
        assert!((open.rotation * Vector3::x() + Vector3::x()).norm() < 1e-12);
        // missing joint = closed
        assert_eq!(w.frame("door/hinge", &WorldJoints::new()), Some(closed));
        assert!(w.frame("door/nothing", &at(0.0)).is_none());
    }

    #[test]
    fn handle_frame_points_at_the_leaf_and_is_reachable() {
        let w = door_world();
        let d = w.door.as_ref().unwrap();
        for angle in [0.0, 0.4, 1.0, 1.5] {
            let handle = w.frame("door/handle", &at(angle)).unwrap();
            let z = handle.rotation * Vector3::z();
            let x = handle.rotation * Vector3::x();
            assert!((x - Vector3::z()).norm() < 1e-12, "x up");
            assert!(z.z.abs() < 1e-12, "z horizontal");
            // walking standoff along z from the grasp point reaches the leaf face (distance 0 to the leaf box
            // inflated by nothing), and the point itself is standoff away from the leaf
            let p = handle.translation.vector;
            let leaf = &w.shapes_2d(&at(angle))[2];
            let d0 = leaf.signed_distance(&Point2::new(p.x, p.y));
            assert!(
                (d0 - d.handle_standoff_m).abs() < 1e-9,
                "grasp point {d0} m from the leaf"
            );
            let face = p + z * d.handle_standoff_m;
            assert!(leaf.signed_distance(&Point2::new(face.x, face.y)).abs() < 1e-9);
            assert!((p.z - 0.95).abs() < 1e-12);
            // the handle stays at a fixed distance from the hinge axis
            let hinge = w
                .frame("door/hinge", &at(angle))
                .unwrap()
                .translation
                .vector;
            let r = ((p.x - hinge.x).powi(2) + (p.y - hinge.y).powi(2)).sqrt();
            let h = d.hinge_from_handle_position();
            assert!((r - (h.x * h.x + h.y * h.y).sqrt()).abs() < 1e-12);
        }
        // closed: the handle is on the robot's side of the wall (x < 1.5) and EE z would point at +x
        let closed = w.frame("door/handle", &at(0.0)).unwrap();
        assert!(closed.translation.x < 1.5);
        assert!((closed.rotation * Vector3::z() - Vector3::x()).norm() < 1e-12);
    }

    #[test]
    fn leaf_footprint_follows_the_angle_and_never_cuts_the_wall() {
        let w = door_world();
        let d = w.door.as_ref().unwrap();
        let closed = w.shapes_2d(&at(0.0));
        assert_eq!(closed.len(), 5);
        let [lo, hi] = d.angle_limits_rad;
        for i in 0..=40 {
            let angle = lo + (hi - lo) * i as f64 / 40.0;
            let shapes = w.shapes_2d(&at(angle));
            let Shape2::Box {
                center,
                half_extents,
                yaw,
            } = &shapes[2]
            else {
                panic!("leaf is a box")
            };
            assert!((yaw - (d.closed_yaw_rad + angle)).abs() < 1e-12);
            // corners of the leaf must stay out of both wall boxes
            let (s, c) = yaw.sin_cos();
            for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                let local = Vector2::new(sx * half_extents.x, sy * half_extents.y);
                let corner =
                    center + Vector2::new(c * local.x - s * local.y, s * local.x + c * local.y);
                for wall in &shapes[0..2] {
                    assert!(
                        wall.signed_distance(&corner) > -1e-9,
                        "leaf corner in the wall at {angle} rad"
                    );
                }
            }
        }
    }

    #[test]
    fn doorway_fits_the_base_when_open() {
        let w = door_world();
        let d = w.door.as_ref().unwrap();
        assert!((d.doorway_width_m() - 0.98).abs() < 1e-12);
        // door at 90 degrees: the clear width is from the swung leaf to the latch-side end of the wall
        let shapes = w.shapes_2d(&at(FRAC_PI_2));
        let latch_corner = w.frame("door/frame", &at(0.0)).unwrap()
            * nalgebra::Point3::new(d.doorway_width_m(), 0.0, 0.0);
        let free = shapes[2].signed_distance(&Point2::new(latch_corner.x, latch_corner.y));
        assert!(free > 0.6 + 0.2 && free < 1.0, "free width {free} m");
        assert!((free - (0.98 - 0.04)).abs() < 1e-4, "free width {free} m");
        assert!(
            (d.damping_ratio() - 1.0).abs() < 0.15,
            "near-critical closer: zeta = {}",
            d.damping_ratio()
        );
    }

    #[test]
    fn moving_the_door_in_the_file_moves_everything() {
        let w = door_world();
        let text = door_text()
            .replace("hinge_xy_m = [1.5, -0.49]", "hinge_xy_m = [3.5, 1.51]")
            .replace(
                "closed_yaw_rad = 1.5707963267948966",
                "closed_yaw_rad = 0.0",
            );
        let moved = World::from_toml_str(&text, Path::new("moved.toml")).unwrap();
        // the rigid motion that maps the old door frame to the new one maps every frame and shape
        let t = moved.frame("door/frame", &at(0.0)).unwrap()
            * w.frame("door/frame", &at(0.0)).unwrap().inverse();
        for angle in [0.0, 0.7] {
            for f in ["door/hinge", "door/leaf", "door/handle", "door/doorway"] {
                let a = t * w.frame(f, &at(angle)).unwrap();
                let b = moved.frame(f, &at(angle)).unwrap();
                assert!(
                    (a.translation.vector - b.translation.vector).norm() < 1e-9,
                    "{f}"
                );
                assert!(a.rotation.angle_to(&b.rotation) < 1e-9, "{f}");
            }
            let probe = Point2::new(1.2, 0.3);
            let p3 = t * nalgebra::Point3::new(probe.x, probe.y, 0.0);
            let d_old = w.distance_2d(&probe, &at(angle));
            let d_new = moved.distance_2d(&Point2::new(p3.x, p3.y), &at(angle));
            assert!((d_old - d_new).abs() < 1e-9);
        }
    }

    #[test]
    fn clockwise_door_mirrors() {
        let text = door_text().replace("opens = \"ccw\"", "opens = \"cw\"");
        let w = World::from_toml_str(&text, Path::new("cw.toml")).unwrap();
        let hinge = w.frame("door/hinge", &at(0.5)).unwrap();
        // cw from +y: the leaf turns toward +x
        let x = hinge.rotation * Vector3::x();
        assert!(x.x > 0.4 && x.y > 0.0, "{x:?}");
        let handle = w.frame("door/handle", &at(0.0)).unwrap();
        assert!(
            handle.translation.x > 1.5,
            "the handle is on the swing side (+x)"
        );
        assert!((handle.rotation * Vector3::x() - Vector3::z()).norm() < 1e-12);
        let leaf = &w.shapes_2d(&at(0.0))[2];
        let p = handle.translation.vector;
        assert!((leaf.signed_distance(&Point2::new(p.x, p.y)) - 0.065).abs() < 1e-9);
    }

    #[test]
    fn shape_names_match_the_shapes_index_by_index() {
        for name in ["door", "obstacles", "empty"] {
            let w = World::load(worlds_dir().join(format!("{name}.toml"))).unwrap();
            let names = w.shape_names();
            for angle in [0.0, 1.0] {
                assert_eq!(names.len(), w.shapes_2d(&at(angle)).len(), "{name}");
            }
        }
        let w = World::load(worlds_dir().join("door.toml")).unwrap();
        let names = w.shape_names();
        // the leaf is the shape that turns with the hinge
        let (closed, open) = (w.shapes_2d(&at(0.0)), w.shapes_2d(&at(1.0)));
        for (i, n) in names.iter().enumerate() {
            let moved = closed[i] != open[i];
            assert_eq!(
                moved,
                n == "door/leaf" || n == "door/handle",
                "shape {i} ({n})"
            );
        }
    }

    #[test]
    fn shape_distances() {
        let c = Shape2::Circle {
            center: Point2::new(1.0, 0.0),
            radius: 0.5,
        };
        assert!((c.signed_distance(&Point2::new(3.0, 0.0)) - 1.5).abs() < 1e-12);
        let b = Shape2::Box {
            center: Point2::origin(),
            half_extents: Vector2::new(1.0, 0.5),
            yaw: FRAC_PI_2,
        };
        assert!((b.signed_distance(&Point2::new(0.0, 2.0)) - 1.0).abs() < 1e-12);
        assert!((b.signed_distance(&Point2::new(1.0, 0.0)) - 0.5).abs() < 1e-12);
        assert!((b.signed_distance(&Point2::origin()) + 0.5).abs() < 1e-12);
        let s = Shape2::Segment {
            a: Point2::origin(),
            b: Point2::new(2.0, 0.0),
            radius: 0.1,
        };
        assert!((s.signed_distance(&Point2::new(1.0, 1.0)) - 0.9).abs() < 1e-12);
        assert!((s.signed_distance(&Point2::new(3.0, 0.0)) - 0.9).abs() < 1e-12);
    }
}
