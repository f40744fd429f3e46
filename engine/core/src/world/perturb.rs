//! The `[perturb]` table of a world file: for each numeric field it names, a uniform range of offsets
//! added to the field's value, drawn per seed (ChaCha8), so `wbmpc run --seed S` reproduces one
//! perturbed copy of the world on any machine. The draws and the perturbed values are recorded as a
//! `Perturbation` (metrics.json).
//!
//! ```toml
//! [perturb]                                          # offsets [lo, hi], in the field's own units
//! robot_start.xy_m = [[-0.03, 0.03], [-0.03, 0.03]]  # an array field: one range per element
//! door.initial_angle_rad = [0.0, 0.0873]             # a scalar field: one range
//! boxes.crate.center_xy_m = [[-0.1, 0.1], [0, 0]]    # boxes and cylinders by their name
//! ```
//! The offsets are drawn in a fixed order, whatever the order of the lines: robot_start, floor, door,
//! boxes, cylinders (each in file order), and within each the fields in the order of the world file's
//! schema (the lists below); a range with lo = hi gives that offset without a draw.
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use rand::{Rng, SeedableRng};
use serde::Serialize;

use super::{World, WorldError};

/// A section of the world file that holds perturbable fields.
#[derive(Clone, Debug, PartialEq, Eq)]
enum Section {
    RobotStart,
    Floor,
    Door,
    /// a `[[boxes]]` entry, by name
    Box(String),
    /// a `[[cylinders]]` entry, by name
    Cylinder(String),
}

impl Section {
    fn fields(&self) -> &'static [(&'static str, usize)] {
        match self {
            Section::RobotStart => ROBOT_START,
            Section::Floor => FLOOR,
            Section::Door => DOOR,
            Section::Box(_) => BOX,
            Section::Cylinder(_) => CYLINDER,
        }
    }
}

/// The perturbable fields of each section in draw order: (key, elements; 0 for a scalar).
const ROBOT_START: &[(&str, usize)] = &[("xy_m", 2), ("yaw_rad", 0)];
const FLOOR: &[(&str, usize)] = &[("friction", 0)];
const DOOR: &[(&str, usize)] = &[
    ("hinge_xy_m", 2),
    ("closed_yaw_rad", 0),
    ("width_m", 0),
    ("gap_m", 0),
    ("thickness_m", 0),
    ("height_m", 0),
    ("floor_clearance_m", 0),
    ("leaf_mass_kg", 0),
    ("initial_angle_rad", 0),
    ("closer_stiffness_nm_per_rad", 0),
    ("closer_damping_nms_per_rad", 0),
    ("hinge_friction_nm", 0),
    ("handle_height_m", 0),
    ("handle_offset_m", 0),
    ("handle_standoff_m", 0),
    ("handle_radius_m", 0),
    ("handle_length_m", 0),
    ("grasp_tolerance_m", 0),
    ("wall_thickness_m", 0),
    ("wall_height_m", 0),
    ("wall_extent_m", 2),
];
const BOX: &[(&str, usize)] = &[("center_xy_m", 2), ("yaw_rad", 0), ("size_m", 3)];
const CYLINDER: &[(&str, usize)] = &[("center_xy_m", 2), ("radius_m", 0), ("height_m", 0)];

/// Optional fields of the world file and the value they take when absent.
fn default_of(section: &Section, key: &str) -> Option<f64> {
    match (section, key) {
        (Section::RobotStart, _) => Some(0.0),
        (Section::Floor, "friction") => Some(0.9),
        (Section::Door, "initial_angle_rad" | "hinge_friction_nm") => Some(0.0),
        (Section::Box(_), "yaw_rad") => Some(0.0),
        _ => None,
    }
}

/// One number of the world file: `door.hinge_xy_m[0]`, `boxes.crate.yaw_rad`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Field {
    section: Section,
    key: &'static str,
    index: Option<usize>,
}

impl fmt::Display for Field {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.section {
            Section::RobotStart => write!(f, "robot_start.")?,
            Section::Floor => write!(f, "floor.")?,
            Section::Door => write!(f, "door.")?,
            Section::Box(n) => write!(f, "boxes.{n}.")?,
            Section::Cylinder(n) => write!(f, "cylinders.{n}.")?,
        }
        write!(f, "{}", self.key)?;
        if let Some(i) = self.index {
            write!(f, "[{i}]")?;
        }
        Ok(())
    }
}

