//! `wbmpc experiment door --variants`: the door behaviour on doors other than the shipped one, one run
//! each: narrower and wider leaves, the hinge on the other side, the door moved along the wall, turned,
//! the whole scene at other headings, and softer and stiffer closers. Each variant is a copy of
//! sim/worlds/door.toml edited through the validated door geometry, so that it stays a consistent door
//! (the doorway keeps its centre when the leaf changes width, a mirrored door keeps its doorway).
use super::{run_one, sim_word, write_outputs};
use crate::commands::run::{RunArgs, SimChoice};
use crate::paths;
use anyhow::{anyhow, bail, Result};
use nalgebra::{Rotation2, Vector2};
use serde_json::json;
use std::fmt::Write;
use std::path::{Path, PathBuf};
use wbmpc_core::world::{Door, Swing, World};

/// One door other than the shipped one: edits applied in this order to the shipped door.
#[derive(Clone, Copy, Debug)]
pub struct DoorVariant {
    pub name: &'static str,
    pub what: &'static str,
    /// leaf width, m (the doorway keeps its centre)
    pub width_m: Option<f64>,
    /// hang the leaf on the other jamb of the same doorway (the hinge on the robot's other side)
    pub mirror: bool,
    /// move the door along the world's x and y, m
    pub shift_m: [f64; 2],
    /// turn the door about its doorway centre, degrees (the robot's start stays)
    pub turn_deg: f64,
    /// turn the whole scene (the door and the robot's start) about the world origin, degrees
    pub scene_yaw_deg: f64,
    /// closer stiffness x this; the damping x its square root, so the damping ratio stays
    pub closer_scale: f64,
}

const SHIPPED: DoorVariant = DoorVariant {
    name: "",
    what: "",
    width_m: None,
    mirror: false,
    shift_m: [0.0, 0.0],
    turn_deg: 0.0,
    scene_yaw_deg: 0.0,
    closer_scale: 1.0,
};

/// The set `--variants` runs, in order.
pub const VARIANTS: &[DoorVariant] = &[
    DoorVariant {
        name: "width-0.80",
        what: "leaf 0.80 m wide (doorway 0.81 m)",
        width_m: Some(0.80),
        ..SHIPPED
    },
    DoorVariant {
        name: "width-0.90",
        what: "leaf 0.90 m wide",
        width_m: Some(0.90),
        ..SHIPPED
    },
    DoorVariant {
        name: "width-1.00",
        what: "leaf 1.00 m wide",
        width_m: Some(1.00),
        ..SHIPPED
    },
    DoorVariant {
        name: "hinge-left",
        what: "hinged on the robot's left (opens clockwise)",
        mirror: true,
        ..SHIPPED
    },
    DoorVariant {
        name: "shifted",
        what: "moved 0.2 m away and 0.4 m to the robot's left",
        shift_m: [0.2, 0.4],
        ..SHIPPED
    },
    DoorVariant {
        name: "turned-20",
        what: "turned 20 deg about its doorway centre",
        turn_deg: 20.0,
        ..SHIPPED
    },
    DoorVariant {
        name: "scene-90",
        what: "door and robot start turned 90 deg about the origin",
        scene_yaw_deg: 90.0,
        ..SHIPPED
    },
    DoorVariant {
        name: "scene-minus-135",
        what: "door and robot start turned -135 deg about the origin",
        scene_yaw_deg: -135.0,
        ..SHIPPED
    },
    DoorVariant {
        name: "closer-0.5x",
        what: "closer half as stiff (4 N m/rad)",
        closer_scale: 0.5,
        ..SHIPPED
    },
    DoorVariant {
        name: "closer-2x",
        what: "closer twice as stiff (16 N m/rad)",
        closer_scale: 2.0,
        ..SHIPPED
    },
];

impl DoorVariant {
    /// The variant named `name`, or an error listing the names.
    pub fn named(name: &str) -> Result<DoorVariant> {
        VARIANTS
            .iter()
            .find(|v| v.name == name)
            .copied()
            .ok_or_else(|| {
                let names: Vec<&str> = VARIANTS.iter().map(|v| v.name).collect();
                anyhow!(
                    "--variant {name}: no such door variant (known: {})",
                    names.join(", ")
                )
            })
    }

