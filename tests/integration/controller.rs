//! The MPC in closed loop on the kinematic simulator: convergence from the paper's start points, the
//! hold-then-stop path on forced QP failures, and the errors for bad weights, Q and states.
use crate::common::{panda, wbmpc};
use nalgebra::DVector;
use wbmpc_core::collision::Obstacles;
use wbmpc_core::ocp::{Ocp, OcpSettings, OrientationError, TaskId, TaskKind, TaskSpec};
use wbmpc_core::qp::{
    ClarabelBackend, ClarabelSettings, OcpQp, OcpQpSolution, QpBackend, QpStatus,
};
use wbmpc_core::solver::{ControlMode, ControllerSettings, MpcController, RtiSolver};

fn ee_task() -> Vec<TaskSpec> {
    vec![TaskSpec {
        name: "ee_pose".into(),
        kind: TaskKind::EePose {
            orientation: OrientationError::Trace,
        },
        q_diag: vec![10.0; 4],
    }]
}

/// The paper's Fig. 4 start points, EE target at the origin (height 0.6 m), kinematic sim at 100 Hz.
#[test]
fn converges_to_the_origin_from_the_papers_start_points() {
    for start in ["-2,0,0", "1,-2,0", "4,0,0"] {
        let dir = std::env::temp_dir().join(format!(
            "wbmpc-conv-{}-{}",
            std::process::id(),
            start.replace(',', "_")
        ));
        let out = wbmpc()
            .args([
                "run",
                "reach",
                "--sim",
                "kinematic",
                "--target",
                "0,0,0.6",
                "--reach-s",
                "20",
                &format!("--start={start}"),
                "--out",
            ])
            .arg(&dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "start {start}: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap())
                .unwrap();
        let err = m["ee_position_error_m"]["final"].as_f64().unwrap();
        assert!(err < 0.01, "start {start}: final EE error {err} m");
        assert_eq!(
            m["joint_limit_violation_max"].as_f64().unwrap(),
            0.0,
            "start {start}"
        );
        assert_eq!(m["solver_failures"].as_u64().unwrap(), 0);
        for key in [
            "behaviour",
            "controller",
            "sim",
            "world",
            "success",
            "duration_s",
            "ticks",
            "stages",
            "solve_ms",
            "solver_failures",
            "ee_position_error_m",
            "manipulability",
            "base_speed_max_mps",
            "collision_clearance_min_m",
            "joint_limit_violation_max",
            "realtime_factor",
        ] {
            assert!(m.get(key).is_some(), "metrics.json lacks {key}");
        }
    }
}

/// A backend that solves with Clarabel until tick `fail_from`, then reports a numerical error.
struct FailingAfter {
    inner: ClarabelBackend,
    calls: usize,
    fail_from: usize,
}
impl QpBackend for FailingAfter {
    fn name(&self) -> &'static str {
        "failing"
    }
    fn solve(&mut self, qp: &OcpQp, sol: &mut OcpQpSolution) -> QpStatus {
        self.calls += 1;
        if self.calls > self.fail_from {
            return QpStatus::NumericalError;
        }
        self.inner.solve(qp, sol)
    }
}