/// The offset of one field is drawn uniformly from [lo, hi).
#[derive(Clone, Debug, PartialEq)]
pub struct PerturbRange {
    pub field: Field,
    pub lo: f64,
    pub hi: f64,
}

/// A world's `[perturb]` table: its ranges in draw order (empty when the world has none).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Perturb {
    ranges: Vec<PerturbRange>,
}

/// The offsets one seed drew, in draw order.
#[derive(Clone, Debug, PartialEq)]
pub struct Draw {
    /// None when drawn from a caller's stream (`Perturb::draw`)
    pub seed: Option<u64>,
    pub offsets: Vec<(Field, f64)>,
}

/// What a perturbed run records (metrics.json `perturbation`): the seed, the world file written
/// for it, and per field the offset drawn and the value the run used.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Perturbation {
    pub seed: Option<u64>,
    pub world_file: String,
    pub offsets: BTreeMap<String, f64>,
    pub values: BTreeMap<String, f64>,
}

impl Perturb {
    /// The ranges of a `[perturb]` table, checked against the validated `world` (each field must
    /// exist there and be perturbable; each range finite with lo <= hi).
    pub(super) fn parse(
        table: &toml::Table,
        world: &World,
        path: &Path,
    ) -> Result<Perturb, WorldError> {
        let err = |field: String, message: String| WorldError::Invalid {
            path: path.to_path_buf(),
            field: format!("perturb.{field}"),
            message,
        };
        // every section the table names, with its fields' ranges, checked and put in draw order
        let mut sections: Vec<(Section, &toml::Table)> = Vec::new();
        for (name, value) in table {
            let sub = value.as_table().ok_or_else(|| {
                err(
                    name.clone(),
                    "must be a table of field = range (e.g. `door.initial_angle_rad = [0.0, 0.1]`)"
                        .into(),
                )
            })?;
            match name.as_str() {
                "robot_start" => sections.push((Section::RobotStart, sub)),
                "floor" => sections.push((Section::Floor, sub)),
                "door" if world.door.is_some() => sections.push((Section::Door, sub)),
                "door" => return Err(err(name.clone(), "this world has no [door]".into())),
                "boxes" | "cylinders" => {
                    for (object, fields) in sub {
                        let known: Vec<&str> = if name == "boxes" {
                            world.boxes.iter().map(|b| b.name.as_str()).collect()
                        } else {
                            world.cylinders.iter().map(|c| c.name.as_str()).collect()
                        };
                        if !known.contains(&object.as_str()) {
                            return Err(err(
                                format!("{name}.{object}"),
                                format!(
                                    "names no entry of [[{name}]] (known: {})",
                                    known.join(", ")
                                ),
                            ));
                        }
                        let fields = fields.as_table().ok_or_else(|| {
                            err(
                                format!("{name}.{object}"),
                                "must be a table of field = range".into(),
                            )
                        })?;
                        let section = if name == "boxes" {
                            Section::Box(object.clone())
                        } else {
                            Section::Cylinder(object.clone())
                        };
                        sections.push((section, fields));
                    }
                }
                other => {
                    return Err(err(
                        other.into(),
                        "is not a perturbable section (robot_start, floor, door, boxes, cylinders)"
                            .into(),
                    ))
                }
            }
        }
        let rank = |s: &Section| match s {
            Section::RobotStart => (0, 0),
            Section::Floor => (1, 0),
            Section::Door => (2, 0),
            Section::Box(n) => (
                3,
                world.boxes.iter().position(|b| &b.name == n).unwrap_or(0),
            ),
            Section::Cylinder(n) => (
                4,
                world
                    .cylinders
                    .iter()
                    .position(|c| &c.name == n)
                    .unwrap_or(0),
            ),
        };
        sections.sort_by_key(|(s, _)| rank(s));
        let mut ranges = Vec::new();
        for (section, fields) in sections {
            let prefix = Field {
                section: section.clone(),
                key: "",
                index: None,
            }
            .to_string();
            for key in fields.keys() {
                if !section.fields().iter().any(|(k, _)| k == key) {
                    let known: Vec<&str> = section.fields().iter().map(|(k, _)| *k).collect();
                    return Err(err(
                        format!("{prefix}{key}"),
                        format!(
                            "is not a perturbable field (these are: {})",
                            known.join(", ")
                        ),
                    ));
                }
            }
            for &(key, n) in section.fields() {
                let Some(value) = fields.get(key) else {
                    continue;
                };
                let name = format!("{prefix}{key}");
                let pairs: Vec<(Option<usize>, &toml::Value)> = if n == 0 {
                    vec![(None, value)]
                } else {
                    let ranges =
                        |a: &&Vec<toml::Value>| a.len() == n && a.iter().all(|v| v.is_array());
                    let items = value.as_array().filter(ranges).ok_or_else(|| {
                        err(
                            name.clone(),
                            format!("must be {n} ranges [lo, hi], one per element of {key}"),
                        )
                    })?;
                    items
                        .iter()
                        .enumerate()
                        .map(|(i, v)| (Some(i), v))
                        .collect()
                };
                for (index, v) in pairs {
                    let field = Field {
                        section: section.clone(),
                        key,
                        index,
                    };
                    let (lo, hi) = range_of(v).ok_or_else(|| {
                        err(
                            field.to_string(),
                            format!(
                                "must be a range [lo, hi] of finite numbers with lo <= hi, got {v}"
                            ),
                        )
                    })?;
                    ranges.push(PerturbRange { field, lo, hi });
                }
            }
        }
        Ok(Perturb { ranges })
    }

