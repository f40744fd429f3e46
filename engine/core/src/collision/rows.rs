//! `CollisionRows`: per knot, the collision constraints signed distance >= margin, linearised. A broad
//! phase culls the pairs whose bounding spheres and boxes are farther apart than the activation
//! distance; parry gives the rest their signed distance, witness points and normal; the closest pairs,
//! at most `max_rows`, become rows with the exact gradient d(distance)/dx = -n^T J_p at the witness
//! points (valid while the nearest features stay the same).
use super::geometry::{point_aabb_distance, PlacedShape};
use super::obstacles::Obstacles;
use super::query::{shape_shape, shape_solid, Proximity};
use super::robot_geometry::RobotGeometry;
use crate::model::{world_from_base, KinematicsData, RobotModel};
use nalgebra::{DMatrix, DVector, Point3};

/// Which two shapes a distance is between.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PairRef {
    /// robot shape `shape` and obstacle `solid`
    World { shape: usize, solid: usize },
    /// robot shapes `a` < `b` (self-collision)
    Robot { a: usize, b: usize },
}

/// One linearised constraint: distance + gradient . dx >= margin.
#[derive(Clone, Debug)]
pub struct CollisionRow {
    pub pair: PairRef,
    /// signed distance at the linearisation point, m
    pub distance: f64,
    /// d distance / d x (length nx)
    pub gradient: DVector<f64>,
}

/// Buffers for one knot's rows (no allocation per call once grown).
pub struct CollisionRows {
    max_rows: usize,
    placed: Vec<PlacedShape>,
    bounds: Vec<(Point3<f64>, f64)>,
    candidates: Vec<PairRef>,
    near: Vec<(PairRef, Proximity)>,
    rows: Vec<CollisionRow>,
    n_rows: usize,
    jac_a: DMatrix<f64>,
    jac_b: DMatrix<f64>,
}

impl CollisionRows {
    pub fn new(nx: usize, max_rows: usize) -> Self {
        CollisionRows {
            max_rows,
            placed: Vec::new(),
            bounds: Vec::new(),
            candidates: Vec::new(),
            near: Vec::new(),
            rows: (0..max_rows)
                .map(|_| CollisionRow {
                    pair: PairRef::Robot { a: 0, b: 0 },
                    distance: f64::INFINITY,
                    gradient: DVector::zeros(nx),
                })
                .collect(),
            n_rows: 0,
            jac_a: DMatrix::zeros(6, nx),
            jac_b: DMatrix::zeros(6, nx),
        }
    }

    /// The most rows `evaluate` returns.
    pub fn max_rows(&self) -> usize {
        self.max_rows
    }

    /// Place the shapes at `x` and keep the pairs whose bounds are within `activation_m` of each other:
    /// bounding spheres of the robot shapes against each other and against the obstacles' bounding
    /// boxes. The bounds hold the shapes, so no pair whose distance is within `activation_m` is dropped.
    /// `kin` holds the forward kinematics of x's arm joints.
    pub fn broad_phase(
        &mut self,
        geometry: &RobotGeometry,
        x: &[f64],
        kin: &KinematicsData,
        obstacles: &Obstacles,
        activation_m: f64,
    ) -> &[PairRef] {
        self.placed.clear();
        self.bounds.clear();
        for i in 0..geometry.shapes.len() {
            let p = geometry.place(i, x, kin);
            self.bounds.push(p.bounding_sphere());
            self.placed.push(p);
        }
        self.candidates.clear();
        for (shape, (c, r)) in self.bounds.iter().enumerate() {
            for solid in 0..obstacles.len() {
                if leaves_out(geometry, obstacles, shape, solid) {
                    continue;
                }
                let (lo, hi) = obstacles.aabb(solid);
                if point_aabb_distance(c, lo, hi) - r <= activation_m {
                    self.candidates.push(PairRef::World { shape, solid });
                }
            }
        }
        for &(a, b) in &geometry.self_pairs {
            let ((ca, ra), (cb, rb)) = (self.bounds[a], self.bounds[b]);
            if (ca - cb).norm() - ra - rb <= activation_m {
                self.candidates.push(PairRef::Robot { a, b });
            }
        }
        &self.candidates
    }

