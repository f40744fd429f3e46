//! 3-D collision: the robot's spheres and capsules against the world's solids and against each other.
//! `geometry` holds the shapes, `query` is the only place that talks to parry (a later switch of the
//! collision library touches that file only), `robot_geometry` the robot file's shapes and the self pairs,
//! `obstacles` the world's solids as the controllers see them this tick, and `rows` turns distances into
//! linearised constraint rows (signed distance >= margin) with their exact gradients.
mod geometry;
mod obstacles;
mod query;
mod robot_geometry;
mod rows;

pub use geometry::{PlacedShape, RobotShape, RobotShapeKind, Solid, SolidKind};
pub use obstacles::Obstacles;
pub use query::{shape_shape, shape_solid, Proximity};
pub use robot_geometry::{self_pairs, RobotGeometry};
pub use rows::{CollisionRow, CollisionRows, PairRef};

#[cfg(test)]
mod tests;