    /// No ranges: `--seed` leaves the world as it is.
    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }

    pub fn ranges(&self) -> &[PerturbRange] {
        &self.ranges
    }

    /// The offsets for `seed`: a ChaCha8 stream seeded with it, drawn in order.
    pub fn draw_seed(&self, seed: u64) -> Draw {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        Draw {
            seed: Some(seed),
            ..self.draw(&mut rng)
        }
    }

    /// The offsets drawn from a caller's stream, in order (several draws from one stream give a
    /// series of perturbations, as the door experiment's runs).
    pub fn draw(&self, rng: &mut impl Rng) -> Draw {
        let offsets = self
            .ranges
            .iter()
            .map(|r| {
                let v = if r.hi > r.lo {
                    rng.gen_range(r.lo..r.hi)
                } else {
                    r.lo
                };
                (r.field.clone(), v)
            })
            .collect();
        Draw {
            seed: None,
            offsets,
        }
    }
}

fn range_of(v: &toml::Value) -> Option<(f64, f64)> {
    let a = v.as_array().filter(|a| a.len() == 2)?;
    let num = |v: &toml::Value| v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
    let (lo, hi) = (num(&a[0])?, num(&a[1])?);
    (lo.is_finite() && hi.is_finite() && lo <= hi).then_some((lo, hi))
}

impl World {
    /// This world with `draw`'s offsets added, written to `out_file` (the simulator reads it) and
    /// loaded back from there, so every value passes the world's validation; the written file has no
    /// `[perturb]` table (it is one draw). Also what the run records.
    pub fn perturbed(
        &self,
        draw: &Draw,
        out_file: &Path,
    ) -> Result<(World, Perturbation), WorldError> {
        let text = std::fs::read_to_string(&self.path).map_err(|source| WorldError::Io {
            path: self.path.clone(),
            source,
        })?;
        let mut doc: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| WorldError::Parse {
                    path: self.path.clone(),
                    message: e.to_string().trim().to_string(),
                })?;
        doc.remove("perturb");
        let (mut offsets, mut values) = (BTreeMap::new(), BTreeMap::new());
        for (field, offset) in &draw.offsets {
            let value =
                add_offset(&mut doc, field, *offset).ok_or_else(|| WorldError::Invalid {
                    path: self.path.clone(),
                    field: field.to_string(),
                    message: "cannot be perturbed: it is missing or not a number".into(),
                })?;
            offsets.insert(field.to_string(), *offset);
            values.insert(field.to_string(), value);
        }
        let seed = draw
            .seed
            .map_or_else(|| "a caller's stream".to_string(), |s| format!("seed {s}"));
        let body = toml::to_string(&doc).map_err(|e| WorldError::Parse {
            path: out_file.to_path_buf(),
            message: e.to_string(),
        })?;
        let text = format!(
            "# {} perturbed by the [perturb] table of {} ({seed}); generated, do not edit\n{body}",
            self.name,
            self.path.display()
        );
        std::fs::write(out_file, text).map_err(|source| WorldError::Io {
            path: out_file.to_path_buf(),
            source,
        })?;
        let world = World::load(out_file)?;
        let record = Perturbation {
            seed: draw.seed,
            world_file: out_file.display().to_string(),
            offsets,
            values,
        };
        Ok((world, record))
    }
}

