//! Why the controller did not do what it was asked, read from the problem at the measured state:
//! `likely_causes` when a QP fails (a constraint the state already violates: a collision shape inside
//! an obstacle, a joint outside its limits or its margin; task weights far enough apart to make the
//! QP ill-conditioned), `what_holds` when a stage times out (the collision margins and joint limits
//! the robot rests against, else the tasks whose costs balance the stage's EE task).
use crate::collision::CollisionWorld;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use nalgebra::{DMatrix, DVector, Vector3};
use wbmpc_core::collision::CollisionRows;
use wbmpc_core::model::{BaseKind, KinematicsData, RobotModel};
use wbmpc_core::ocp::problem::RobotBounds;
use wbmpc_core::ocp::{HorizonParams, TaskId};

/// Positive weights further apart than this (max / min over a knot) make the QP ill-conditioned.
const WEIGHT_SPREAD_MAX: f64 = 1e8;

/// The likely causes of a failed solve at `x`, most telling first (empty when none is found).
pub fn likely_causes(
    model: &RobotModel,
    collision: &CollisionWorld,
    params: &HorizonParams,
    task_names: &[String],
    x: &DVector<f64>,
    kin: &mut KinematicsData,
) -> Vec<String> {
    let mut causes = Vec::new();
    if x.len() != model.nx() {
        return causes;
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        causes.push(format!(
            "the measured state's entry {i} ({}) is {}",
            model
                .state_names()
                .get(i)
                .map_or("?".to_string(), |s| s.clone()),
            x[i]
        ));
        return causes;
    }
    // collision shapes already closer than the margin: the constraint d >= margin cannot hold at knot 0
    for pair in near_pairs(model, collision, x, kin, 0.0) {
        let NearPair {
            what,
            other,
            distance,
            margin,
            ..
        } = pair;
        causes.push(if distance < 0.0 {
            format!(
                "collision shape {what} is {:.3} m inside {other} at the measured state",
                -distance
            )
        } else {
            format!(
                "collision shape {what} is {distance:.3} m from {other} at the measured state, within the margin {margin} m"
            )
        });
    }
    let bounds = RobotBounds::of(model);
    for (j, joint) in model.arm_joints().iter().enumerate() {
        let q = x[3 + j];
        if q < joint.lower || q > joint.upper {
            let by = (joint.lower - q).max(q - joint.upper);
            causes.push(format!(
                "{} is outside its limits [{:.3}, {:.3}] rad by {by:.3} rad ({q:.3} rad)",
                joint.name, joint.lower, joint.upper
            ));
        } else if q < bounds.q_lo[j] || q > bounds.q_hi[j] {
            causes.push(format!(
                "{} is within the robot's limit margin ({} rad) of its limits [{:.3}, {:.3}] rad ({q:.3} rad)",
                joint.name,
                model.position_margin(),
                joint.lower,
                joint.upper
            ));
        }
    }
    // weights many orders apart at one knot
    let w = &params.weights;
    let knots = (0..w.n_tasks())
        .map(|i| w.row(TaskId(i)).len())
        .max()
        .unwrap_or(0);
    for k in 0..knots {
        let positive = (0..w.n_tasks())
            .filter_map(|i| w.row(TaskId(i)).get(k).map(|v| (i, *v)))
            .filter(|(_, v)| *v > 0.0);
        let (mut lo, mut hi) = ((usize::MAX, f64::INFINITY), (usize::MAX, 0.0));
        for (i, v) in positive {
            if v < lo.1 {
                lo = (i, v);
            }
            if v > hi.1 {
                hi = (i, v);
            }
        }
        if lo.0 != usize::MAX && hi.1 / lo.1 > WEIGHT_SPREAD_MAX {
            let name = |i: usize| task_names.get(i).map_or("?", |s| s.as_str());
            causes.push(format!(
                "task weights {:.1e} ('{}') and {:.1e} ('{}') at knot {k} are {:.0e} apart: the QP is ill-conditioned",
                hi.1,
                name(hi.0),
                lo.1,
                name(lo.0),
                hi.1 / lo.1
            ));
            break;
        }
    }
    causes
}

