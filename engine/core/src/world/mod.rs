//! World files (sim/worlds/*.toml): the static objects and the self-closing door the robot works in.
//! The same file is read by the pybullet server (sim/wbmpc_sim/world.py builds the bodies from it) and here, where it
//! gives named frames (`door/handle`, `door/hinge`, ...) and the floor-plane footprint the distance field is built
//! from, both as functions of the world's joint angles. The geometry formulas mirror world.py exactly.
//!
//! One file per concept: `World` and its objects here, the file schema and its validation in `schema`,
//! the door in `door`, the `[perturb]` ranges and their draws in `perturb`, the joint angles in `joints`, the
//! floor-plane shapes in `shape` (figures), the 3-D solids the collision constraints see in `solids`, the error in
//! `error`.
mod door;
mod error;
mod joints;
mod perturb;
mod schema;
mod shape;
mod solids;

pub use door::{Door, Swing, DOOR_HINGE};
pub use error::WorldError;
pub use joints::WorldJoints;
pub use perturb::{Draw, Field, Perturb, PerturbRange, Perturbation};
pub use schema::WORLD_FORMAT;
pub use shape::Shape2;

use std::fmt;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point2, Translation3, UnitQuaternion, Vector2, Vector3};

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
    /// the `[perturb]` table: what `--seed` varies (empty when the file has none)
    pub perturb: Perturb,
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
        let raw: schema::RawWorld = toml::from_str(text).map_err(|e| WorldError::Parse {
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
        // the order of Door::push_shapes
        self.object_names(&[
            "door/wall",
            "door/wall",
            "door/leaf",
            "door/handle",
            "door/handle",
        ])
    }

    /// The boxes' and cylinders' names, then `door_parts` if the world has a door: the names of the
    /// pieces of `shapes_2d` and `solids`, which cut the door into different pieces.
    pub(crate) fn object_names(&self, door_parts: &[&str]) -> Vec<String> {
        let mut names: Vec<String> = self.boxes.iter().map(|b| b.name.clone()).collect();
        names.extend(self.cylinders.iter().map(|c| c.name.clone()));
        if self.door.is_some() {
            names.extend(door_parts.iter().map(|n| n.to_string()));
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

fn planar(xy: Vector2<f64>, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xy.x, xy.y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(super) fn worlds_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/worlds")
    }

    pub(super) fn door_world() -> World {
        World::load(worlds_dir().join("door.toml")).expect("door.toml loads")
    }

    pub(super) fn at(angle: f64) -> WorldJoints {
        let mut j = WorldJoints::new();
        j.set(DOOR_HINGE, angle);
        j
    }

    pub(super) fn door_text() -> String {
        std::fs::read_to_string(worlds_dir().join("door.toml")).unwrap()
    }

    pub(super) fn err_of(text: &str) -> String {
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

    /// Units a new user got wrong, caught by name: a yaw in degrees, a size in centimetres.
    #[test]
    fn degrees_and_centimetres_are_refused_naming_the_unit() {
        let table = |yaw: &str, size: &str| {
            format!(
                "format = 1\nname = \"t\"\n[[boxes]]\nname = \"table\"\ncenter_xy_m = [1.5, 0.0]\nsize_m = {size}\nyaw_rad = {yaw}\n"
            )
        };
        let ok = World::from_toml_str(&table("1.5708", "[0.6, 1.0, 0.75]"), Path::new("t.toml"));
        assert!(ok.is_ok(), "{ok:?}");
        let e = err_of(&table("90", "[0.6, 1.0, 0.75]"));
        assert!(e.contains("boxes[0].yaw_rad"), "{e}");
        assert!(e.contains("radians") && e.contains("1.5708 rad"), "{e}");
        let e = err_of(&table("0", "[60, 100, 75]"));
        assert!(e.contains("size_m[0]") && e.contains("in metres"), "{e}");
        let e = err_of(&door_text().replace("initial_angle_rad = 0.0", "initial_angle_rad = 400"));
        assert!(
            e.contains("initial_angle_rad") && e.contains("radians"),
            "{e}"
        );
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
}