/// Add `offset` to `field` in the document (an absent optional field starts from its default);
/// the new value, or None when the field is not there.
fn add_offset(doc: &mut toml::Table, field: &Field, offset: f64) -> Option<f64> {
    let table: &mut toml::Table = match &field.section {
        Section::RobotStart => doc
            .entry("robot_start")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()?,
        Section::Floor => doc
            .entry("floor")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()?,
        Section::Door => doc.get_mut("door")?.as_table_mut()?,
        Section::Box(name) | Section::Cylinder(name) => {
            let list = if matches!(field.section, Section::Box(_)) {
                "boxes"
            } else {
                "cylinders"
            };
            doc.get_mut(list)?
                .as_array_mut()?
                .iter_mut()
                .filter_map(|v| v.as_table_mut())
                .find(|t| t.get("name").and_then(|n| n.as_str()) == Some(name.as_str()))?
        }
    };
    let default = default_of(&field.section, field.key);
    let n = field.index.map_or(0, |i| i + 1);
    let slot = match field.index {
        None => {
            let d = default.map(toml::Value::Float);
            match (table.contains_key(field.key), d) {
                (false, Some(d)) => {
                    table.insert(field.key.into(), d);
                }
                (false, None) => return None,
                (true, _) => {}
            }
            table.get_mut(field.key)?
        }
        Some(i) => {
            if !table.contains_key(field.key) {
                let d = default?;
                let len = field_len(&field.section, field.key).max(n);
                table.insert(
                    field.key.into(),
                    toml::Value::Array(vec![toml::Value::Float(d); len]),
                );
            }
            table.get_mut(field.key)?.as_array_mut()?.get_mut(i)?
        }
    };
    let base = slot
        .as_float()
        .or_else(|| slot.as_integer().map(|i| i as f64))?;
    let value = base + offset;
    *slot = toml::Value::Float(value);
    Some(value)
}

