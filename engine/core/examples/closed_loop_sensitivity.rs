//! How sensitive the reference scenario's closed loop is to the QP solver's last digits.
//!
//! Runs the reference closed loop (RTI on the exact model, RK4 plant with 10 substeps, 200 ticks) with
//! backends and settings whose QP solutions agree to ~1e-6, and prints the final EE position errors of
//! phase A and B and the final base heading, for two Levenberg-Marquardt dampings of the Gauss-Newton
//! Hessian. At 1e-2 (the default until session 8) phase A ends in the same place for all of them; phase B
//! (a 1.3 m jump of the target across an obstacle) ends in different places, some of them a ~2 cm limit
//! cycle of the SQP against the joint limits: which one is decided by solver differences of 1e-8, not by
//! which solver is better. At the default 2e-2 every backend ends phase B in the same place
//! (docs/tuning.md).
//!
//! Run: `cargo run --release -p wbmpc-core --example closed_loop_sensitivity`
use std::path::Path;
use std::sync::Arc;
use wbmpc_core::model::{Rk4Workspace, RobotModel};
use wbmpc_core::ocp::Ocp;
use wbmpc_core::qp::{
    ClarabelBackend, ClarabelSettings, QpBackend, RiccatiBackend, RiccatiSettings,
};
use wbmpc_core::reference_scenario::{PhaseErrors, ReferenceScenario};
use wbmpc_core::solver::RtiSolver;

/// Final EE errors of phase A and B [m] and the final heading [rad].
fn closed_loop(
    model: &Arc<RobotModel>,
    lm_damping: f64,
    backend: Box<dyn QpBackend>,
) -> (f64, f64, f64) {
    let mut sc = ReferenceScenario::new(model.clone(), 20);
    sc.settings.lm_damping = lm_damping;
    sc.settings.lm_damping_max = lm_damping; // fixed, as in the reference scenario
    let ocp = Ocp::new(model.clone(), sc.tasks.clone(), sc.settings.clone()).expect("ocp");
    let mut params = ocp.new_params();
    let mut rti = RtiSolver::new(ocp, backend);
    let mut ws = Rk4Workspace::new(model);
    let mut x = sc.x0.clone();
    rti.reset(&x);
    let mut errors = PhaseErrors::default();
    for tick in 0..sc.ticks {
        if tick > 0 {
            rti.shift(1.0);
        }
        sc.params_at(tick, &mut params);
        let status = if tick == 0 {
            rti.converge(&x, &params, &sc.obstacles, 50, 1e-4)
                .expect("params")
                .1
        } else {
            rti.prepare(&params, &sc.obstacles).expect("params");
            rti.feedback(&x).expect("state")
        };
        if !status.is_usable() {
            eprintln!("  tick {tick}: {status}, keeping the previous plan");
        }
        let u = rti.trajectory().u[0].clone();
        x = model.integrate(x.as_slice(), u.as_slice(), sc.tick_s, 10, &mut ws);
        sc.record_phase_end(tick, x.as_slice(), &mut errors);
    }
    (errors.a, errors.b, x[2])
}

fn main() {
    let robots = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
    let model = Arc::new(RobotModel::resolve("panda-diffdrive", &robots).expect("robot"));
    let clarabel = |s: ClarabelSettings| -> Box<dyn QpBackend> {
        Box::new(ClarabelBackend::new(s).expect("settings"))
    };
    let riccati = |s: RiccatiSettings| -> Box<dyn QpBackend> {
        Box::new(RiccatiBackend::new(s).expect("settings"))
    };
    let runs = || -> Vec<(&str, Box<dyn QpBackend>)> {
        vec![
            (
                "clarabel (default, tol 1e-8)",
                clarabel(ClarabelSettings::default()),
            ),
            (
                "clarabel tol 1e-10",
                clarabel(ClarabelSettings {
                    tol_gap: 1e-10,
                    tol_feas: 1e-10,
                    ..Default::default()
                }),
            ),
            (
                "clarabel with iterative refinement",
                clarabel(ClarabelSettings {
                    iterative_refinement: true,
                    ..Default::default()
                }),
            ),
            (
                "riccati rti (--qp riccati)",
                riccati(RiccatiSettings::rti()),
            ),
            (
                "riccati full (--qp riccati-full)",
                riccati(RiccatiSettings::default()),
            ),
            (
                "riccati full, cold starts",
                riccati(RiccatiSettings {
                    warm_start: false,
                    ..Default::default()
                }),
            ),
        ]
    };
    let default = ReferenceScenario::new(model.clone(), 20)
        .settings
        .lm_damping;
    for lm in [1e-2, default] {
        println!("reference closed loop, LM damping {lm:e}: final EE position error [m] and heading [rad]");
        for (name, backend) in runs() {
            let (a, b, theta) = closed_loop(&model, lm, backend);
            println!("  {name:<36} A {a:.3e}  B {b:.3e}  theta {theta:+.2}");
        }
    }
}
