//! The one file that calls parry (parry3d-f64 0.25, the last series on nalgebra 0.34): signed distances
//! with witness points and contact normals between placed robot shapes and world solids. Everything else
//! in wbmpc sees only `Proximity`.
use super::geometry::{PlacedShape, Solid, SolidKind};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::query::{closest_points, contact, ClosestPoints};
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Cylinder, Segment, Shape};

/// The nearest points of two shapes and the signed distance between them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Proximity {
    /// signed distance, m (negative: penetration depth)
    pub distance: f64,
    /// witness point on the (first) robot shape's surface, world frame
    pub point_on_robot: Point3<f64>,
    /// witness point on the other shape's surface, world frame
    pub point_on_other: Point3<f64>,
    /// unit contact normal, world frame, out of the robot shape toward the other: moving the robot
    /// shape's witness point by dp changes the distance by -normal . dp
    pub normal: Vector3<f64>,
}

/// A robot shape as a parry shape (no allocation: both kinds are plain values).
enum RobotParry {
    Ball(Ball),
    Capsule(Capsule),
}

impl RobotParry {
    fn shape(&self) -> &dyn Shape {
        match self {
            RobotParry::Ball(b) => b,
            RobotParry::Capsule(c) => c,
        }
    }
}

/// The robot shape in world coordinates: a capsule's end points are world points (identity pose), a
/// sphere sits at its centre.
fn robot_parry(s: &PlacedShape) -> (Isometry3<f64>, RobotParry) {
    if s.a == s.b {
        (
            Isometry3::from_parts(Translation3::from(s.a.coords), UnitQuaternion::identity()),
            RobotParry::Ball(Ball::new(s.radius)),
        )
    } else {
        (
            Isometry3::identity(),
            RobotParry::Capsule(Capsule::new(s.a, s.b, s.radius)),
        )
    }
}

fn proximity(
    pos1: &Isometry3<f64>,
    g1: &dyn Shape,
    pos2: &Isometry3<f64>,
    g2: &dyn Shape,
    max_distance: f64,
) -> Option<Proximity> {
    let c = contact(pos1, g1, pos2, g2, max_distance).ok()??;
    Some(Proximity {
        distance: c.dist,
        point_on_robot: c.point1,
        point_on_other: c.point2,
        normal: c.normal1.into_inner(),
    })
}

/// Signed distance between a robot shape and a world solid, if it is at most `max_distance`.
pub fn shape_solid(s: &PlacedShape, solid: &Solid, max_distance: f64) -> Option<Proximity> {
    let (pos1, g1) = robot_parry(s);
    match &solid.kind {
        SolidKind::Cuboid { half_extents } => proximity(
            &pos1,
            g1.shape(),
            &solid.world_from_solid,
            &Cuboid::new(*half_extents),
            max_distance,
        ),
        SolidKind::Cylinder {
            radius,
            half_height,
        } => {
            // parry's cylinder runs along its local y; ours along z
            let y_to_z =
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
            let pos2 =
                solid.world_from_solid * Isometry3::from_parts(Translation3::identity(), y_to_z);
            proximity(
                &pos1,
                g1.shape(),
                &pos2,
                &Cylinder::new(*half_height, *radius),
                max_distance,
            )
        }
    }
}

/// Signed distance between two robot shapes, if it is at most `max_distance` (the normal points from
/// `a` toward `b`, `point_on_robot` is on `a`). It comes from the closest points of the two segments
/// (closed form, exact), less the radii; crossing segments get minus both radii.
pub fn shape_shape(a: &PlacedShape, b: &PlacedShape, max_distance: f64) -> Option<Proximity> {
    let id = Isometry3::identity();
    let reach = max_distance + a.radius + b.radius;
    match closest_points(
        &id,
        &Segment::new(a.a, a.b),
        &id,
        &Segment::new(b.a, b.b),
        reach,
    )
    .ok()?
    {
        ClosestPoints::Disjoint => return None,
        ClosestPoints::WithinMargin(pa, pb) => {
            let d = pb - pa;
            let len = d.norm();
            if len > 1e-9 {
                let normal = d / len;
                return Some(Proximity {
                    distance: len - a.radius - b.radius,
                    point_on_robot: pa + normal * a.radius,
                    point_on_other: pb - normal * b.radius,
                    normal,
                });
            }
        }
        ClosestPoints::Intersecting => {}
    }
    // the segments cross (parry's contact query reports 0 there): separating them takes about both radii
    // along their common normal; the witness points are the segments' middles
    let (da, db) = (a.b - a.a, b.b - b.a);
    let normal = da
        .cross(&db)
        .try_normalize(1e-12)
        .or_else(|| da.cross(&Vector3::z()).try_normalize(1e-12))
        .unwrap_or_else(Vector3::x);
    Some(Proximity {
        distance: -(a.radius + b.radius),
        point_on_robot: nalgebra::center(&a.a, &a.b),
        point_on_other: nalgebra::center(&b.a, &b.b),
        normal,
    })
}
