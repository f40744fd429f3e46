//! Figures for the report (run with `--ignored --nocapture`): compile time of the shipped
//! behaviours and the cost of one `sample` (N = 20) and one `update`.
use crate::common::*;
use std::sync::Arc;
use std::time::Instant;
use wbmpc_behaviour::*;

#[test]
#[ignore]
fn timing_report() {
    let engine = engine();
    for f in ["reach", "hold_under_push", "transition"] {
        let p = root().join("behaviours").join(format!("{f}.rhai"));
        let _ = engine.compile_file(&p).unwrap();
        let n = 20;
        let t0 = Instant::now();
        for _ in 0..n {
            let _ = engine.compile_file(&p).unwrap();
        }
        println!(
            "compile {f}.rhai: {:.2} ms",
            t0.elapsed().as_secs_f64() * 1e3 / n as f64
        );
    }
    let plan = Arc::new(
        engine
            .compile_file(&root().join("behaviours/transition.rhai"))
            .unwrap(),
    );
    let robot = robot();
    let mut runner = PlanRunner::new(plan);
    let mut params = runner.new_params(21);
    let mut obs = observation(0.0, &robot);
    runner.update(&obs.view());
    let ticks = 20_000;
    let mut sample_ns = Vec::with_capacity(ticks);
    let mut update_ns = Vec::with_capacity(ticks);
    for i in 0..ticks {
        obs.t = (i % 1500) as f64 * 0.01;
        if i % 1500 == 0 {
            runner = PlanRunner::new(runner.plan().clone());
            runner.update(&obs.view());
        }
        let a = Instant::now();
        let _ = runner.update(&obs.view());
        let b = Instant::now();
        runner.sample(obs.t, 0.1, &obs.view(), &mut params).unwrap();
        let c = Instant::now();
        update_ns.push((b - a).as_nanos() as f64);
        sample_ns.push((c - b).as_nanos() as f64);
    }
    for (name, v) in [
        ("sample (21 knots, 2 tasks)", &mut sample_ns),
        ("update", &mut update_ns),
    ] {
        v.sort_by(|a, b| a.total_cmp(b));
        println!(
            "{name}: median {:.2} us, p95 {:.2} us, max {:.2} us",
            v[v.len() / 2] / 1e3,
            v[v.len() * 95 / 100] / 1e3,
            v[v.len() - 1] / 1e3
        );
    }
}