#[test]
fn forced_qp_failure_holds_the_plan_then_stops_safely() {
    let model = panda();
    let ocp = Ocp::new(model.clone(), ee_task(), OcpSettings::for_robot(&model)).unwrap();
    let mut params = ocp.new_params();
    let mut x = model.default_state();
    let target = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(1.5, 0.5, 0.8),
        model.world_from_ee(x.as_slice()).rotation,
    );
    params.refs[0].fill(wbmpc_core::ocp::TaskReference::Pose(target));
    params.weights.fill_row(TaskId(0), 1.0);
    // 50 SQP iterations at tick 0, then 20 good ticks, then every QP fails
    let backend = FailingAfter {
        inner: ClarabelBackend::new(ClarabelSettings::default()).unwrap(),
        calls: 0,
        fail_from: 70,
    };
    let mut cs = ControllerSettings::for_controls(2, model.nu());
    cs.tick_s = 0.01;
    let decel = cs.stop_decel.clone();
    let mut ctl = MpcController::new(RtiSolver::new(ocp, Box::new(backend)), cs);
    let mut ws = wbmpc_core::model::Rk4Workspace::new(&model);
    let mut modes = Vec::new();
    let mut prev_u: DVector<f64> = DVector::zeros(model.nu());
    for tick in 0..200 {
        let r = ctl.tick(&x, &params, &Obstacles::default());
        modes.push(r.mode);
        let (u, _) = ctl.command();
        if r.mode == ControlMode::Stopping || r.mode == ControlMode::Stopped {
            for i in 0..u.len() {
                assert!(
                    (u[i] - prev_u[i]).abs() <= decel[i] * 0.01 + 1e-12,
                    "tick {tick}: control {i} changed faster than the stop deceleration"
                );
                assert!(
                    u[i].abs() <= prev_u[i].abs() + 1e-12,
                    "tick {tick}: control {i} grew while stopping"
                );
            }
        }
        prev_u.copy_from(u);
        x = model.integrate(x.as_slice(), u.as_slice(), 0.01, 1, &mut ws);
    }
    let first_hold = modes
        .iter()
        .position(|m| *m == ControlMode::Holding)
        .expect("holds after the failure");
    assert_eq!(
        first_hold, 21,
        "tick 0 (50 iterations) + 20 good ticks, then the first failure"
    );
    assert!(
        modes[first_hold..first_hold + 10]
            .iter()
            .all(|m| *m == ControlMode::Holding),
        "10 ticks of holding: {:?}",
        &modes[first_hold..first_hold + 12]
    );
    assert_eq!(modes[first_hold + 10], ControlMode::Stopping);
    assert_eq!(*modes.last().unwrap(), ControlMode::Stopped);
    assert!(prev_u.iter().all(|v| *v == 0.0), "at rest after the stop");
}

#[test]
fn bad_weights_q_and_states_are_refused_with_names() {
    let model = panda();
    let mut bad_q = ee_task();
    bad_q[0].q_diag[2] = -1.0;
    let e = Ocp::new(model.clone(), bad_q, OcpSettings::for_robot(&model))
        .err()
        .unwrap()
        .to_string();
    assert_eq!(
        e,
        "task 'ee_pose': Q entry 2 is -1: Q must be finite and >= 0 (positive semi-definite)"
    );
    let mut short_q = ee_task();
    short_q[0].q_diag.pop();
    assert_eq!(
        Ocp::new(model.clone(), short_q, OcpSettings::for_robot(&model))
            .err()
            .unwrap()
            .to_string(),
        "task 'ee_pose': Q has 3 entries but its residual has 4"
    );

    let ocp = Ocp::new(model.clone(), ee_task(), OcpSettings::for_robot(&model)).unwrap();
    let mut params = ocp.new_params();
    params.weights.set(TaskId(0), 7, f64::NAN);
    assert_eq!(
        ocp.validate_params(&params).unwrap_err().to_string(),
        "weight of task 'ee_pose' at knot 7 is NaN: weights must be finite and >= 0"
    );
    params.weights.set(TaskId(0), 7, f64::INFINITY);
    assert!(ocp
        .validate_params(&params)
        .unwrap_err()
        .to_string()
        .contains("at knot 7 is inf"));
    params.weights.set(TaskId(0), 7, 1.0);
    params.manipulability_weight[3] = -0.1;
    assert_eq!(
        ocp.validate_params(&params).unwrap_err().to_string(),
        "manipulability weight at knot 3 is -0.1: weights must be finite and >= 0"
    );
    params.manipulability_weight[3] = 0.0;
    params.refs[0][5] = wbmpc_core::ocp::TaskReference::Heading(0.0);
    assert_eq!(
        ocp.validate_params(&params).unwrap_err().to_string(),
        "task 'ee_pose' at knot 5: the reference is missing, of the wrong kind, or not finite"
    );

    let mut x = model.default_state();
    x[4] = f64::NAN;
    assert_eq!(
        ocp.validate_state(&x).unwrap_err().to_string(),
        "measured state entry 4 (panda_joint2) is NaN: not finite"
    );
    x[4] = 0.0;
    x[6] = 1.0;
    assert_eq!(
        ocp.validate_state(&x).unwrap_err().to_string(),
        "measured state entry 6 (panda_joint4) is 1: outside the joint limits [-3.1416, 0]"
    );

    // a bad measured state never reaches the QP: the controller holds, then stops
    let mut ctl = MpcController::new(
        RtiSolver::new(
            ocp,
            Box::new(ClarabelBackend::new(ClarabelSettings::default()).unwrap()),
        ),
        ControllerSettings::for_controls(2, model.nu()),
    );
    let r = ctl.tick(&x, &ctl_params(&model), &Obstacles::default());
    assert_ne!(r.mode, ControlMode::Tracking);
    assert!(r.fault.unwrap().contains("panda_joint4"));
}

