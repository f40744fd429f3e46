//! Tests of the baseline: the assembled objective against finite differences of its definition, the
//! dampers in closed loop, input validation and the fault ladder.
use super::*;
use crate::collision::{CollisionRows, Obstacles, Solid, SolidKind};
use crate::model::{KinematicsData, Rk4Workspace, RobotModel};
use crate::ocp::residuals::{evaluate, KnotKinematics, ResidualBlock};
use crate::ocp::{HorizonParams, TaskKind, TaskSpec};
use crate::ocp::{OrientationError, TaskId, TaskReference};
use crate::qp::QpStatus;
use crate::solver::{ControlMode, TickReport};
use nalgebra::{DMatrix, DVector};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::sync::Arc;

fn panda() -> Arc<RobotModel> {
    Arc::new(
        RobotModel::resolve(
            "panda-diffdrive",
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots"),
        )
        .unwrap(),
    )
}

fn task(name: &str, kind: TaskKind, q: f64, m: &RobotModel) -> TaskSpec {
    let dim = kind.residual_dim(m.n_arm(), m.base().n_controls());
    TaskSpec {
        name: name.into(),
        kind,
        q_diag: vec![q; dim],
    }
}

fn params_for(c: &IkWbcController, n_knots: usize) -> HorizonParams {
    let m = c.model().clone();
    let ready = DVector::from_column_slice(m.ready_pose());
    HorizonParams::new(&c.tasks, n_knots, |t| {
        crate::ocp::tasks::placeholder_reference(&t.kind, m.n_arm(), m.base().n_controls(), &ready)
    })
}

/// The residual of task `i` at state x with controls u (for the wheel task) as a plain vector.
fn residual(
    c: &IkWbcController,
    i: usize,
    r: &TaskReference,
    x: &[f64],
    u: &[f64],
) -> DVector<f64> {
    let m = c.model();
    let mut data = KinematicsData::new(m);
    let mut jac = DMatrix::zeros(6, m.nx());
    let pose = m.ee_jacobian(x, &mut data, &mut jac);
    let kin = KnotKinematics {
        x,
        u: Some(u),
        world_from_ee: &pose,
        ee_jacobian: &jac,
        n_base_u: m.base().n_controls(),
    };
    let t = &c.tasks[i];
    let mut b = ResidualBlock::new(t.q_diag.len(), m.nx(), m.nu());
    evaluate(&t.kind, r, &kin, &mut b);
    b.e
}

/// The baseline's cost written from its definition, with every rate taken by finite differences
/// along the motion x +- h f(x, u): sum_i w_i ||e_i_dot + k e_i||^2_Q + ||u||^2_R + c_m d/dt(w_m / m)
/// - k_eps theta_eps omega.
fn direct_cost(c: &IkWbcController, p: &HorizonParams, x: &[f64], u: &[f64]) -> f64 {
    let m = c.model();
    let s = c.settings();
    // central differences: truncation O(h^2) ~ 1e-8; a smaller h leaves roundoff that the outer
    // difference in u amplifies
    let h = 1e-4;
    let mut xdot = DVector::zeros(m.nx());
    m.f(x, u, &mut xdot);
    let xp: Vec<f64> = x.iter().zip(xdot.iter()).map(|(a, d)| a + h * d).collect();
    let xm: Vec<f64> = x.iter().zip(xdot.iter()).map(|(a, d)| a - h * d).collect();
    let zero = vec![0.0; m.nu()];
    let mut cost = 0.0;
    for (i, t) in c.tasks.iter().enumerate() {
        let w = p.weights.get(TaskId(i), 0);
        let r = &p.refs[i][0];
        let mut stiff = 1.0;
        let v = if matches!(t.kind, TaskKind::WheelVelocity) {
            residual(c, i, r, x, u)
        } else {
            let e = residual(c, i, r, x, &zero);
            stiff = task_stiffening(e.norm(), s);
            let rate = (residual(c, i, r, &xp, &zero) - residual(c, i, r, &xm, &zero)) / (2.0 * h);
            rate + s.task_gain * e
        };
        for (k, q) in t.q_diag.iter().enumerate() {
            cost += w * stiff * q * v[k] * v[k];
        }
    }
    for (i, r) in s.control_cost.iter().enumerate() {
        cost += r * u[i] * u[i];
    }
    let mut data = KinematicsData::new(m);
    let inv_m_dot = (1.0 / m.manipulability(&xp[3..], s.manipulability_eps, &mut data)
        - 1.0 / m.manipulability(&xm[3..], s.manipulability_eps, &mut data))
        / (2.0 * h);
    cost += s.manipulability_gain * p.manipulability_weight[0] * inv_m_dot;
    let ee_on = c.tasks.iter().enumerate().any(|(i, t)| {
        p.weights.get(TaskId(i), 0) > 0.0
            && matches!(t.kind, TaskKind::EePose { .. } | TaskKind::EePosition)
    });
    if ee_on {
        // bearing of the EE in the base frame, and the turn rate theta_dot
        let mut data = KinematicsData::new(m);
        m.forward_kinematics(&x[3..], &mut data);
        let b = (data.base_from_link[m.ee_frame().0] * m.link_from_ee())
            .translation
            .vector;
        cost -= s.base_heading_gain * b.y.atan2(b.x) * xdot[2];
    }
    cost
}

