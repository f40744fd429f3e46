//! Per-tick QP iterations of the reference closed loop (RTI, Riccati at `rti()` settings, a failed
//! solve bridged by the previous plan as the controller does): the ticks that take more than 5
//! iterations or fail, what the warm start did there, the tick times, the histogram of iterations and
//! the final errors.
//!
//! Run: `cargo run --release -p wbmpc-core --example tick_iterations`. Environment: `BUDGET=N` (QP
//! iterations per solve, default 50), `CORRECTORS=N` (centrality correctors per iteration, default 1),
//! `PERTURB=SEED,SIZE` (each start state entry moved by up to SIZE, uniformly at random from SEED: the
//! perturbed starts of docs/qp_budget.md).
use std::path::Path;
use std::sync::{Arc, Mutex};
use wbmpc_core::model::{Rk4Workspace, RobotModel};
use wbmpc_core::ocp::Ocp;
use wbmpc_core::qp::{
    OcpQp, OcpQpSolution, QpBackend, QpStatus, RiccatiBackend, RiccatiInfo, RiccatiSettings,
};
use wbmpc_core::reference_scenario::{PhaseErrors, ReferenceScenario};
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
    let mut rs = RiccatiSettings::rti();
    let env = |name: &str| std::env::var(name).ok();
    if let Some(v) = env("BUDGET") {
        rs.max_iter = v.parse().expect("BUDGET: a number of iterations");
    }
    if let Some(v) = env("CORRECTORS") {
        rs.centrality_correctors = v.parse().expect("CORRECTORS: a number");
    }
    let backend = Traced(RiccatiBackend::new(rs).expect("settings"), log.clone());
    let mut rti = RtiSolver::new(ocp, Box::new(backend));
    let mut ws = Rk4Workspace::new(&model);
    let mut x = sc.x0.clone();
    if let Some(v) = env("PERTURB") {
        let (seed, size) = v.split_once(',').expect("PERTURB=SEED,SIZE");
        let mut state: u64 = seed.parse().expect("PERTURB: an integer seed");
        let size: f64 = size.parse().expect("PERTURB: a size");
        for xi in x.iter_mut() {
            // a linear congruential generator (Knuth's MMIX constants): enough for a perturbation
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            *xi += size * ((state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0);
        }
    }
    rti.reset(&x);
    let mut errors = PhaseErrors::default();
    let mut total = 0;
    let mut times_ms: Vec<f64> = Vec::new();
    let mut hist = std::collections::BTreeMap::new();
    for tick in 0..sc.ticks {
        if tick > 0 {
            rti.shift(1.0);
        }
        sc.params_at(tick, &mut params);
        log.lock().unwrap().clear();
        let t_start = std::time::Instant::now();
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
        if tick > 0 {
            times_ms.push(t_start.elapsed().as_secs_f64() * 1e3);
        }
        let u = rti.trajectory().u[0].clone();
        x = model.integrate(x.as_slice(), u.as_slice(), sc.tick_s, 10, &mut ws);
        sc.record_phase_end(tick, x.as_slice(), &mut errors);
    }
    times_ms.sort_by(f64::total_cmp);
    let q = |p: f64| times_ms[(p * (times_ms.len() - 1) as f64).round() as usize];
    println!(
        "tick (prepare + feedback) median {:.3} ms, p99 {:.3} ms, max {:.3} ms, p99 / median {:.2}",
        q(0.5),
        q(0.99),
        q(1.0),
        q(0.99) / q(0.5)
    );
    println!("iterations total {total}, histogram {hist:?}");
    println!("final EE error A {:.3e} m, B {:.3e} m", errors.a, errors.b);
}
