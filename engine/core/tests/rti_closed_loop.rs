//! Closed-loop tests of the RTI controller on the reference scenario with the exact model as plant.
mod common;
use common::panda;
use wbmpc_core::model::Rk4Workspace;
use wbmpc_core::ocp::Ocp;
use wbmpc_core::qp::{
    ClarabelBackend, ClarabelSettings, OcpQp, OcpQpSolution, QpBackend, QpStatus,
};
use wbmpc_core::reference_scenario::ReferenceScenario;
use wbmpc_core::solver::RtiSolver;

/// Wraps a backend and checks every solution it returns against the QP's constraints.
struct Checked(ClarabelBackend, std::sync::Arc<std::sync::Mutex<f64>>);
impl QpBackend for Checked {
    fn name(&self) -> &'static str {
        "checked"
    }
    fn solve(&mut self, qp: &OcpQp, sol: &mut OcpQpSolution) -> QpStatus {
        let s = self.0.solve(qp, sol);
        let d = &qp.dims;
        let mut worst: f64 = (&sol.x[0] - &qp.x0).amax();
        for k in 0..d.n {
            let pred = &qp.a[k] * &sol.x[k] + &qp.b[k] * &sol.u[k] + &qp.c[k];
            worst = worst.max((pred - &sol.x[k + 1]).amax());
            for i in 0..d.nu {
                worst = worst
                    .max(qp.u_lb[k][i] - sol.u[k][i])
                    .max(sol.u[k][i] - qp.u_ub[k][i]);
            }
        }
        for k in 1..=d.n {
            for i in 0..d.nx {
                worst = worst
                    .max(qp.x_lb[k][i] - sol.x[k][i])
                    .max(sol.x[k][i] - qp.x_ub[k][i]);
            }
            let g = &qp.c_mat[k] * &sol.x[k];
            for i in 0..d.ng[k] {
                worst = worst.max(qp.g_lb[k][i] - g[i]).max(g[i] - qp.g_ub[k][i]);
            }
        }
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
