//! The world file format (sim/worlds/*.toml, `format = 1`): its serde schema, which refuses unknown
//! keys, and the validation that turns it into a `World`, naming the file and field of the first error.
use std::path::Path;

use nalgebra::{Vector2, Vector3};
use serde::Deserialize;

use super::{
    BoxObject, CylinderObject, Door, Floor, Perturb, RobotStart, Swing, World, WorldError,
};

/// The world file format this code reads.
pub const WORLD_FORMAT: u32 = 1;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawWorld {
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
    /// checked against the rest by `Perturb::parse`
    perturb: Option<toml::Table>,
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

/// The largest length or size a world file may give, m.
const MAX_LENGTH_M: f64 = 50.0;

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
    /// A length or size, m: > 0 and at most `MAX_LENGTH_M` (a value in cm or mm is caught here).
    fn length(&self, field: &str, v: f64) -> Result<f64, WorldError> {
        let v = self.positive(field, v)?;
        if v <= MAX_LENGTH_M {
            Ok(v)
        } else {
            Err(self.err(
                field,
                format!("must be at most {MAX_LENGTH_M} m, got {v}: the world file is in metres"),
            ))
        }
    }
    /// An angle, rad: within one turn either way (a value in degrees is caught here).
    fn angle(&self, field: &str, v: f64) -> Result<f64, WorldError> {
        let v = self.finite(field, v)?;
        if v.abs() <= std::f64::consts::TAU + 1e-9 {
            Ok(v)
        } else {
            Err(self.err(
                field,
                format!(
                    "must be an angle in radians within one turn (+-6.283), got {v}: if that is \
                     degrees, it is {:.4} rad",
                    v.to_radians()
                ),
            ))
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
    pub(super) fn validate(self, path: &Path) -> Result<World, WorldError> {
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
                yaw_rad: c.angle("robot_start.yaw_rad", s.yaw_rad)?,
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
                size[j] = c.length(&format!("{}[{j}]", f("size_m")), *s)?;
            }
            boxes.push(BoxObject {
                name: c.name(&f("name"), &b.name, &mut taken)?,
                center_xy_m: c.xy(&f("center_xy_m"), b.center_xy_m)?,
                yaw_rad: c.angle(&f("yaw_rad"), b.yaw_rad)?,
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
                radius_m: c.length(&f("radius_m"), y.radius_m)?,
                height_m: c.length(&f("height_m"), y.height_m)?,
                color_rgba: c.color(&f("color_rgba"), y.color_rgba)?,
            });
        }
        let door = match self.door {
            Some(d) => Some(d.validate(&c)?),
            None => None,
        };
        let mut world = World {
            name: self.name,
            description: self.description,
            path: path.to_path_buf(),
            floor,
            robot_start,
            boxes,
            cylinders,
            door,
            perturb: Perturb::default(),
        };
        if let Some(table) = &self.perturb {
            world.perturb = Perturb::parse(table, &world, path)?;
        }
        Ok(world)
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
            closed_yaw_rad: c.angle("door.closed_yaw_rad", self.closed_yaw_rad)?,
            opens,
            width_m: c.length("door.width_m", self.width_m)?,
            gap_m: c.non_negative("door.gap_m", self.gap_m)?,
            thickness_m: c.length("door.thickness_m", self.thickness_m)?,
            height_m: c.length("door.height_m", self.height_m)?,
            floor_clearance_m: c.non_negative("door.floor_clearance_m", self.floor_clearance_m)?,
            leaf_mass_kg: c.positive("door.leaf_mass_kg", self.leaf_mass_kg)?,
            angle_limits_rad: [
                c.angle("door.angle_limits_rad[0]", self.angle_limits_rad[0])?,
                c.angle("door.angle_limits_rad[1]", self.angle_limits_rad[1])?,
            ],
            initial_angle_rad: c.angle("door.initial_angle_rad", self.initial_angle_rad)?,
            closer_stiffness_nm_per_rad: c.non_negative(
                "door.closer_stiffness_nm_per_rad",
                self.closer_stiffness_nm_per_rad,
            )?,
            closer_damping_nms_per_rad: c.non_negative(
                "door.closer_damping_nms_per_rad",
                self.closer_damping_nms_per_rad,
            )?,
            hinge_friction_nm: c.non_negative("door.hinge_friction_nm", self.hinge_friction_nm)?,
            handle_height_m: c.length("door.handle_height_m", self.handle_height_m)?,
            handle_offset_m: c.length("door.handle_offset_m", self.handle_offset_m)?,
            handle_standoff_m: c.length("door.handle_standoff_m", self.handle_standoff_m)?,
            handle_radius_m: c.length("door.handle_radius_m", self.handle_radius_m)?,
            handle_length_m: c.length("door.handle_length_m", self.handle_length_m)?,
            grasp_tolerance_m: c.length("door.grasp_tolerance_m", self.grasp_tolerance_m)?,
            wall_thickness_m: c.length("door.wall_thickness_m", self.wall_thickness_m)?,
            wall_height_m: c.length("door.wall_height_m", self.wall_height_m)?,
            wall_extent_m: [
                c.length("door.wall_extent_m[0]", self.wall_extent_m[0])?,
                c.length("door.wall_extent_m[1]", self.wall_extent_m[1])?,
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
    use super::super::tests::{door_text, err_of};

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
}
