//! The 3-D scene of a recording as `foxglove.SceneUpdate`s: the world once (`/world/scene`: boxes,
//! cylinders, the wall with its doorway, the door leaf and handle in the hinge frame so they turn with
//! it), and per tick the MPC's plan (`/mpc/plan`: the predicted EE and base paths over the horizon and
//! their references, as line strips in the world frame).
use crate::convert::{color, point3, pose, timestamp};
use crate::frames::WORLD_FRAME;
use foxglove::messages::{
    line_primitive, CubePrimitive, CylinderPrimitive, LinePrimitive, SceneEntity, SceneUpdate,
    Vector3,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use wbmpc_core::world::{World, DOOR_HINGE};

/// Colours of the plan's lines: predicted paths solid and bright, references darker.
const PREDICTED_EE: [f64; 4] = [1.0, 0.55, 0.0, 1.0];
const REFERENCE_EE: [f64; 4] = [0.1, 0.7, 0.2, 1.0];
const PREDICTED_BASE: [f64; 4] = [0.2, 0.45, 1.0, 1.0];
const REFERENCE_BASE: [f64; 4] = [0.0, 0.75, 0.75, 1.0];
const HANDLE: [f64; 4] = [0.75, 0.75, 0.78, 1.0];
/// Base paths are drawn this far above the floor, m.
const BASE_PATH_Z_M: f64 = 0.01;

fn planar(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), yaw),
    )
}

fn cube(at: &Isometry3<f64>, size: [f64; 3], rgba: [f64; 4]) -> CubePrimitive {
    CubePrimitive {
        pose: Some(pose(at)),
        size: Some(Vector3 {
            x: size[0],
            y: size[1],
            z: size[2],
        }),
        color: Some(color(rgba)),
    }
}

/// An upright cylinder centred at `at`.
fn cylinder(at: &Isometry3<f64>, radius: f64, height: f64, rgba: [f64; 4]) -> CylinderPrimitive {
    CylinderPrimitive {
        pose: Some(pose(at)),
        size: Some(Vector3 {
            x: 2.0 * radius,
            y: 2.0 * radius,
            z: height,
        }),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: Some(color(rgba)),
    }
}

fn entity(id: &str, frame: &str) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(0.0)),
        frame_id: frame.to_string(),
        id: id.to_string(),
        frame_locked: true,
        ..Default::default()
    }
}

/// The world's solids. Entities are named after the world's objects (`World::shape_names`); the door's
/// leaf and handle are in the `door/hinge` frame (frame-locked: they follow `/tf`).
pub fn world_scene(world: &World) -> SceneUpdate {
    let mut entities = Vec::new();
    for b in &world.boxes {
        let mut e = entity(&b.name, WORLD_FRAME);
        let at = planar(
            b.center_xy_m.x,
            b.center_xy_m.y,
            0.5 * b.size_m.z,
            b.yaw_rad,
        );
        e.cubes.push(cube(&at, b.size_m.into(), b.color_rgba));
        entities.push(e);
    }
    for c in &world.cylinders {
        let mut e = entity(&c.name, WORLD_FRAME);
        let at = planar(c.center_xy_m.x, c.center_xy_m.y, 0.5 * c.height_m, 0.0);
        e.cylinders
            .push(cylinder(&at, c.radius_m, c.height_m, c.color_rgba));
        entities.push(e);
    }
    if let Some(d) = &world.door {
        let s = d.opens.sign();
        let frame = d.world_from_frame();
        let (e0, e1) = (d.wall_extent_m[0], d.wall_extent_m[1]);
        let (wt, wh) = (d.wall_thickness_m, d.wall_height_m);
        // the wall on the non-swing side of the hinge-axis plane, on both sides of the doorway
        let mut wall = entity("door/wall", WORLD_FRAME);
        for (x, extent) in [(-0.5 * e0, e0), (d.doorway_width_m() + 0.5 * e1, e1)] {
            let at = frame * planar(x, -s * 0.5 * wt, 0.5 * wh, 0.0);
            wall.cubes
                .push(cube(&at, [extent, wt, wh], d.wall_color_rgba));
        }
        entities.push(wall);
        // leaf and handle in the hinge frame: the same poses at every door angle
        let hinge_from_leaf = d.world_from_hinge(0.0).inverse() * d.world_from_leaf(0.0);
        let mut leaf = entity("door/leaf", DOOR_HINGE);
        leaf.cubes.push(cube(
            &hinge_from_leaf,
            [d.width_m, d.thickness_m, d.height_m],
            d.color_rgba,
        ));
        entities.push(leaf);
        let h = d.hinge_from_handle_position();
        let (r, len, standoff) = (d.handle_radius_m, d.handle_length_m, d.handle_standoff_m);
        let mut handle = entity("door/handle", DOOR_HINGE);
        handle
            .cylinders
            .push(cylinder(&planar(h.x, h.y, h.z, 0.0), r, len, HANDLE));
        // two standoffs join the bar's ends to the leaf face
        for end in [-1.0, 1.0] {
            let at = planar(h.x, 0.5 * h.y, h.z + end * (0.5 * len - r), 0.0);
            handle
                .cubes
                .push(cube(&at, [2.0 * r, standoff, 2.0 * r], HANDLE));
        }
        entities.push(handle);
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities,
    }
}

fn line(
    points: impl Iterator<Item = [f64; 3]>,
    rgba: [f64; 4],
    thickness_px: f64,
) -> LinePrimitive {
    LinePrimitive {
        r#type: line_primitive::Type::LineStrip as i32,
        pose: Some(pose(&Isometry3::identity())),
        thickness: thickness_px,
        scale_invariant: true,
        points: points.map(point3).collect(),
        color: Some(color(rgba)),
        ..Default::default()
    }
}