fn field_len(section: &Section, key: &str) -> usize {
    section
        .fields()
        .iter()
        .find(|(k, _)| *k == key)
        .map_or(0, |(_, n)| *n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::tests::{door_text, worlds_dir};

    fn world_with(perturb: &str) -> Result<World, WorldError> {
        let text = format!("{}\n[perturb]\n{perturb}\n", strip_perturb(&door_text()));
        let dir = std::env::temp_dir().join(format!("wbmpc-perturb-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("w{}.toml", perturb.len()));
        std::fs::write(&path, &text).unwrap();
        World::load(&path)
    }

    /// door.toml without its own [perturb] table (the last table of the file)
    fn strip_perturb(text: &str) -> String {
        match text.find("\n[perturb]") {
            Some(i) => text[..i].to_string(),
            None => text.to_string(),
        }
    }

    #[test]
    fn the_shipped_door_declares_the_experiments_ranges() {
        let w = World::load(worlds_dir().join("door.toml")).unwrap();
        let names: Vec<String> = w
            .perturb
            .ranges()
            .iter()
            .map(|r| r.field.to_string())
            .collect();
        assert_eq!(
            names,
            [
                "robot_start.xy_m[0]",
                "robot_start.xy_m[1]",
                "robot_start.yaw_rad",
                "door.hinge_xy_m[0]",
                "door.hinge_xy_m[1]",
                "door.closed_yaw_rad",
                "door.initial_angle_rad"
            ]
        );
    }

    /// `experiment door` drew its perturbations in its own code before they moved into door.toml;
    /// the world's table, drawn from the same stream, must give the same values (the numbers in the
    /// README were measured with them).
    #[test]
    fn the_door_tables_draws_are_the_experiments_draws_from_before_the_move() {
        let w = World::load(worlds_dir().join("door.toml")).unwrap();
        let mut old = rand_chacha::ChaCha8Rng::seed_from_u64(2024);
        let mut new = rand_chacha::ChaCha8Rng::seed_from_u64(2024);
        for run in 1..5 {
            let before = [
                old.gen_range(-0.03..0.03),
                old.gen_range(-0.03..0.03),
                old.gen_range(-3f64..3.0).to_radians(),
                old.gen_range(-0.02..0.02),
                old.gen_range(-0.02..0.02),
                old.gen_range(-2f64..2.0).to_radians(),
                old.gen_range(0f64..5.0).to_radians(),
            ];
            let draw = w.perturb.draw(&mut new);
            assert_eq!(draw.offsets.len(), 7);
            for (k, (b, (_, d))) in before.iter().zip(&draw.offsets).enumerate() {
                assert!(
                    (b - d).abs() < 1e-12,
                    "run {run}, value {k}: {b} before, {d} now"
                );
            }
        }
    }

    #[test]
    fn draws_follow_the_fixed_order_not_the_files() {
        let a =
            world_with("door.initial_angle_rad = [0.0, 0.1]\nrobot_start.yaw_rad = [-0.1, 0.1]")
                .unwrap();
        let b =
            world_with("robot_start.yaw_rad = [-0.1, 0.1]\ndoor.initial_angle_rad = [0.0, 0.1]")
                .unwrap();
        assert_eq!(a.perturb, b.perturb);
        assert_eq!(a.perturb.draw_seed(7), b.perturb.draw_seed(7));
        assert_ne!(a.perturb.draw_seed(7), a.perturb.draw_seed(8));
        assert_eq!(
            a.perturb.ranges()[0].field.to_string(),
            "robot_start.yaw_rad"
        );
    }

    #[test]
    fn a_perturbed_world_has_the_drawn_values_and_stays_valid() {
        let w = world_with(
            "door.closer_stiffness_nm_per_rad = [-2.0, 2.0]\ndoor.hinge_friction_nm = [0.5, 0.5]\nrobot_start.xy_m = [[0.1, 0.2], [0, 0]]",
        )
        .unwrap();
        let draw = w.perturb.draw_seed(3);
        let out = w.path.with_extension("perturbed.toml");
        let (p, rec) = w.perturbed(&draw, &out).unwrap();
        let d0 = w.door.as_ref().unwrap();
        let d = p.door.as_ref().unwrap();
        let k = rec.offsets["door.closer_stiffness_nm_per_rad"];
        assert!((-2.0..2.0).contains(&k));
        assert!((d.closer_stiffness_nm_per_rad - d0.closer_stiffness_nm_per_rad - k).abs() < 1e-12);
        // lo = hi: that offset, from the field's default (absent in the file: 0)
        assert_eq!(d.hinge_friction_nm, 0.5);
        assert!((0.1..0.2).contains(&p.robot_start.xy_m.x));
        assert_eq!(rec.values["robot_start.xy_m[0]"], p.robot_start.xy_m.x);
        assert!(p.perturb.is_empty(), "the written world is one draw");
        // the same seed writes the same world
        let (again, _) = w.perturbed(&w.perturb.draw_seed(3), &out).unwrap();
        assert_eq!(again.door, p.door);
    }

    #[test]
    fn bad_ranges_name_the_field() {
        let e = world_with("door.opens = [0, 1]").unwrap_err().to_string();
        assert!(
            e.contains("perturb.door.opens") && e.contains("not a perturbable field"),
            "{e}"
        );
        let e = world_with("door.gap_m = [0.1, 0.0]")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("perturb.door.gap_m") && e.contains("lo <= hi"),
            "{e}"
        );
        let e = world_with("door.hinge_xy_m = [0.0, 0.1]")
            .unwrap_err()
            .to_string();
        assert!(e.contains("2 ranges"), "{e}");
        let e = world_with("boxes.nothing.yaw_rad = [0.0, 0.1]")
            .unwrap_err()
            .to_string();
        assert!(e.contains("perturb.boxes.nothing"), "{e}");
        let e = world_with("wheels.x = [0.0, 0.1]").unwrap_err().to_string();
        assert!(e.contains("not a perturbable section"), "{e}");
    }

    #[test]
    fn a_drawn_value_outside_the_worlds_limits_is_refused() {
        // the door may not start beyond its angle limits [-0.1, 1.9]
        let w = world_with("door.initial_angle_rad = [3.0, 3.0]").unwrap();
        let out = w.path.with_extension("bad.toml");
        let e = w
            .perturbed(&w.perturb.draw_seed(1), &out)
            .unwrap_err()
            .to_string();
        assert!(e.contains("door.initial_angle_rad"), "{e}");
    }
}