#[test]
fn qp_objective_gradient_matches_finite_differences_of_the_cost() {
    let m = panda();
    let (na, nb) = (m.n_arm(), m.base().n_controls());
    let tasks = vec![
        task(
            "ee",
            TaskKind::EePose {
                orientation: OrientationError::Trace,
            },
            10.0,
            &m,
        ),
        task(
            "ee_rv",
            TaskKind::EePose {
                orientation: OrientationError::RotationVector,
            },
            3.0,
            &m,
        ),
        task("base", TaskKind::BasePosition, 5.0, &m),
        task("heading", TaskKind::BaseHeading, 2.0, &m),
        task("wheels", TaskKind::WheelVelocity, 1.5, &m),
        task("posture", TaskKind::Posture, 0.5, &m),
    ];
    let mut s = IkWbcSettings::for_robot(&m);
    s.task_gain = 1.7;
    s.task_rate_max = f64::INFINITY; // the cap rescales the offset only; checked separately below
    let mut c = IkWbcController::new(m.clone(), tasks, s).unwrap();
    let mut p = params_for(&c, 21);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for trial in 0..20 {
        let mut x = vec![
            rng.gen_range(-2.0..2.0),
            rng.gen_range(-2.0..2.0),
            rng.gen_range(-3.0..3.0),
        ];
        x.extend(
            m.arm_joints()
                .iter()
                .map(|j| rng.gen_range(j.lower + 0.3..j.upper - 0.3)),
        );
        let x = DVector::from_vec(x);
        let target = Isometry3::from_parts(
            Translation3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(0.3..1.0),
            ),
            UnitQuaternion::from_euler_angles(
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-1.5..1.5),
                rng.gen_range(-3.0..3.0),
            ),
        );
        p.refs[0][0] = TaskReference::Pose(target);
        p.refs[1][0] = TaskReference::Pose(target);
        p.refs[2][0] = TaskReference::Position2(Vector2::new(0.4, -0.3));
        p.refs[3][0] = TaskReference::Heading(0.7);
        p.refs[4][0] = TaskReference::Velocity(DVector::from_element(nb, 0.3));
        p.refs[5][0] = TaskReference::Posture(DVector::from_element(na, -0.2));
        let weights: Vec<f64> = (0..6).map(|_| rng.gen_range(0.1..3.0)).collect();
        let u = DVector::from_fn(m.nu(), |_, _| rng.gen_range(-1.0..1.0));
        // each task alone (so a failure names it), then all together with the manipulability term
        for only in (0..6).map(Some).chain([None]) {
            for (i, w) in weights.iter().enumerate() {
                let on = only.is_none_or(|o| o == i);
                p.weights.set(TaskId(i), 0, if on { *w } else { 0.0 });
            }
            p.manipulability_weight[0] = if only.is_none() { 0.05 } else { 0.0 };
            c.assemble_only(&x, &p, &Obstacles::default()).unwrap();
            let (_, grad) = c.qp_objective(&u);
            let h = 1e-3; // the cost is quadratic in u up to O(1e-8) terms
            for j in 0..m.nu() {
                let (mut up, mut um) = (u.clone(), u.clone());
                up[j] += h;
                um[j] -= h;
                let fd = (direct_cost(&c, &p, x.as_slice(), up.as_slice())
                    - direct_cost(&c, &p, x.as_slice(), um.as_slice()))
                    / (2.0 * h);
                assert!(
                    (grad[j] - fd).abs() <= 1e-5 * (1.0 + fd.abs()),
                    "trial {trial}, task {only:?}: dJ/du{j} = {} vs fd {fd}",
                    grad[j]
                );
            }
        }
    }
}

