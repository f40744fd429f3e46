//! The shapes collision is computed between: the robot's spheres and capsules, fixed to its links, and the
//! world's solids (cuboids and upright or tilted cylinders), with the bounds the broad phase culls with.
use crate::model::FrameId;
use nalgebra::{Isometry3, Point3, Vector3};

/// A robot shape in its link's frame.
#[derive(Clone, Debug, PartialEq)]
pub enum RobotShapeKind {
    /// the points within the radius of `center`
    Sphere { center: Vector3<f64> },
    /// the points within the radius of the segment a-b
    Capsule { a: Vector3<f64>, b: Vector3<f64> },
}

/// A sphere or capsule fixed to a robot link (m, link frame).
#[derive(Clone, Debug, PartialEq)]
pub struct RobotShape {
    pub link: FrameId,
    pub link_name: String,
    pub kind: RobotShapeKind,
    pub radius: f64,
}

impl RobotShape {
    /// The segment's end points in the link frame (both the centre for a sphere).
    pub fn segment(&self) -> (Vector3<f64>, Vector3<f64>) {
        match &self.kind {
            RobotShapeKind::Sphere { center } => (*center, *center),
            RobotShapeKind::Capsule { a, b } => (*a, *b),
        }
    }
    /// "sphere" or "capsule"
    pub fn kind_name(&self) -> &'static str {
        match self.kind {
            RobotShapeKind::Sphere { .. } => "sphere",
            RobotShapeKind::Capsule { .. } => "capsule",
        }
    }
}

/// A robot shape placed in the world at one state: a capsule from `a` to `b` (a sphere when a == b).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlacedShape {
    pub a: Point3<f64>,
    pub b: Point3<f64>,
    pub radius: f64,
}

impl PlacedShape {
    /// Centre and radius of a sphere holding the whole shape.
    pub fn bounding_sphere(&self) -> (Point3<f64>, f64) {
        let mid = nalgebra::center(&self.a, &self.b);
        (mid, self.radius + 0.5 * (self.b - self.a).norm())
    }
}

/// A world solid in its own frame.
#[derive(Clone, Debug, PartialEq)]
pub enum SolidKind {
    /// a box with these half extents along the frame's axes
    Cuboid { half_extents: Vector3<f64> },
    /// a cylinder about the frame's z axis, from -half_height to +half_height
    Cylinder { radius: f64, half_height: f64 },
}

/// A solid placed in the world (m).
#[derive(Clone, Debug, PartialEq)]
pub struct Solid {
    pub kind: SolidKind,
    pub world_from_solid: Isometry3<f64>,
}

impl Solid {
    /// The world-axis-aligned box holding the solid: (min, max).
    pub fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        let r = self.world_from_solid.rotation.to_rotation_matrix();
        let m = r.matrix();
        let local = match &self.kind {
            SolidKind::Cuboid { half_extents } => *half_extents,
            SolidKind::Cylinder {
                radius,
                half_height,
            } => Vector3::new(*radius, *radius, *half_height),
        };
        // half extent along world axis i: sum_j |R_ij| h_j (a cylinder's box in its frame holds it)
        let half = m.abs() * local;
        let c = Point3::from(self.world_from_solid.translation.vector);
        (c - half, c + half)
    }
}

/// Distance from `p` to the box [lo, hi] (0 inside), m.
pub(crate) fn point_aabb_distance(p: &Point3<f64>, lo: &Point3<f64>, hi: &Point3<f64>) -> f64 {
    let mut s = 0.0;
    for i in 0..3 {
        let d = (lo[i] - p[i]).max(p[i] - hi[i]).max(0.0);
        s += d * d;
    }
    s.sqrt()
}
