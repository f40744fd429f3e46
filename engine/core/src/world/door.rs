//! The wall with a doorway and its hinged self-closing door: `Door` (read from the world file), which way
//! it swings, its named frames and its floor-plane footprint as functions of the hinge angle. The
//! formulas mirror sim/wbmpc_sim/world.py exactly.
use nalgebra::{
    Isometry3, Matrix3, Point2, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3,
};

use super::{planar, Shape2};

/// Name of the door's hinge joint, as reported by the simulator.
pub const DOOR_HINGE: &str = "door/hinge";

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

    pub(super) fn push_shapes(&self, angle_rad: f64, out: &mut Vec<Shape2>) {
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

fn rot_z(angle: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle),
    )
}

#[cfg(test)]
mod tests {
    use super::super::tests::{at, door_text, door_world};
    use super::super::{Shape2, World, WorldJoints};
    use nalgebra::{Point2, Vector2, Vector3};
    use std::f64::consts::FRAC_PI_2;
    use std::path::Path;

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
}