#[test]
fn task_rate_cap_scales_the_desired_rate_to_its_maximum() {
    let m = panda();
    let tasks = vec![task("base", TaskKind::BasePosition, 1.0, &m)];
    let mut s = IkWbcSettings::for_robot(&m);
    s.task_gain = 2.0;
    s.task_rate_max = 0.5;
    let mut c = IkWbcController::new(m.clone(), tasks, s).unwrap();
    let mut p = params_for(&c, 1);
    p.weights.set(TaskId(0), 0, 1.0);
    p.refs[0][0] = TaskReference::Position2(Vector2::new(3.0, 4.0)); // e = (-3, -4), |k e| = 10
    c.assemble_only(&m.default_state(), &p, &Obstacles::default())
        .unwrap();
    assert!((c.offsets[0][0] + 0.3).abs() < 1e-12 && (c.offsets[0][1] + 0.4).abs() < 1e-12);
}

#[test]
fn tasks_stiffen_near_their_target_up_to_the_cap() {
    let m = panda();
    let mut s = IkWbcSettings::for_robot(&m);
    assert_eq!(task_stiffening(1.0, &s), 1.0);
    assert!((task_stiffening(0.01, &s) - 5.0).abs() < 1e-12);
    assert_eq!(task_stiffening(0.0, &s), 100.0);
    s.task_stiffening_error_m = 0.0;
    assert_eq!(task_stiffening(1e-6, &s), 1.0);
}

fn simulate(
    c: &mut IkWbcController,
    p: &HorizonParams,
    obstacles: &Obstacles,
    x0: DVector<f64>,
    ticks: usize,
    mut each: impl FnMut(&DVector<f64>, &TickReport),
) -> DVector<f64> {
    let m = c.model().clone();
    let mut ws = Rk4Workspace::new(&m);
    let mut x = x0;
    for _ in 0..ticks {
        let r = c.tick(&x, p, obstacles);
        each(&x, &r);
        let (u, _) = c.command();
        x = m.integrate(x.as_slice(), u.as_slice(), 0.01, 2, &mut ws);
    }
    x
}

#[test]
fn joint_dampers_keep_every_joint_inside_its_limits() {
    let m = panda();
    let tasks = vec![task("posture", TaskKind::Posture, 10.0, &m)];
    // the joints alone: self-collision (which stops the folded arm short of some limits) off
    let mut settings = IkWbcSettings::for_robot(&m);
    settings.collision = Default::default();
    let mut c = IkWbcController::new(m.clone(), tasks, settings).unwrap();
    let (q_lo, q_hi) = (c.q_bounds().0.to_vec(), c.q_bounds().1.to_vec());
    let mut p = params_for(&c, 21);
    p.weights.fill_row(TaskId(0), 50.0);
    // even joints pulled 1 rad past the upper limit, odd ones past the lower
    let target: Vec<f64> = m
        .arm_joints()
        .iter()
        .enumerate()
        .map(|(j, a)| {
            if j % 2 == 0 {
                a.upper + 1.0
            } else {
                a.lower - 1.0
            }
        })
        .collect();
    p.refs[0][0] = TaskReference::Posture(DVector::from_vec(target));
    let mut worst: f64 = f64::INFINITY;
    let x = simulate(
        &mut c,
        &p,
        &Obstacles::default(),
        m.default_state(),
        800,
        |x, r| {
            assert_eq!(r.mode, ControlMode::Tracking, "{:?}", r);
            for j in 0..q_lo.len() {
                worst = worst.min(x[3 + j] - q_lo[j]).min(q_hi[j] - x[3 + j]);
            }
        },
    );
    assert!(
        worst >= 0.0,
        "a joint went {} rad past its margin-shrunk limit",
        -worst
    );
    // and the dampers let each joint come close to its stop distance (0.02 rad inside)
    for j in 0..q_lo.len() {
        let gap = if j % 2 == 0 {
            q_hi[j] - x[3 + j]
        } else {
            x[3 + j] - q_lo[j]
        };
        assert!(gap < 0.1, "joint {j} stopped {gap} rad from its limit");
    }
}

