//! Load-robust QP timings: per-solve time as the minimum and median over batches of solves, which
//! filters out time the process spent descheduled on a busy machine (criterion reports wall-clock
//! means). Run: `cargo bench -p wbmpc-core --bench qp_min`
use std::hint::black_box;
use std::time::Instant;
use wbmpc_core::qp::dump::{synthetic_next_tick, synthetic_qp, SyntheticSpec};
use wbmpc_core::qp::{
    ClarabelBackend, ClarabelSettings, OcpQp, OcpQpSolution, QpBackend, RiccatiBackend,
    RiccatiSettings,
};

/// Time `solve(k)` for k cycling over `count` problems: batches of `count` solves, 40 batches.
fn time(name: &str, count: usize, mut solve: impl FnMut(usize)) {
    for k in 0..count {
        solve(k);
    }
    let mut per = Vec::new();
    for _ in 0..40 {
        let t0 = Instant::now();
        for k in 0..count {
            solve(k);
        }
        per.push(t0.elapsed().as_secs_f64() * 1e3 / count as f64);
    }
    per.sort_by(|a, b| a.total_cmp(b));
    println!(
        "{name:<40} min {:.3} ms  median {:.3} ms per QP",
        per[0],
        per[per.len() / 2]
    );
}

fn main() {
    let filter = std::env::args().nth(1).filter(|a| !a.starts_with('-'));
    let run = |name: &str| filter.as_deref().is_none_or(|f| name.contains(f));
    let spec = SyntheticSpec::reference(20);
    let base: Vec<_> = (0..8).map(|s| synthetic_qp(&spec, s)).collect();
    let next: Vec<_> = base
        .iter()
        .enumerate()
        .map(|(i, q)| synthetic_next_tick(q, i as u64, 0.02))
        .collect();
    let mut prev: Vec<_> = base.iter().map(|q| OcpQpSolution::zeros(&q.dims)).collect();
    let mut cold = RiccatiBackend::new(RiccatiSettings {
        warm_start: false,
        ..Default::default()
    })
    .unwrap();
    for (q, s) in base.iter().zip(prev.iter_mut()) {
        assert!(cold.solve(q, s).is_usable());
    }
    let mut sol = OcpQpSolution::zeros(&base[0].dims);
    if run("clarabel") {
        let mut c = ClarabelBackend::new(ClarabelSettings::default()).unwrap();
        let mut its = 0;
        time("clarabel n20", base.len(), |k| {
            assert!(c.solve(black_box(&base[k]), &mut sol).is_usable());
            its += sol.iterations;
        });
        println!(
            "{:<40} {:.1} iterations per QP",
            "",
            its as f64 / (41 * base.len()) as f64
        );
    }
    if run("clarabel") {
        // the alternative to a finite-bound pattern: every bound row present, infinite ones clipped
        let clip =
            |v: &mut nalgebra::DVector<f64>| v.iter_mut().for_each(|x| *x = x.clamp(-1e6, 1e6));
        let clipped: Vec<OcpQp> = base
            .iter()
            .map(|q| {
                let mut q = q.clone();
                q.x_lb.iter_mut().chain(q.x_ub.iter_mut()).for_each(clip);
                q.u_lb.iter_mut().chain(q.u_ub.iter_mut()).for_each(clip);
                q.g_lb.iter_mut().chain(q.g_ub.iter_mut()).for_each(clip);
                q
            })
            .collect();
        let mut c = ClarabelBackend::new(ClarabelSettings::default()).unwrap();
        let mut its = 0;
        time(
            "clarabel n20, infinite bounds clipped to 1e6",
            clipped.len(),
            |k| {
                assert!(c.solve(black_box(&clipped[k]), &mut sol).is_usable());
                its += sol.iterations;
            },
        );
        println!(
            "{:<40} {:.1} iterations per QP",
            "",
            its as f64 / (41 * base.len()) as f64
        );
    }
    let configs = [
        (
            "riccati cold n20",
            RiccatiSettings {
                warm_start: false,
                ..Default::default()
            },
            false,
        ),
        (
            "riccati warm (duals only) next tick n20",
            RiccatiSettings::default(),
            true,
        ),
        (
            "riccati warm next tick n20",
            RiccatiSettings {
                warm_start_primal: true,
                ..Default::default()
            },
            true,
        ),
        (
            "riccati warm next tick n20 tol 1e-6",
            RiccatiSettings {
                warm_start_primal: true,
                tol: 1e-6,
                tol_comp: 1e-8,
                ..Default::default()
            },
            true,
        ),
    ];
    for (name, settings, warm) in configs {
        if !run(name) {
            continue;
        }
        let mut r = RiccatiBackend::new(settings).unwrap();
        let mut its = 0;
        time(name, base.len(), |k| {
            if warm {
                sol.clone_from(&prev[k]);
            }
            assert!(r
                .solve(black_box(if warm { &next[k] } else { &base[k] }), &mut sol)
                .is_usable());
            its += r.info().iterations;
        });
        println!(
            "{:<40} {:.1} iterations per QP",
            "",
            its as f64 / (41 * base.len()) as f64
        );
    }
    for n in [10, 20, 40, 80] {
        let name = format!("riccati cold n{n}");
        if !run(&name) || n == 20 {
            continue;
        }
        let qps: Vec<_> = (0..8)
            .map(|s| synthetic_qp(&SyntheticSpec::reference(n), s))
            .collect();
        let mut s = OcpQpSolution::zeros(&qps[0].dims);
        let mut r = RiccatiBackend::new(RiccatiSettings {
            warm_start: false,
            ..Default::default()
        })
        .unwrap();
        time(&name, qps.len(), |k| {
            assert!(r.solve(black_box(&qps[k]), &mut s).is_usable())
        });
    }
}
