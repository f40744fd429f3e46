//! Per-tick QP iterations of the reference closed loop (RTI, Riccati at `rti()` settings, a failed
//! solve bridged by the previous plan as the controller does): the ticks that take more than 5
//! iterations or fail, what the warm start did there, the histogram of iterations and the final errors.
//!
//! Run: `cargo run --release -p wbmpc-core --example tick_iterations`
use std::path::Path;
use std::sync::{Arc, Mutex};
use wbmpc_core::model::{Rk4Workspace, RobotModel};
use wbmpc_core::ocp::Ocp;
use wbmpc_core::qp::{
    OcpQp, OcpQpSolution, QpBackend, QpStatus, RiccatiBackend, RiccatiInfo, RiccatiSettings,
};
use wbmpc_core::reference_scenario::ReferenceScenario;
use wbmpc_core::solver::RtiSolver;

/// The Riccati backend, keeping the info of every solve.
struct Traced(RiccatiBackend, Arc<Mutex<Vec<(QpStatus, RiccatiInfo)>>>);
impl QpBackend for Traced {
    fn name(&self) -> &'static str {
        "traced"
    }
    fn solve(&mut self, qp: &OcpQp, sol: &mut OcpQpSolution) -> QpStatus {
        let s = self.0.solve(qp, sol);
        self.1.lock().unwrap().push((s, *self.0.info()));
        s
    }
}

fn main() {
    let robots = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
    let model = Arc::new(RobotModel::resolve("panda-diffdrive", &robots).expect("robot"));
    let sc = ReferenceScenario::new(model.clone(), 20);
    let ocp = Ocp::new(model.clone(), sc.tasks.clone(), sc.settings.clone()).expect("ocp");
    let mut params = ocp.new_params();
    let log = Arc::new(Mutex::new(Vec::new()));
    let rs = RiccatiSettings::rti();
    let backend = Traced(RiccatiBackend::new(rs).expect("settings"), log.clone());
    let mut rti = RtiSolver::new(ocp, Box::new(backend));
    let mut ws = Rk4Workspace::new(&model);
    let mut x = sc.x0.clone();
    rti.reset(&x);
    let (mut err_a, mut err_b) = (f64::NAN, f64::NAN);
    let mut total = 0;
    let mut hist = std::collections::BTreeMap::new();
    for tick in 0..sc.ticks {
        if tick > 0 {
            rti.shift(1.0);
        }
        sc.params_at(tick, &mut params);
        log.lock().unwrap().clear();
        let status = if tick == 0 {
            rti.converge(&x, &params, &sc.obstacles, 50, 1e-4)
                .expect("params")
                .1
        } else {
            rti.prepare(&params, &sc.obstacles).expect("params");
            let s = rti.feedback(&x).expect("state");
            rti.adapt_damping(&params);
            s
        };
        if tick > 0 {
            let (s, info) = log.lock().unwrap()[0];
            total += info.iterations;
            *hist.entry(info.iterations).or_insert(0) += 1;
            if info.iterations > 5 || !s.is_usable() {
                println!(
                    "tick {tick:3}: {s:?} its {:2} (warm {:2}) warm_used {} cold_retry {} mu {:.1e} stat {:.1e}",
                    info.iterations, info.warm_iterations, info.warm_started, info.cold_retry, info.mu, info.res_stat
                );
            }
        }
        let _ = status;
        let u = rti.trajectory().u[0].clone();
        x = model.integrate(x.as_slice(), u.as_slice(), sc.tick_s, 10, &mut ws);
        let err = (model.world_from_ee(x.as_slice()).translation.vector
            - sc.target(tick).translation.vector)
            .norm();
        if tick + 1 == sc.ticks / 2 {
            err_a = err;
        }
        if tick + 1 == sc.ticks {
            err_b = err;
        }
    }
    println!("iterations total {total}, histogram {hist:?}");
    println!("final EE error A {err_a:.3e} m, B {err_b:.3e} m");
}