#[test]
fn collision_dampers_keep_the_base_off_a_wall() {
    let m = panda();
    let tasks = vec![task("base", TaskKind::BasePosition, 10.0, &m)];
    let mut c = IkWbcController::new(m.clone(), tasks, IkWbcSettings::for_robot(&m)).unwrap();
    let mut p = params_for(&c, 21);
    p.weights.fill_row(TaskId(0), 10.0);
    p.refs[0][0] = TaskReference::Position2(Vector2::new(4.0, 0.0)); // behind the wall
    let wall = Obstacles::new(vec![Solid {
        kind: SolidKind::Cuboid {
            half_extents: nalgebra::Vector3::new(0.1, 2.0, 1.0),
        },
        world_from_solid: nalgebra::Isometry3::translation(2.0, 0.0, 1.0),
    }]);
    let mut kin = KinematicsData::new(&m);
    let mut rows = CollisionRows::new(m.nx(), 0);
    let mut min_clear = f64::INFINITY;
    simulate(&mut c, &p, &wall, m.default_state(), 1500, |x, r| {
        assert_eq!(r.mode, ControlMode::Tracking);
        m.forward_kinematics(&x.as_slice()[3..], &mut kin);
        let (d, pair) = rows.clearance(m.collision(), x.as_slice(), &kin, &wall);
        min_clear = min_clear.min(d - pair.map_or(0.0, |p| m.collision().margin_for(p)));
    });
    assert!(min_clear >= 0.0, "collision: clearance {min_clear} m");
    assert!(
        min_clear < 0.06,
        "the base never came near the wall ({min_clear} m)"
    );
}

/// A pair closer than the stop distance d_s but outside the margin may stay (the base held 1 cm from
/// a wall does not move), one inside the margin is pushed out (1 cm into the wall: out within 2 s).
#[test]
fn collision_dampers_hold_a_close_pair_and_push_out_only_inside_the_margin() {
    let m = panda();
    let tasks = vec![task("base", TaskKind::BasePosition, 10.0, &m)];
    let settings = IkWbcSettings::for_robot(&m);
    assert!(settings.collision_stop_m > 0.02);
    let mut kin = KinematicsData::new(&m);
    let mut rows = CollisionRows::new(m.nx(), 0);
    let x0 = m.default_state();
    m.forward_kinematics(&x0.as_slice()[3..], &mut kin);
    let far = Obstacles::default();
    let (self_clear, _) = rows.clearance(m.collision(), x0.as_slice(), &kin, &far);
    // the base's front sphere reaches 0.5 m ahead of the base origin; a wall whose face is
    // `gap` beyond it
    let wall_at = |gap: f64| {
        Obstacles::new(vec![Solid {
            kind: SolidKind::Cuboid {
                half_extents: nalgebra::Vector3::new(0.1, 2.0, 1.0),
            },
            world_from_solid: nalgebra::Isometry3::translation(0.5 + gap + 0.1, 0.0, 1.0),
        }])
    };
    let clearance = |x: &DVector<f64>, obs: &Obstacles, kin: &mut KinematicsData| {
        m.forward_kinematics(&x.as_slice()[3..], kin);
        CollisionRows::new(m.nx(), 0)
            .clearance(m.collision(), x.as_slice(), kin, obs)
            .0
    };
    for (gap, held) in [(0.01, true), (-0.01, false)] {
        let wall = wall_at(gap);
        let d0 = clearance(&x0, &wall, &mut kin);
        assert!(
            (d0 - gap.min(self_clear)).abs() < 1e-6,
            "gap {gap}: clearance {d0}"
        );
        let mut c = IkWbcController::new(m.clone(), tasks.clone(), settings.clone()).unwrap();
        let mut p = params_for(&c, 21);
        p.weights.fill_row(TaskId(0), 10.0);
        p.refs[0][0] = TaskReference::Position2(Vector2::new(0.0, 0.0)); // where it stands
        let x = simulate(&mut c, &p, &wall, x0.clone(), 200, |_, r| {
            assert_eq!(r.mode, ControlMode::Tracking);
        });
        let d = clearance(&x, &wall, &mut kin);
        if held {
            assert!(
                (d - d0).abs() < 1e-3,
                "held 1 cm off the wall: moved to {d} m"
            );
        } else {
            assert!(d >= -1e-3, "1 cm into the wall: still {d} m after 2 s");
        }
    }
}