    /// Apply the edits to a door and the robot's start (xy, yaw).
    pub fn apply(&self, door: &mut Door, start: &mut (Vector2<f64>, f64)) {
        let along = |d: &Door| Vector2::new(d.closed_yaw_rad.cos(), d.closed_yaw_rad.sin());
        if let Some(w) = self.width_m {
            let centre = door.hinge_xy_m + along(door) * 0.5 * door.doorway_width_m();
            door.width_m = w;
            door.hinge_xy_m = centre - along(door) * 0.5 * door.doorway_width_m();
        }
        if self.mirror {
            door.hinge_xy_m += along(door) * door.doorway_width_m();
            door.closed_yaw_rad += std::f64::consts::PI;
            door.opens = match door.opens {
                Swing::Ccw => Swing::Cw,
                Swing::Cw => Swing::Ccw,
            };
        }
        door.hinge_xy_m += Vector2::from(self.shift_m);
        if self.turn_deg != 0.0 {
            let a = self.turn_deg.to_radians();
            let centre = door.hinge_xy_m + along(door) * 0.5 * door.doorway_width_m();
            door.hinge_xy_m = centre + Rotation2::new(a) * (door.hinge_xy_m - centre);
            door.closed_yaw_rad += a;
        }
        if self.scene_yaw_deg != 0.0 {
            let r = Rotation2::new(self.scene_yaw_deg.to_radians());
            door.hinge_xy_m = r * door.hinge_xy_m;
            door.closed_yaw_rad += r.angle();
            start.0 = r * start.0;
            start.1 += r.angle();
        }
        door.closer_stiffness_nm_per_rad *= self.closer_scale;
        door.closer_damping_nms_per_rad *= self.closer_scale.sqrt();
    }

    /// Write the variant's world file into `dir` (a copy of `shipped`, the door world's file).
    pub fn write_world(&self, shipped: &Path, dir: &Path) -> Result<PathBuf> {
        let world = World::load(shipped)?;
        let mut door = world
            .door
            .clone()
            .ok_or_else(|| anyhow!("{}: no [door]", shipped.display()))?;
        let mut start = (world.robot_start.xy_m, world.robot_start.yaw_rad);
        self.apply(&mut door, &mut start);
        let mut doc: toml::Table = std::fs::read_to_string(shipped)?.parse()?;
        doc.insert(
            "name".into(),
            format!("{}-{}", world.name, self.name).into(),
        );
        doc.insert(
            "description".into(),
            format!("{}: {}", world.description, self.what).into(),
        );
        let xy = |v: Vector2<f64>| toml::Value::Array(vec![v.x.into(), v.y.into()]);
        let table = |doc: &toml::Table, key: &str| -> toml::Table {
            doc.get(key)
                .and_then(|t| t.as_table())
                .cloned()
                .unwrap_or_default()
        };
        let mut start_t = table(&doc, "robot_start");
        start_t.insert("xy_m".into(), xy(start.0));
        start_t.insert("yaw_rad".into(), start.1.into());
        doc.insert("robot_start".into(), start_t.into());
        let mut d = table(&doc, "door");
        d.insert("hinge_xy_m".into(), xy(door.hinge_xy_m));
        d.insert("closed_yaw_rad".into(), door.closed_yaw_rad.into());
        let opens = match door.opens {
            Swing::Ccw => "ccw",
            Swing::Cw => "cw",
        };
        d.insert("opens".into(), opens.into());
        d.insert("width_m".into(), door.width_m.into());
        d.insert(
            "closer_stiffness_nm_per_rad".into(),
            door.closer_stiffness_nm_per_rad.into(),
        );
        d.insert(
            "closer_damping_nms_per_rad".into(),
            door.closer_damping_nms_per_rad.into(),
        );
        doc.insert("door".into(), d.into());
        std::fs::create_dir_all(dir)?;
        let out = dir.join(format!("door-{}.toml", self.name));
        std::fs::write(&out, toml::to_string(&doc)?)?;
        // the edited file must be a valid world (the parser checks what the edit could break)
        World::load(&out)?;
        Ok(out)
    }
}