    /// The rows at state `x` (at most `max_rows`, the closest pairs within `activation_m`, ordered by
    /// pair so that a row keeps its pair from tick to tick). `kin` holds the forward kinematics of x's
    /// arm joints.
    pub fn evaluate(
        &mut self,
        model: &RobotModel,
        geometry: &RobotGeometry,
        x: &[f64],
        kin: &KinematicsData,
        obstacles: &Obstacles,
        activation_m: f64,
    ) -> &[CollisionRow] {
        self.broad_phase(geometry, x, kin, obstacles, activation_m);
        self.near.clear();
        for &pair in &self.candidates {
            let p = match pair {
                PairRef::World { shape, solid } => shape_solid(
                    &self.placed[shape],
                    &obstacles.solids()[solid],
                    activation_m,
                ),
                PairRef::Robot { a, b } => {
                    shape_shape(&self.placed[a], &self.placed[b], activation_m)
                }
            };
            if let Some(p) = p {
                self.near.push((pair, p));
            }
        }
        if self.near.len() > self.max_rows {
            self.near.select_nth_unstable_by(self.max_rows, |a, b| {
                a.1.distance.total_cmp(&b.1.distance)
            });
            self.near.truncate(self.max_rows);
        }
        self.near.sort_unstable_by_key(|(pair, _)| *pair);
        let base_from_world = world_from_base(x[0], x[1], x[2]).inverse();
        self.n_rows = self.near.len();
        for (r, (pair, p)) in self.near.iter().enumerate() {
            let row = &mut self.rows[r];
            row.pair = *pair;
            row.distance = p.distance;
            let (a, other) = match *pair {
                PairRef::World { shape, .. } => (shape, None),
                PairRef::Robot { a, b } => (a, Some(b)),
            };
            let pa = base_from_world * p.point_on_robot;
            model.point_jacobian_with_fk(
                x,
                geometry.shapes[a].link,
                &pa.coords,
                kin,
                &mut self.jac_a,
            );
            for c in 0..row.gradient.len() {
                row.gradient[c] = -(p.normal.x * self.jac_a[(0, c)]
                    + p.normal.y * self.jac_a[(1, c)]
                    + p.normal.z * self.jac_a[(2, c)]);
            }
            if let Some(b) = other {
                let pb = base_from_world * p.point_on_other;
                model.point_jacobian_with_fk(
                    x,
                    geometry.shapes[b].link,
                    &pb.coords,
                    kin,
                    &mut self.jac_b,
                );
                for c in 0..row.gradient.len() {
                    row.gradient[c] += p.normal.x * self.jac_b[(0, c)]
                        + p.normal.y * self.jac_b[(1, c)]
                        + p.normal.z * self.jac_b[(2, c)];
                }
            }
        }
        &self.rows[..self.n_rows]
    }

    /// The signed distance of every self pair of `geometry` at `x` into `out` (in the order of
    /// `geometry.self_pairs`; m). `kin` holds the forward kinematics of x's arm joints.
    pub fn self_distances(
        &mut self,
        geometry: &RobotGeometry,
        x: &[f64],
        kin: &KinematicsData,
        out: &mut [f64],
    ) {
        self.placed.clear();
        for i in 0..geometry.shapes.len() {
            self.placed.push(geometry.place(i, x, kin));
        }
        for (o, &(a, b)) in out.iter_mut().zip(&geometry.self_pairs) {
            *o = shape_shape(&self.placed[a], &self.placed[b], 1e3)
                .map_or(f64::INFINITY, |q| q.distance);
        }
    }

    /// The smallest signed distance over every robot-obstacle and self pair at `x`, and its pair (m;
    /// +inf without pairs). Exhaustive (no broad phase, no activation distance), for records and
    /// diagnostics. `kin` holds the forward kinematics of x's arm joints.
    pub fn clearance(
        &mut self,
        geometry: &RobotGeometry,
        x: &[f64],
        kin: &KinematicsData,
        obstacles: &Obstacles,
    ) -> (f64, Option<PairRef>) {
        self.placed.clear();
        for i in 0..geometry.shapes.len() {
            self.placed.push(geometry.place(i, x, kin));
        }
        let mut best = (f64::INFINITY, None);
        let far = 1e3;
        for (shape, p) in self.placed.iter().enumerate() {
            for (solid, s) in obstacles.solids().iter().enumerate() {
                if leaves_out(geometry, obstacles, shape, solid) {
                    continue;
                }
                if let Some(q) = shape_solid(p, s, far) {
                    if q.distance < best.0 {
                        best = (q.distance, Some(PairRef::World { shape, solid }));
                    }
                }
            }
        }
        for &(a, b) in &geometry.self_pairs {
            if let Some(q) = shape_shape(&self.placed[a], &self.placed[b], far) {
                if q.distance < best.0 {
                    best = (q.distance, Some(PairRef::Robot { a, b }));
                }
            }
        }
        best
    }
}

/// Whether the pair (robot shape, obstacle solid) has no constraint: a base or gripper shape against a
/// solid the running stage lets them touch.
fn leaves_out(geometry: &RobotGeometry, obstacles: &Obstacles, shape: usize, solid: usize) -> bool {
    obstacles.touchable(solid)
        && geometry
            .may_touch_allowed
            .get(shape)
            .copied()
            .unwrap_or(false)
}
