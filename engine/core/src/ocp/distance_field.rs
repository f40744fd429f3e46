//! Distance fields for obstacle avoidance (paper eq. 11): the collision constraints r_j - d(p_j) <= 0 are
//! linearised with the field's value and gradient at each collision circle's centre on the floor plane.
use crate::world::Shape2;
use nalgebra::{Point2, Vector2};

/// A 2-D (floor plane) distance field: distance to the nearest obstacle and its gradient at a point.
pub trait DistanceField {
    /// (d, grad d) at `p`; d = +inf (and zero gradient) where there is nothing.
    fn distance_and_gradient(&self, p: &Point2<f64>) -> (f64, Vector2<f64>);
}

/// No obstacles at all.
pub struct EmptyField;

impl DistanceField for EmptyField {
    fn distance_and_gradient(&self, _p: &Point2<f64>) -> (f64, Vector2<f64>) {
        (f64::INFINITY, Vector2::zeros())
    }
}

/// The exact signed distance to a set of shapes (min over shapes). Shapes can be replaced between ticks
/// (the door leaf follows its measured angle) without reallocating.
#[derive(Clone, Debug, Default)]
pub struct ShapeField {
    pub shapes: Vec<Shape2>,
}

impl ShapeField {
    pub fn new(shapes: Vec<Shape2>) -> Self {
        ShapeField { shapes }
    }
    fn distance(&self, p: &Point2<f64>) -> (f64, usize) {
        let mut best = (f64::INFINITY, usize::MAX);
        for (i, s) in self.shapes.iter().enumerate() {
            let d = s.signed_distance(p);
            if d < best.0 {
                best = (d, i);
            }
        }
        best
    }
}

impl DistanceField for ShapeField {
    fn distance_and_gradient(&self, p: &Point2<f64>) -> (f64, Vector2<f64>) {
        let (d, i) = self.distance(p);
        if i == usize::MAX {
            return (f64::INFINITY, Vector2::zeros());
        }
        // gradient of the nearest shape's exact distance (piecewise smooth): central differences
        let s = &self.shapes[i];
        let h = 1e-7;
        let gx = (s.signed_distance(&Point2::new(p.x + h, p.y))
            - s.signed_distance(&Point2::new(p.x - h, p.y)))
            / (2.0 * h);
        let gy = (s.signed_distance(&Point2::new(p.x, p.y + h))
            - s.signed_distance(&Point2::new(p.x, p.y - h)))
            / (2.0 * h);
        (d, Vector2::new(gx, gy))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_and_box_distances_and_gradients() {
        let f = ShapeField::new(vec![
            Shape2::Circle {
                center: Point2::new(0.7, -0.5),
                radius: 0.25,
            },
            Shape2::Box {
                center: Point2::new(3.0, 0.0),
                half_extents: Vector2::new(0.5, 1.0),
                yaw: 0.0,
            },
        ]);
        let (d, g) = f.distance_and_gradient(&Point2::new(0.7, 0.5));
        assert!((d - 0.75).abs() < 1e-12 && (g - Vector2::new(0.0, 1.0)).norm() < 1e-6);
        let (d, g) = f.distance_and_gradient(&Point2::new(2.0, 0.2));
        assert!((d - 0.5).abs() < 1e-12 && (g - Vector2::new(-1.0, 0.0)).norm() < 1e-6);
        assert_eq!(
            EmptyField.distance_and_gradient(&Point2::origin()).0,
            f64::INFINITY
        );
    }
}