/// A collision pair closer than its margin plus some slack, in words.
struct NearPair {
    /// the robot's shape, e.g. "panda_link6 capsule 1"
    what: String,
    /// the world solid ("'table'") or the robot's other shape
    other: String,
    /// signed distance, m
    distance: f64,
    /// the pair's margin, m
    margin: f64,
    /// d distance / d x at the state (the constraint row's gradient)
    gradient: DVector<f64>,
}

/// The collision pairs at `x` closer than their margin plus `slack_m`, closest first.
fn near_pairs(
    model: &RobotModel,
    collision: &CollisionWorld,
    x: &DVector<f64>,
    kin: &mut KinematicsData,
    slack_m: f64,
) -> Vec<NearPair> {
    model.forward_kinematics(&x.as_slice()[3..], kin);
    let g = model.collision();
    let mut rows = CollisionRows::new(model.nx(), 2 * (g.shapes.len() + g.self_pairs.len()).max(1));
    let obstacles = collision.obstacles();
    let near = rows.evaluate(
        model,
        g,
        x.as_slice(),
        kin,
        obstacles,
        g.max_margin() + slack_m,
    );
    let mut pairs: Vec<NearPair> = near
        .iter()
        .filter(|r| r.distance < g.margin_for(r.pair) + slack_m)
        .map(|row| {
            let (what, other) = collision.pair_names(model, row.pair);
            NearPair {
                what,
                other,
                distance: row.distance,
                margin: g.margin_for(row.pair),
                gradient: row.gradient.clone(),
            }
        })
        .collect();
    pairs.sort_by(|a, b| (a.distance - a.margin).total_cmp(&(b.distance - b.margin)));
    pairs
}

/// A constraint this close to its bound counts as one the robot rests against (m for collision
/// margins, rad for joint limits).
const AT_BOUND: f64 = 2e-3;

/// What holds the robot at `x` (a stage timed out short of its target), one sentence. The
/// candidates are the collision pairs at their margin and the arm joints at their limits (within
/// `AT_BOUND`). With the EE's target (world, m) it tests them: the body's best small move towards the
/// target (`ee_progress`) with and without them. When they cost less than half of that progress,
/// or there are none, the tasks' costs balance there, and their weights at the first knot are
/// named; when no small move brings the EE closer at all, the posture is named (stretched out or
/// folded); else the candidates that block the move, strongest first. Without a target, the
/// candidates are named if there are any.
pub fn what_holds(
    model: &RobotModel,
    collision: &CollisionWorld,
    params: &HorizonParams,
    task_names: &[String],
    x: &DVector<f64>,
    kin: &mut KinematicsData,
    ee_target: Option<Vector3<f64>>,
) -> String {
    if x.len() != model.nx() || x.iter().any(|v| !v.is_finite()) {
        return "the measured state is not usable".to_string();
    }
    // (what, a): the candidate keeps a^T dx >= 0 for a state step dx
    let mut held: Vec<(String, DVector<f64>)> = Vec::new();
    for p in near_pairs(model, collision, x, kin, AT_BOUND) {
        held.push((
            format!(
                "{} {:.1} mm from {} (margin {:.1} mm)",
                p.what,
                p.distance * 1e3,
                p.other,
                p.margin * 1e3
            ),
            p.gradient,
        ));
    }
    let bounds = RobotBounds::of(model);
    let unit = |i: usize, sign: f64| {
        let mut a = DVector::zeros(model.nx());
        a[i] = sign;
        a
    };
    for (j, joint) in model.arm_joints().iter().enumerate() {
        let q = x[3 + j];
        let limit = |side: &str, at: f64| {
            format!(
                "{} at its {side} limit ({q:.3} rad, limit {at:.3} rad less the margin {} rad)",
                joint.name,
                model.position_margin()
            )
        };
        if q <= bounds.q_lo[j] + AT_BOUND {
            held.push((limit("lower", joint.lower), unit(3 + j, 1.0)));
        } else if q >= bounds.q_hi[j] - AT_BOUND {
            held.push((limit("upper", joint.upper), unit(3 + j, -1.0)));
        }
    }
    let names = |items: &[&(String, DVector<f64>)]| {
        items
            .iter()
            .map(|(w, _)| w.as_str())
            .collect::<Vec<_>>()
            .join("; ")
    };
    let all: Vec<&(String, DVector<f64>)> = held.iter().collect();
    let rows: Vec<DVector<f64>> = held.iter().map(|(_, a)| a.clone()).collect();
    // an EE already at its target says nothing about what holds the rest of the body
    let progress = ee_target
        .and_then(|t| ee_progress(model, x, kin, t, &rows))
        .filter(|p| p.distance_m >= EE_AT_TARGET_M);
    match progress {
        Some(p) if p.free_m < MIN_PROGRESS_M => {
            let at = if held.is_empty() {
                String::new()
            } else {
                format!(" (at their bounds: {})", names(&all))
            };
            format!(
                "no small move of the body brings the EE closer: the arm is stretched out or folded \
                 towards its reference{at}"
            )
        }
        Some(p) if p.kept_m >= 0.5 * p.free_m => {
            let also = if held.is_empty() {
                String::new()
            } else {
                format!(
                    " (at its bound: {}; but the rest of the body could still move the EE closer)",
                    names(&all)
                )
            };
            costs_balance(params, task_names, &also)
        }
        Some(p) => {
            // the candidates that bind in the kept move, strongest first
            let top = p.duals.iter().cloned().fold(0.0, f64::max);
            let mut binding: Vec<(f64, &(String, DVector<f64>))> = p
                .duals
                .iter()
                .zip(&held)
                .filter(|(z, _)| **z > 1e-3 * top)
                .map(|(z, h)| (*z, h))
                .collect();
            binding.sort_by(|a, b| b.0.total_cmp(&a.0));
            let binding: Vec<_> = binding.into_iter().map(|(_, h)| h).collect();
            format!(
                "held by {}",
                names(if binding.is_empty() { &all } else { &binding })
            )
        }
        None if !held.is_empty() => format!("held by {}", names(&all)),
        None => costs_balance(params, task_names, ""),
    }
}