fn ctl_params(model: &wbmpc_core::model::RobotModel) -> wbmpc_core::ocp::HorizonParams {
    let ocp = Ocp::new(
        std::sync::Arc::new(model.clone()),
        ee_task(),
        OcpSettings::for_robot(model),
    )
    .unwrap();
    ocp.new_params()
}

/// Offset-free tracking: a plant whose joint 2 moves 0.15 rad/s slower than commanded (a force holding
/// it back) under an EE hold. The estimate finds the offset and the EE stays put; without it the MPC
/// settles where its restoring command balances the drift. Parameters that do not ask for it
/// (`reject_disturbances` false) leave the estimate at zero.
#[test]
fn a_joint_velocity_deficit_is_estimated_and_compensated() {
    let model = panda();
    let run = |tau: f64| {
        let ocp = Ocp::new(model.clone(), ee_task(), OcpSettings::for_robot(&model)).unwrap();
        let mut params = ocp.new_params();
        let mut x = model.default_state();
        let hold = model.world_from_ee(x.as_slice());
        params.refs[0].fill(wbmpc_core::ocp::TaskReference::Pose(hold));
        params.weights.fill_row(TaskId(0), 1.0);
        params.reject_disturbances = true;
        let mut cs = ControllerSettings::for_controls(2, model.nu());
        cs.disturbance_time_constant_s = tau;
        let backend = ClarabelBackend::new(ClarabelSettings::default()).unwrap();
        let mut ctl = MpcController::new(RtiSolver::new(ocp, Box::new(backend)), cs);
        let mut ws = wbmpc_core::model::Rk4Workspace::new(&model);
        for _ in 0..300 {
            assert_eq!(
                ctl.tick(&x, &params, &Obstacles::default()).mode,
                ControlMode::Tracking
            );
            let mut u = ctl.command().0.clone();
            u[3] -= 0.15; // joint 2 (after the two wheels)
            x = model.integrate(x.as_slice(), u.as_slice(), 0.01, 1, &mut ws);
        }
        let p = model.world_from_ee(x.as_slice()).translation.vector;
        let offset = ctl.velocity_offset()[1];
        // a NaN measurement is refused by the solve and leaves the estimate finite
        let mut bad = x.clone();
        bad[4] = f64::NAN;
        assert_ne!(
            ctl.tick(&bad, &params, &Obstacles::default()).mode,
            ControlMode::Tracking
        );
        assert!(ctl.velocity_offset().iter().all(|v| v.is_finite()));
        // the failed tick held the plan; the estimate survives it
        ctl.tick(&x, &params, &Obstacles::default());
        assert!(
            (ctl.velocity_offset()[1] - offset).abs() < 0.02,
            "after a held tick: {} rad/s",
            ctl.velocity_offset()[1]
        );
        // a state of the wrong length is refused, not a panic
        let short = DVector::zeros(3);
        assert_ne!(
            ctl.tick(&short, &params, &Obstacles::default()).mode,
            ControlMode::Tracking
        );
        params.reject_disturbances = false;
        ctl.tick(&x, &params, &Obstacles::default());
        assert!(ctl.velocity_offset().iter().all(|v| *v == 0.0));
        ((p - hold.translation.vector).norm(), offset)
    };
    let (with, offset) = run(0.1);
    let (without, _) = run(0.0);
    assert!(
        (offset + 0.15).abs() < 0.01,
        "estimated offset {offset} rad/s"
    );
    assert!(
        with < 0.2 * without && with < 1e-3,
        "EE error with the estimate {with} m, without {without} m"
    );
}
