//! The world's obstacles as 3-D solids at their real heights (what the collision constraints see): the
//! boxes and cylinders standing on the floor, the wall on both sides of the doorway (the door frame),
//! the leaf at its angle, and the handle bar with its two standoffs. The geometry is the simulator's
//! (sim/wbmpc_sim/physics.py builds the same bodies from the same file).
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::{Door, World, WorldJoints, DOOR_HINGE};
use crate::collision::{Solid, SolidKind};

impl World {
    /// Every obstacle at the given joint angles, into a reused buffer (cleared first).
    pub fn solids_into(&self, joints: &WorldJoints, out: &mut Vec<Solid>) {
        out.clear();
        for b in &self.boxes {
            out.push(Solid {
                kind: SolidKind::Cuboid {
                    half_extents: 0.5 * b.size_m,
                },
                world_from_solid: Isometry3::from_parts(
                    Translation3::new(b.center_xy_m.x, b.center_xy_m.y, 0.5 * b.size_m.z),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), b.yaw_rad),
                ),
            });
        }
        for c in &self.cylinders {
            out.push(Solid {
                kind: SolidKind::Cylinder {
                    radius: c.radius_m,
                    half_height: 0.5 * c.height_m,
                },
                world_from_solid: Isometry3::translation(
                    c.center_xy_m.x,
                    c.center_xy_m.y,
                    0.5 * c.height_m,
                ),
            });
        }
        if let Some(door) = &self.door {
            door.push_solids(joints.angle(DOOR_HINGE), out);
        }
    }

    /// The solids at the given joint angles.
    pub fn solids(&self, joints: &WorldJoints) -> Vec<Solid> {
        let mut out = Vec::new();
        self.solids_into(joints, &mut out);
        out
    }

    /// The object each solid of `solids_into` belongs to, index by index (the names `allow_contact`
    /// takes): a box's or cylinder's name, `door/wall` (both pieces), `door/leaf`, `door/handle` (the
    /// bar and its standoffs).
    pub fn solid_names(&self) -> Vec<String> {
        // the order of Door::push_solids
        self.object_names(&[
            "door/wall",
            "door/wall",
            "door/leaf",
            "door/handle",
            "door/handle",
            "door/handle",
        ])
    }
}

impl Door {
    fn push_solids(&self, angle_rad: f64, out: &mut Vec<Solid>) {
        let s = self.opens.sign();
        let frame = self.world_from_frame();
        let (wt, wh) = (self.wall_thickness_m, self.wall_height_m);
        let [e0, e1] = self.wall_extent_m;
        let d = self.doorway_width_m();
        for (px, extent) in [(-0.5 * e0, e0), (d + 0.5 * e1, e1)] {
            let c = frame * Point3::new(px, -s * 0.5 * wt, 0.5 * wh);
            out.push(Solid {
                kind: SolidKind::Cuboid {
                    half_extents: Vector3::new(0.5 * extent, 0.5 * wt, 0.5 * wh),
                },
                world_from_solid: Isometry3::from_parts(
                    Translation3::from(c.coords),
                    frame.rotation,
                ),
            });
        }
        out.push(Solid {
            kind: SolidKind::Cuboid {
                half_extents: Vector3::new(
                    0.5 * self.width_m,
                    0.5 * self.thickness_m,
                    0.5 * self.height_m,
                ),
            },
            world_from_solid: self.world_from_leaf(angle_rad),
        });
        // the bar runs along the handle frame's x (up), the standoffs along its z (to the leaf)
        let handle = self.world_from_handle(angle_rad);
        let (r, l, so) = (
            self.handle_radius_m,
            self.handle_length_m,
            self.handle_standoff_m,
        );
        let x_to_z =
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -std::f64::consts::FRAC_PI_2);
        out.push(Solid {
            kind: SolidKind::Cylinder {
                radius: r,
                half_height: 0.5 * l,
            },
            world_from_solid: handle * Isometry3::from_parts(Translation3::identity(), x_to_z),
        });
        for sx in [-1.0, 1.0] {
            out.push(Solid {
                kind: SolidKind::Cuboid {
                    half_extents: Vector3::new(r, r, 0.5 * so),
                },
                world_from_solid: handle
                    * Isometry3::translation(sx * (0.5 * l - r), 0.0, 0.5 * so),
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{at, door_world};
    use crate::collision::SolidKind;

    #[test]
    fn solids_stand_at_their_heights_and_the_handle_is_on_the_leaf() {
        let w = door_world();
        let d = w.door.clone().expect("door");
        for angle in [0.0, 0.6, 1.2] {
            let solids = w.solids(&at(angle));
            assert_eq!(solids.len(), w.solid_names().len());
            // the wall reaches from the floor to its height
            let (lo, hi) = solids[0].aabb();
            assert!(lo.z.abs() < 1e-12 && (hi.z - d.wall_height_m).abs() < 1e-12);
            // the bar is vertical, centred on the handle frame, at handle height
            let bar = &solids[3];
            let SolidKind::Cylinder { half_height, .. } = bar.kind else {
                panic!("the bar is a cylinder");
            };
            let (lo, hi) = bar.aabb();
            assert!((hi.z - lo.z - 2.0 * half_height).abs() < 1e-9, "{lo} {hi}");
            let h = d.world_from_handle(angle).translation.vector;
            assert!((bar.world_from_solid.translation.vector - h).norm() < 1e-12);
            assert!((h.z - d.handle_height_m).abs() < 1e-12);
            // a standoff's far end touches the leaf's face: its centre is half a standoff from the bar
            let standoff = solids[4].world_from_solid.translation.vector;
            let leaf = &solids[2];
            let leaf_from_world = leaf.world_from_solid.inverse();
            let face = leaf_from_world * nalgebra::Point3::from(standoff);
            assert!(
                (face.y.abs() - (0.5 * d.thickness_m + 0.5 * d.handle_standoff_m)).abs() < 1e-9,
                "standoff centre {face} in the leaf frame"
            );
        }
    }
}