/// Closer than this to its target, the EE is there (what holds the robot is not the EE's way), m.
const EE_AT_TARGET_M: f64 = 5e-3;
/// Below this the EE cannot get closer by a small move (2 % of the move), m.
const MIN_PROGRESS_M: f64 = 1e-3;
/// The small move of `ee_progress`: at most this much per state entry (m, rad).
const SMALL_MOVE: f64 = 0.05;

/// How much closer to `target` the EE gets, to first order, by the best state step dx of at most
/// `SMALL_MOVE` per entry (a diff-drive base moving along its heading only): freely (`free_m`) and
/// keeping a^T dx >= 0 for each of `rows` (`kept_m`, with the rows' multipliers in `duals`). None
/// when the small QP (Clarabel) does not solve.
struct Progress {
    /// the EE's distance to the target, m
    distance_m: f64,
    free_m: f64,
    kept_m: f64,
    duals: Vec<f64>,
}

fn ee_progress(
    model: &RobotModel,
    x: &DVector<f64>,
    kin: &mut KinematicsData,
    target: Vector3<f64>,
    rows: &[DVector<f64>],
) -> Option<Progress> {
    let nx = model.nx();
    let mut jac = DMatrix::zeros(6, nx);
    let pose = model.ee_jacobian(x.as_slice(), kin, &mut jac);
    let e = target - pose.translation.vector;
    let j = jac.rows(0, 3).into_owned();
    // min |J dx - e|^2 (+ a small ridge) s.t. -a^T dx <= 0 for the kept rows, |dx_i| <= SMALL_MOVE:
    // the objective (P upper triangular, q) is the same with and without the rows
    let h = 2.0 * (j.transpose() * &j + DMatrix::identity(nx, nx) * 1e-9);
    let q: Vec<f64> = (-2.0 * j.transpose() * e).iter().cloned().collect();
    let p_rows: Vec<Vec<f64>> = (0..nx)
        .map(|r| {
            (0..nx)
                .map(|c| if c >= r { h[(r, c)] } else { 0.0 })
                .collect()
        })
        .collect();
    let p = CscMatrix::from(p_rows.iter().map(|r| r.iter()));
    let moved = |keep: &[DVector<f64>]| -> Option<(f64, Vec<f64>)> {
        let mut a_rows: Vec<Vec<f64>> = keep
            .iter()
            .map(|a| a.iter().map(|v| -v).collect())
            .collect();
        let mut b = vec![0.0; keep.len()];
        if matches!(model.base(), BaseKind::DiffDrive { .. }) {
            // no sideways step: -sin(theta) dx + cos(theta) dy = 0, as two inequalities
            let (s, c) = x[2].sin_cos();
            for sign in [1.0, -1.0] {
                let mut r = vec![0.0; nx];
                (r[0], r[1]) = (-sign * s, sign * c);
                a_rows.push(r);
                b.push(0.0);
            }
        }
        for i in 0..nx {
            for sign in [1.0, -1.0] {
                let mut r = vec![0.0; nx];
                r[i] = sign;
                a_rows.push(r);
                b.push(SMALL_MOVE);
            }
        }
        let a = CscMatrix::from(a_rows.iter().map(|r| r.iter()));
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .build()
            .ok()?;
        let cones = [NonnegativeConeT(b.len())];
        let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).ok()?;
        solver.solve();
        if !matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) {
            return None;
        }
        let dx = DVector::from_column_slice(&solver.solution.x);
        let closer = e.norm() - (&j * dx - e).norm();
        Some((closer, solver.solution.z[..keep.len()].to_vec()))
    };
    let (free_m, _) = moved(&[])?;
    let (kept_m, duals) = moved(rows)?;
    Some(Progress {
        distance_m: e.norm(),
        free_m,
        kept_m,
        duals,
    })
}