#[test]
fn bad_weights_are_refused_naming_task_and_knot() {
    let m = panda();
    let tasks = vec![
        task("ee", TaskKind::EePosition, 10.0, &m),
        task("base", TaskKind::BasePosition, 1.0, &m),
    ];
    let mut c = IkWbcController::new(m.clone(), tasks, IkWbcSettings::for_robot(&m)).unwrap();
    let mut p = params_for(&c, 21);
    p.weights.set(TaskId(1), 3, f64::NAN);
    let r = c.tick(&m.default_state(), &p, &Obstacles::default());
    assert_eq!(r.mode, ControlMode::Holding);
    assert_eq!(
        r.fault.as_deref(),
        Some("weight of task 'base' at knot 3 is NaN: weights must be finite and >= 0")
    );
    assert!(c.command().0.iter().all(|v| *v == 0.0));
    p.weights.set(TaskId(1), 3, 1.0);
    p.weights.set(TaskId(0), 0, -2.0);
    let r = c.tick(&m.default_state(), &p, &Obstacles::default());
    assert_eq!(
        r.fault.as_deref(),
        Some("weight of task 'ee' at knot 0 is -2: weights must be finite and >= 0")
    );
    p.weights.set(TaskId(0), 0, 1.0);
    p.manipulability_weight[5] = f64::INFINITY;
    let r = c.tick(&m.default_state(), &p, &Obstacles::default());
    assert_eq!(
        r.fault.as_deref(),
        Some("manipulability weight at knot 5 is inf: weights must be finite and >= 0")
    );
    p.manipulability_weight[5] = 0.0;
    let r = c.tick(&m.default_state(), &p, &Obstacles::default());
    assert_eq!((r.mode, r.fault), (ControlMode::Tracking, None));
    // a bad Q is refused when the controller is built
    let mut bad = task("ee", TaskKind::EePosition, 10.0, &m);
    bad.q_diag[1] = -1.0;
    let e = IkWbcController::new(m.clone(), vec![bad], IkWbcSettings::for_robot(&m))
        .err()
        .unwrap();
    assert_eq!(
        e.to_string(),
        "task 'ee': Q entry 1 is -1: Q must be finite and >= 0 (positive semi-definite)"
    );
    let mut s = IkWbcSettings::for_robot(&m);
    s.joint_stop_rad = 0.6;
    let e = IkWbcController::new(m.clone(), vec![], s).err().unwrap();
    assert!(e.to_string().contains("joint_influence_rad"), "{e}");
}

#[test]
fn failed_qps_brake_then_latch_a_safe_stop() {
    let m = panda();
    let tasks = vec![task("base", TaskKind::BasePosition, 10.0, &m)];
    let mut c =
        IkWbcController::new(m.clone(), tasks.clone(), IkWbcSettings::for_robot(&m)).unwrap();
    let mut p = params_for(&c, 1);
    p.weights.set(TaskId(0), 0, 10.0);
    p.refs[0][0] = TaskReference::Position2(Vector2::new(3.0, 0.0));
    let x = m.default_state();
    assert_eq!(
        c.tick(&x, &p, &Obstacles::default()).mode,
        ControlMode::Tracking
    );
    let u_good = c.command().0.clone();
    assert!(u_good[0] > 1.0, "drives forward: {u_good}");
    // one interior-point iteration cannot solve the QP: every tick now fails
    let mut s = IkWbcSettings::for_robot(&m);
    s.qp_max_iter = 1;
    let mut f = IkWbcController::new(m.clone(), tasks, s).unwrap();
    f.u.copy_from(&u_good);
    let mut modes = Vec::new();
    for i in 0..200 {
        let r = f.tick(&x, &p, &Obstacles::default());
        // the QP is retried while braking (and reported), then the stop is latched: no more QPs
        assert_eq!(
            r.qp_status,
            (i <= 10).then_some(QpStatus::MaxIterations),
            "tick {i}"
        );
        modes.push(r.mode);
    }
    assert!(
        modes[..10].iter().all(|m| *m == ControlMode::Holding),
        "{modes:?}"
    );
    assert_eq!(*modes.last().unwrap(), ControlMode::Stopped);
    assert!(f.command().0.iter().all(|v| *v == 0.0));
    f.reset(&x);
    assert_eq!(f.mode(), ControlMode::Tracking);
}
