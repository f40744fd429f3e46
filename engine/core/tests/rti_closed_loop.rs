//! Closed-loop tests of the RTI controller on the reference scenario with the exact model as plant.
mod common;
use common::panda;
use wbmpc_core::model::Rk4Workspace;
use wbmpc_core::ocp::Ocp;
use wbmpc_core::qp::{
    ClarabelBackend, ClarabelSettings, OcpQp, OcpQpSolution, QpBackend, QpStatus,
};
use wbmpc_core::reference_scenario::{PhaseErrors, ReferenceScenario};
use wbmpc_core::solver::RtiSolver;

/// Wraps a backend and checks every solution it returns against the QP's constraints.
struct Checked(ClarabelBackend, std::sync::Arc<std::sync::Mutex<f64>>);
impl QpBackend for Checked {
    fn name(&self) -> &'static str {
        "checked"
    }
    fn solve(&mut self, qp: &OcpQp, sol: &mut OcpQpSolution) -> QpStatus {
        let s = self.0.solve(qp, sol);
        let worst = qp.violation(sol);
        let mut w = self.1.lock().unwrap();
        *w = w.max(worst);
        s
    }
}

#[test]
fn qp_solutions_satisfy_their_constraints_in_closed_loop() {
    let model = panda();
    let sc = ReferenceScenario::new(model.clone(), 20);
    let ocp = Ocp::new(model.clone(), sc.tasks.clone(), sc.settings.clone()).unwrap();
    let mut params = ocp.new_params();
    let worst = std::sync::Arc::new(std::sync::Mutex::new(0.0f64));
    let mut rti = RtiSolver::new(
        ocp,
        Box::new(Checked(
            ClarabelBackend::new(ClarabelSettings::default()).unwrap(),
            worst.clone(),
        )),
    );
    let mut ws = Rk4Workspace::new(&model);
    let mut x = sc.x0.clone();
    rti.reset(&x);
    for tick in 0..60 {
        if tick > 0 {
            rti.shift(1.0);
        }
        sc.params_at(tick, &mut params);
        rti.prepare(&params, &sc.obstacles).unwrap();
        let status = rti.feedback(&x).unwrap();
        assert!(status.is_usable(), "tick {tick}: {status:?}");
        let u = rti.trajectory().u[0].clone();
        x = model.integrate(x.as_slice(), u.as_slice(), 0.1, 10, &mut ws);
    }
    let worst = *worst.lock().unwrap();
    assert!(worst < 1e-6, "worst QP constraint violation {worst}");
    println!("q = {:?}", &x.as_slice()[3..]);
}

/// The structural zeros the OCP declares hold for its real QPs, and a QP that breaks them is refused
/// (NumericalError), never solved with the entry silently left out.
#[test]
fn structural_zeros_hold_and_violations_are_refused() {
    let model = panda();
    let sc = ReferenceScenario::new(model.clone(), 20);
    let ocp = Ocp::new(model.clone(), sc.tasks.clone(), sc.settings.clone()).unwrap();
    let mut params = ocp.new_params();
    sc.params_at(0, &mut params);
    let mut rti = RtiSolver::new(
        ocp,
        Box::new(ClarabelBackend::new(ClarabelSettings::default()).unwrap()),
    );
    let mut x = sc.x0.clone();
    x[2] = 0.7; // a heading with sin, cos != 0
    rti.reset(&x);
    rti.prepare(&params, &sc.obstacles).unwrap();
    assert!(rti.feedback(&x).unwrap().is_usable());
    let qp = rti.qp().clone();
    assert_eq!(qp.structural_violation(), None);
    let mut bad = qp.clone();
    bad.a[3][(5, 6)] = 1e-3;
    let mut backend = ClarabelBackend::new(ClarabelSettings::default()).unwrap();
    let mut sol = OcpQpSolution::zeros(&bad.dims);
    assert_eq!(backend.solve(&bad, &mut sol), QpStatus::NumericalError);
    assert!(backend
        .last_data_error()
        .unwrap()
        .to_string()
        .contains("declared structurally zero"));
}