/// "no collision margin or joint limit holds it`also`: the tasks' costs balance there (weights ...)".
fn costs_balance(params: &HorizonParams, task_names: &[String], also: &str) -> String {
    let w = &params.weights;
    let mut weighted: Vec<String> = (0..w.n_tasks())
        .filter_map(|i| {
            let v = *w.row(TaskId(i)).first()?;
            (v > 0.0).then(|| format!("'{}' {v}", task_names.get(i).map_or("?", |s| s.as_str())))
        })
        .collect();
    if let Some(m) = params.manipulability_weight.first().filter(|m| **m > 0.0) {
        weighted.push(format!("manipulability {m}"));
    }
    if weighted.is_empty() {
        return format!(
            "no collision margin or joint limit holds it{also}, and no task has a weight at the first knot"
        );
    }
    format!(
        "no collision margin or joint limit holds it{also}: the tasks' costs balance there (weights \
         {}); the weight of the task that falls short against the others' decides how close it gets",
        weighted.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{run_to_end, ReachTarget, RunOptions, Session, SessionSettings};
    use std::sync::Arc;
    use wbmpc_core::world::World;
    use wbmpc_sim::KinematicSim;

    fn panda() -> Arc<RobotModel> {
        let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
        Arc::new(RobotModel::resolve("panda-diffdrive", &robots).expect("robot"))
    }

    /// A world of one box `name` on the floor at `center_xy_m`, of `size_m`.
    fn one_box(name: &str, center_xy_m: [f64; 2], size_m: [f64; 3]) -> World {
        let text = format!(
            "format = 1\nname = \"one_box\"\n[[boxes]]\nname = \"{name}\"\ncenter_xy_m = {center_xy_m:?}\nsize_m = {size_m:?}\n"
        );
        World::from_toml_str(&text, std::path::Path::new("one_box.toml")).expect("world")
    }

    /// A crate over the robot's start (the base at the origin).
    fn crate_at_start() -> World {
        one_box("crate", [0.0, 0.0], [0.6, 0.6, 0.5])
    }

    fn session(model: &Arc<RobotModel>, world: &World) -> Session {
        Session::with_source(
            model.clone(),
            CollisionWorld::of_world(world),
            Box::new(ReachTarget::new([1.0, 0.4, 0.8], false, 2.0, 0.0, 0.01)),
            SessionSettings::default(),
        )
        .expect("session")
    }

    #[test]
    fn a_robot_inside_a_box_and_a_joint_past_its_limit_are_named() {
        let model = panda();
        let world = crate_at_start();
        let s = session(&model, &world);
        let mut kin = KinematicsData::new(&model);
        let mut x = model.default_state();
        let upper = model.arm_joints()[3].upper;
        x[3 + 3] = upper + 0.1;
        let causes = likely_causes(
            &model,
            &CollisionWorld::of_world(&world),
            s.params(),
            s.task_names(),
            &x,
            &mut kin,
        );
        let all = causes.join("\n");
        assert!(
            all.contains("base_link[0] is") && all.contains("inside 'crate' at the measured state"),
            "{all}"
        );
        assert!(all.contains("panda_joint4 is outside its limits"), "{all}");
        assert!(all.contains("by 0.100 rad"), "{all}");
        // nothing wrong: nothing named
        let free = likely_causes(
            &model,
            &CollisionWorld::empty(),
            s.params(),
            s.task_names(),
            &model.default_state(),
            &mut kin,
        );
        assert!(free.is_empty(), "{free:?}");
    }

    /// A wall 0.2 m thick, 2 m tall, across the way 1.5 m ahead of the start.
    fn walled() -> World {
        one_box("wall", [1.5, 0.0], [0.2, 3.0, 2.0])
    }

    /// Drive the base of `x` forward until its clearance is 1 mm over the margin (bisection on x).
    fn to_margin(
        model: &RobotModel,
        collision: &mut CollisionWorld,
        x: &mut DVector<f64>,
        kin: &mut KinematicsData,
    ) {
        let margin = model.collision().margin_m;
        let (mut lo, mut hi) = (-1.0, 1.4);
        for _ in 0..60 {
            x[0] = 0.5 * (lo + hi);
            if collision.clearance(model, x, kin).0 > margin + 1e-3 {
                lo = x[0];
            } else {
                hi = x[0];
            }
        }
    }

    /// A stage that times out names what holds the robot: the base at its margin from a wall, a
    /// joint at its limit; with neither, the tasks and weights that balance each other.
    #[test]
    fn what_holds_the_robot_names_the_margin_the_limit_or_the_weights() {
        let model = panda();
        let world = walled();
        let s = session(&model, &world);
        let mut collision = CollisionWorld::of_world(&world);
        let mut kin = KinematicsData::new(&model);
        let mut x = model.default_state();
        to_margin(&model, &mut collision, &mut x, &mut kin);
        let held = what_holds(
            &model,
            &collision,
            s.params(),
            s.task_names(),
            &x,
            &mut kin,
            None,
        );
        assert!(held.starts_with("held by "), "{held}");
        assert!(held.contains("from 'wall' (margin 5.0 mm)"), "{held}");
        assert!(!held.contains("limit"), "{held}");
        // 5 cm further back the wall holds nothing; a joint at its limit margin does
        x[0] -= 0.05;
        let bounds = RobotBounds::of(&model);
        x[3 + 3] = bounds.q_lo[3];
        let held = what_holds(
            &model,
            &collision,
            s.params(),
            s.task_names(),
            &x,
            &mut kin,
            None,
        );
        assert!(!held.contains("'wall'"), "{held}");
        assert!(held.contains("panda_joint4 at its lower limit"), "{held}");
        // nothing binding: the weighted tasks are named (once a tick has set the weights)
        let mut s = session(
            &model,
            &World::from_toml_str("format = 1\nname = \"e\"", std::path::Path::new("e.toml"))
                .expect("world"),
        );
        let none = what_holds(
            &model,
            &CollisionWorld::empty(),
            s.params(),
            s.task_names(),
            &model.default_state(),
            &mut kin,
            None,
        );
        assert!(
            none.ends_with("no task has a weight at the first knot"),
            "{none}"
        );
        let mut sim = KinematicSim::new(model.clone(), 10);
        let options = RunOptions {
            max_duration_s: 0.05,
            ..RunOptions::default()
        };
        run_to_end(&mut s, &mut sim, options, &mut |_| {}).expect("run");
        let free = what_holds(
            &model,
            &CollisionWorld::empty(),
            s.params(),
            s.task_names(),
            &model.default_state(),
            &mut kin,
            None,
        );
        assert!(
            free.starts_with("no collision margin or joint limit"),
            "{free}"
        );
        let first = s.task_names().first().expect("a task");
        assert!(free.contains(&format!("'{first}'")), "{free}");
    }

    /// With the EE's target, what_holds tells a margin that blocks the way from one the rest of the
    /// body can move around.
    #[test]
    fn what_holds_tests_the_candidates_against_the_way_to_the_target() {
        let model = panda();
        let world = walled();
        let s = session(&model, &world);
        let collision = CollisionWorld::of_world(&world);
        let mut kin = KinematicsData::new(&model);
        let bounds = RobotBounds::of(&model);
        let ee = |x: &DVector<f64>, kin: &mut KinematicsData| {
            let mut jac = DMatrix::zeros(6, model.nx());
            model
                .ee_jacobian(x.as_slice(), kin, &mut jac)
                .translation
                .vector
        };
        // the base moved up to the wall's margin (bisection on x), the arm as `arm`
        let at_wall = |arm: &[f64], kin: &mut KinematicsData| {
            let mut x = model.default_state();
            for (j, q) in arm.iter().enumerate() {
                x[3 + j] = q.clamp(bounds.q_lo[j], bounds.q_hi[j]);
            }
            to_margin(&model, &mut CollisionWorld::of_world(&world), &mut x, kin);
            x
        };
        let held = |x: &DVector<f64>, target: Vector3<f64>, kin: &mut KinematicsData| {
            what_holds(
                &model,
                &collision,
                s.params(),
                s.task_names(),
                x,
                kin,
                Some(target),
            )
        };
        // the ready pose at the wall, a target 10 cm to the side: the arm can move there, so the
        // wall's margin is not what holds it
        let ready: Vec<f64> = model.default_state().as_slice()[3..].to_vec();
        let x = at_wall(&ready, &mut kin);
        let side = ee(&x, &mut kin) + Vector3::new(0.0, 0.1, 0.0);
        let m = held(&x, side, &mut kin);
        assert!(
            m.starts_with("no collision margin or joint limit holds it (at its bound: base_link"),
            "{m}"
        );
        assert!(
            m.contains("from 'wall'") && m.contains("could still move the EE closer"),
            "{m}"
        );
        // without the target the margin is all it can name
        let m = what_holds(
            &model,
            &collision,
            s.params(),
            s.task_names(),
            &x,
            &mut kin,
            None,
        );
        assert!(m.starts_with("held by base_link"), "{m}");
        // the arm stretched out forward (joint 2 at 90 degrees, the elbow straight), a target 30 cm
        // further on through the wall: only the base could take the EE there, and the wall holds it
        let mut forward = vec![0.0; ready.len()];
        forward[1] = std::f64::consts::FRAC_PI_2;
        forward[3] = 0.0;
        forward[5] = std::f64::consts::FRAC_PI_2;
        let x = at_wall(&forward, &mut kin);
        let ahead = ee(&x, &mut kin) + Vector3::new(0.3, 0.0, 0.0);
        let m = held(&x, ahead, &mut kin);
        assert!(
            m.starts_with("held by ") && m.contains("from 'wall'"),
            "{m}"
        );
        // 1 m back from the wall, the same target 1.3 m ahead: the wall holds nothing
        let mut back = x.clone();
        back[0] -= 1.0;
        let m = held(&back, ahead, &mut kin);
        assert!(
            m.starts_with("no collision margin or joint limit holds it"),
            "the base can drive on: {m}"
        );
        // an EE at its target: the candidates are named as they are
        let m = held(&x, ee(&x, &mut kin), &mut kin);
        assert!(
            m.starts_with("held by ") && m.contains("from 'wall'"),
            "{m}"
        );
    }

    /// Regression: a robot that started inside a box got "QP primalinfeasible" and no cause.
    #[test]
    fn a_failed_solve_at_a_start_inside_a_box_names_the_box() {
        let model = panda();
        let world = crate_at_start();
        let mut s = session(&model, &world);
        let mut sim = KinematicSim::new(model.clone(), 10);
        let out = run_to_end(
            &mut s,
            &mut sim,
            RunOptions {
                max_duration_s: 1.0,
                ..RunOptions::default()
            },
            &mut |_| {},
        )
        .expect("run");
        let notes = out.metrics.diagnostics.join("\n");
        assert!(out.metrics.solver_failures > 0, "{notes}");
        assert!(notes.contains("likely cause: collision shape"), "{notes}");
        assert!(
            notes.contains("inside 'crate' at the measured state"),
            "{notes}"
        );
    }
}