/// Run the door behaviour once on each of `variants` (all when empty) into `dir`; true when every run
/// is a door success.
pub fn run(dir: &Path, sim: SimChoice, names: &[String]) -> Result<bool> {
    let root = paths::project_root()?;
    let file = root.join("behaviours/door.rhai");
    if !file.exists() {
        bail!("behaviours/door.rhai does not exist");
    }
    let shipped = root.join("sim/worlds/door.toml");
    let variants: Vec<DoorVariant> = if names.is_empty() {
        VARIANTS.to_vec()
    } else {
        names
            .iter()
            .map(|n| DoorVariant::named(n))
            .collect::<Result<_>>()?
    };
    let mut report = String::from("# Door variants: the door behaviour on other doors\n\n");
    writeln!(report, "`behaviours/door.rhai` on {} variants of the `door` world (sim/worlds/door.toml), `{}` simulator, one run each from the world's robot start; success is the door verdict (base through, door closed after, no unintended contact, no joint limit violated, within 60 s).\n", variants.len(), sim_word(sim))?;
    report.push_str("| variant | door | success | duration [s] | door max [deg] | base beyond wall [m] | unintended contacts | solve median / p95 [ms] | wheel at its limit [ticks] |\n|---|---|---|---|---|---|---|---|---|\n");
    let mut runs = Vec::new();
    let mut successes = 0;
    for v in &variants {
        let world = v.write_world(&shipped, &dir.join("worlds"))?;
        let args = RunArgs {
            behaviour: file.display().to_string(),
            sim,
            world: world.display().to_string(),
            ..RunArgs::default()
        };
        let out = run_one(dir, v.name, args)?;
        let m = &out.metrics;
        let door = m.door.as_ref();
        let ok = door.is_some_and(|d| d.success);
        successes += ok as usize;
        let contacts = door.map_or(String::from("-"), |d| {
            if d.unintended_contacts.is_empty() {
                "none".into()
            } else {
                d.unintended_contacts
                    .iter()
                    .map(|c| {
                        format!(
                            "{} on {} in {} ({:.1}-{:.1} s)",
                            c.robot_link, c.other, c.stage, c.first_s, c.last_s
                        )
                    })
                    .collect::<Vec<_>>()
                    .join("; ")
            }
        });
        writeln!(
            report,
            "| {} | {} | {} | {:.1} | {:.0} | {:.2} | {} | {:.2} / {:.2} | {} |",
            v.name,
            v.what,
            if ok { "yes" } else { "**no**" },
            m.duration_s,
            door.map_or(f64::NAN, |d| d.door_angle_max_rad.to_degrees()),
            door.map_or(f64::NAN, |d| d.base_beyond_wall_m),
            contacts,
            m.solve_ms.median,
            m.solve_ms.p95,
            m.base_limit_ticks,
        )?;
        let mut mj = serde_json::to_value(m)?;
        mj["variant"] = json!({"name": v.name, "what": v.what, "world": world});
        runs.push(mj);
    }
    writeln!(
        report,
        "\nSuccesses: **{successes} of {}**.",
        variants.len()
    )?;
    write_outputs(
        dir,
        &json!({"experiment": "door-variants", "sim": sim_word(sim), "runs": runs, "successes": successes}),
        &report,
    )?;
    print!("{report}");
    Ok(successes == variants.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> World {
        World::load(paths::project_root().unwrap().join("sim/worlds/door.toml")).unwrap()
    }

    #[test]
    fn a_mirrored_door_keeps_its_doorway_and_swings_the_same_way() {
        let w = shipped();
        let mut d = w.door.clone().unwrap();
        let mut start = (w.robot_start.xy_m, w.robot_start.yaw_rad);
        DoorVariant::named("hinge-left")
            .unwrap()
            .apply(&mut d, &mut start);
        let a = w.door.as_ref().unwrap();
        let (da, dd) = (a.world_from_doorway(), d.world_from_doorway());
        assert!((da.translation.vector - dd.translation.vector).norm() < 1e-12);
        // the leaf opens toward the robot either way: the handle stays on the robot's side of the wall
        let handle = d.world_from_handle(0.0).translation.vector;
        assert!(handle.x < a.hinge_xy_m.x, "{handle}");
        assert!(
            d.hinge_xy_m.y > 0.0,
            "hinge on the robot's left: {}",
            d.hinge_xy_m
        );
    }

    #[test]
    fn a_narrower_leaf_keeps_the_doorway_centre_and_a_scene_turn_moves_the_start() {
        let w = shipped();
        let a = w.door.as_ref().unwrap();
        let mut d = a.clone();
        let mut start = (w.robot_start.xy_m, w.robot_start.yaw_rad);
        DoorVariant::named("width-0.80")
            .unwrap()
            .apply(&mut d, &mut start);
        assert!((d.doorway_width_m() - 0.81).abs() < 1e-12);
        let (da, dd) = (a.world_from_doorway(), d.world_from_doorway());
        assert!((da.translation.vector - dd.translation.vector).norm() < 1e-12);
        let mut d = a.clone();
        DoorVariant::named("scene-90")
            .unwrap()
            .apply(&mut d, &mut start);
        // the door seen from the robot's start is the shipped one
        let rel = |d: &Door, s: &(Vector2<f64>, f64)| Rotation2::new(-s.1) * (d.hinge_xy_m - s.0);
        let shipped_start = (w.robot_start.xy_m, w.robot_start.yaw_rad);
        assert!((rel(&d, &start) - rel(a, &shipped_start)).norm() < 1e-12);
        assert!((start.1 - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn every_variant_writes_a_valid_world_and_unknown_names_are_refused() {
        let dir = std::env::temp_dir().join(format!("wbmpc-door-variants-{}", std::process::id()));
        let src = paths::project_root().unwrap().join("sim/worlds/door.toml");
        for v in VARIANTS {
            let p = v.write_world(&src, &dir).unwrap();
            let w = World::load(&p).unwrap();
            assert_eq!(w.name, format!("door-{}", v.name));
        }
        let e = DoorVariant::named("narow").unwrap_err().to_string();
        assert!(e.contains("known: width-0.80"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