/// Per-tick QP iterations, held ticks after the jump and the final errors of phase A and B [m] of the
/// reference closed loop through `MpcController` (failed solves bridged by the held plan).
fn reference_loop(settings: wbmpc_core::qp::RiccatiSettings) -> (Vec<usize>, usize, f64, f64) {
    use wbmpc_core::qp::RiccatiBackend;
    use wbmpc_core::solver::{ControlMode, ControllerSettings, MpcController};
    let model = panda();
    let sc = ReferenceScenario::new(model.clone(), 20);
    let ocp = Ocp::new(model.clone(), sc.tasks.clone(), sc.settings.clone()).unwrap();
    let mut params = ocp.new_params();
    let rti = RtiSolver::new(ocp, Box::new(RiccatiBackend::new(settings).unwrap()));
    let mut cs = ControllerSettings::for_controls(model.base().n_controls(), model.nu());
    cs.tick_s = sc.tick_s;
    cs.disturbance_time_constant_s = 0.0;
    let mut mpc = MpcController::new(rti, cs);
    let mut ws = Rk4Workspace::new(&model);
    let mut x = sc.x0.clone();
    let (mut its, mut held, mut errors) = (Vec::new(), 0, PhaseErrors::default());
    for tick in 0..sc.ticks {
        sc.params_at(tick, &mut params);
        let report = mpc.tick(&x, &params, &sc.obstacles);
        assert!(
            matches!(report.mode, ControlMode::Tracking | ControlMode::Holding),
            "tick {tick}: {report:?}"
        );
        if tick > 0 {
            its.push(report.timings.qp_iterations);
        }
        held += (report.mode == ControlMode::Holding) as usize;
        let u = mpc.command().0.clone();
        x = model.integrate(x.as_slice(), u.as_slice(), sc.tick_s, 10, &mut ws);
        sc.record_phase_end(tick, x.as_slice(), &mut errors);
    }
    (its, held, errors.a, errors.b)
}

/// The target jump of phase B: with the opt-in budget (`--qp-max-iterations 8`) every tick stays
/// within 8 iterations (a tick
/// after a held one within the recovery budget), the ticks
/// after the jump resume their warm starts instead of restarting cold for 10 solves, and phase A
/// ends where the unbudgeted solver ends (issue 16: a bounded worst-case tick).
#[test]
fn a_reference_jump_stays_within_the_qp_budget() {
    use wbmpc_core::qp::RiccatiSettings;
    let budgeted = RiccatiSettings {
        max_iter: 8,
        ..RiccatiSettings::rti()
    };
    let unbudgeted = RiccatiSettings {
        max_iter: 50,
        warm_start_cooldown: 10,
        ..RiccatiSettings::rti()
    };
    let (its, held, a, b) = reference_loop(budgeted.clone());
    let (its_free, held_free, a_free, b_free) = reference_loop(unbudgeted);
    let after_jump = |v: &[usize]| v[99..120].iter().sum::<usize>();
    eprintln!(
        "budgeted: max {}, ticks 100-120 {} iterations, {held} held, errors {a:.3e} / {b:.3e}; \
         unbudgeted: max {}, {} iterations, {held_free} held, errors {a_free:.3e} / {b_free:.3e}",
        its.iter().max().unwrap(),
        after_jump(&its),
        its_free.iter().max().unwrap(),
        after_jump(&its_free),
    );
    // within the budget, but for a tick right after a held one (the recovery budget)
    assert!(
        its.iter().all(|&i| i <= budgeted.recovery_max_iter),
        "{its:?}"
    );
    let over = its.iter().filter(|&&i| i > budgeted.max_iter).count();
    assert!(
        over <= held,
        "{over} ticks over the budget, {held} held: {its:?}"
    );
    assert!(*its_free.iter().max().unwrap() > budgeted.max_iter);
    // resumed warm starts: the budget costs no more iterations after the jump than the free solver
    // (fewer at LM damping 1e-2: 178 against 236; equal at 2e-2: 168 and 168)
    assert!(after_jump(&its) <= after_jump(&its_free));
    // 4 measured with the fix of the cycling corrector (interior_point.rs), 0 with one centrality
    // corrector
    assert!(held <= 5, "{held} ticks held the plan");
    // both phases end within 0.5 mm of the unbudgeted loop (issue 16's target). Phase B decides:
    // without the centrality corrector the out-of-budget iterates after the jump tipped it into the
    // 1.5 cm limit cycle against the joint limits (B 1.50e-2 m, 0 of 20 perturbed starts on the
    // unbudgeted path; with it 20 of 20, docs/qp_budget.md)
    assert!((a - a_free).abs() < 5e-4, "phase A {a:e} / {a_free:e}");
    assert!((b - b_free).abs() < 5e-4, "phase B {b:e} / {b_free:e}");
    assert!(a < 1e-3 && b < 1e-3, "final errors {a:e} / {b:e}");
}