/// Entity ids of the plan's four paths on `/mpc/plan` (one line strip each, none when the path is
/// empty: the entity then clears the previous tick's line).
pub const PLAN_EE_PREDICTED: &str = "plan/ee/predicted";
pub const PLAN_EE_REFERENCE: &str = "plan/ee/reference";
pub const PLAN_BASE_PREDICTED: &str = "plan/base/predicted";
pub const PLAN_BASE_REFERENCE: &str = "plan/base/reference";

/// The plan of one tick at time `t`, in the world frame: the EE path the MPC predicts over its horizon
/// and the EE reference at the same knots, the predicted base path and the base reference (drawn
/// `BASE_PATH_Z_M` above the floor).
pub fn plan_scene(
    t: f64,
    predicted_ee: &[[f64; 3]],
    ee_reference: &[[f64; 3]],
    predicted_base: impl Iterator<Item = [f64; 2]>,
    base_reference: &[[f64; 2]],
) -> SceneUpdate {
    let on_floor = |p: [f64; 2]| [p[0], p[1], BASE_PATH_Z_M];
    let path = |id: &str, points: Vec<[f64; 3]>, rgba: [f64; 4], px: f64| {
        let mut e = entity(id, WORLD_FRAME);
        e.timestamp = Some(timestamp(t));
        if !points.is_empty() {
            e.lines.push(line(points.into_iter(), rgba, px));
        }
        e
    };
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![
            path(PLAN_EE_PREDICTED, predicted_ee.to_vec(), PREDICTED_EE, 4.0),
            path(PLAN_EE_REFERENCE, ee_reference.to_vec(), REFERENCE_EE, 2.0),
            path(
                PLAN_BASE_PREDICTED,
                predicted_base.map(on_floor).collect(),
                PREDICTED_BASE,
                4.0,
            ),
            path(
                PLAN_BASE_REFERENCE,
                base_reference.iter().copied().map(on_floor).collect(),
                REFERENCE_BASE,
                2.0,
            ),
        ],
    }
}

/// The paths of a plan scene (`plan_scene`'s inverse): (predicted EE, EE reference, predicted base,
/// base reference), each empty when the scene has no line for it.
pub type PlanPaths = (Vec<[f64; 3]>, Vec<[f64; 3]>, Vec<[f64; 2]>, Vec<[f64; 2]>);

pub fn plan_paths(scene: &SceneUpdate) -> PlanPaths {
    let points = |id: &str| -> Vec<[f64; 3]> {
        scene
            .entities
            .iter()
            .filter(|e| e.id == id)
            .flat_map(|e| e.lines.iter().flat_map(|l| l.points.iter()))
            .map(|p| [p.x, p.y, p.z])
            .collect()
    };
    let xy = |v: Vec<[f64; 3]>| v.into_iter().map(|p| [p[0], p[1]]).collect();
    (
        points(PLAN_EE_PREDICTED),
        points(PLAN_EE_REFERENCE),
        xy(points(PLAN_BASE_PREDICTED)),
        xy(points(PLAN_BASE_REFERENCE)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn world(name: &str) -> World {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/worlds");
        World::load(dir.join(format!("{name}.toml"))).unwrap()
    }

    #[test]
    fn every_world_object_becomes_an_entity() {
        let w = world("obstacles");
        let scene = world_scene(&w);
        let mut want: Vec<String> = w.shape_names();
        want.dedup();
        let ids: Vec<&str> = scene.entities.iter().map(|e| e.id.as_str()).collect();
        assert_eq!(ids, want);
        assert!(world_scene(&world("empty")).entities.is_empty());
    }

    #[test]
    fn the_leaf_turns_with_the_hinge_frame() {
        let w = world("door");
        let d = w.door.as_ref().unwrap();
        let scene = world_scene(&w);
        let leaf = scene.entities.iter().find(|e| e.id == "door/leaf").unwrap();
        assert_eq!(leaf.frame_id, DOOR_HINGE);
        assert!(leaf.frame_locked);
        // the cube's centre, through the hinge frame at 1 rad, is the leaf centre at 1 rad
        let p = leaf.cubes[0].pose.unwrap().position.unwrap();
        let centre = d.world_from_hinge(1.0) * nalgebra::Point3::new(p.x, p.y, p.z);
        let want = d.world_from_leaf(1.0).translation.vector;
        assert!((centre.coords - want).norm() < 1e-12);
        let wall = scene.entities.iter().find(|e| e.id == "door/wall").unwrap();
        assert_eq!(wall.cubes.len(), 2);
    }

    #[test]
    fn a_plan_draws_only_the_paths_it_has_and_reads_back() {
        let ee = [[0.0, 0.0, 1.0], [0.1, 0.0, 1.0]];
        let base = [[0.0, 0.0], [0.1, 0.0]];
        let s = plan_scene(1.0, &ee, &[], base.into_iter(), &base);
        let lines: Vec<usize> = s.entities.iter().map(|e| e.lines.len()).collect();
        assert_eq!(lines, [1, 0, 1, 1]);
        assert_eq!(s.entities[2].lines[0].points[1].z, BASE_PATH_Z_M);
        let (pe, re, pb, rb) = plan_paths(&s);
        assert_eq!((pe, re), (ee.to_vec(), Vec::new()));
        assert_eq!((pb, rb), (base.to_vec(), base.to_vec()));
    }
}
