//! `Shape2`: the floor-plane footprints obstacles are reduced to, and their signed distance (the
//! distance field the MPC and the IK-WBC keep the collision circles out of is built from them).
use nalgebra::{Point2, Vector2};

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

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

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
