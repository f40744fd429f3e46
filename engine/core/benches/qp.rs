//! QP backends on seeded synthetic OCP QPs of the reference size (N = 20, nx = 10, nu = 9), and the
//! Riccati interior point as the horizon grows (N = 10, 20, 40, 80).
//! Run: `cargo bench -p wbmpc-core --bench qp -- --warm-up-time 1 --measurement-time 3`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::hint::black_box;
use wbmpc_core::qp::dump::{synthetic_next_tick, synthetic_qp, SyntheticSpec};
use wbmpc_core::qp::{
    ClarabelBackend, ClarabelSettings, OcpQp, OcpQpSolution, QpBackend, RiccatiBackend,
    RiccatiSettings,
};

/// Eight seeded QPs per size, solved in turn, so one sample is not one lucky problem.
fn qp_set(n: usize) -> Vec<OcpQp> {
    (0..8)
        .map(|seed| synthetic_qp(&SyntheticSpec::reference(n), seed))
        .collect()
}

fn solve_all(b: &mut dyn QpBackend, qps: &[OcpQp], sols: &mut [OcpQpSolution], i: &mut usize) {
    let k = *i % qps.len();
    *i += 1;
    let st = b.solve(black_box(&qps[k]), &mut sols[k]);
    assert!(st.is_usable(), "{} failed on QP {k}: {st:?}", b.name());
}

fn reference_size(c: &mut Criterion) {
    let qps = qp_set(20);
    let mut g = c.benchmark_group("qp_reference_n20");
    let mut clarabel = ClarabelBackend::new(ClarabelSettings::default()).unwrap();
    let mut sols: Vec<_> = qps.iter().map(|q| OcpQpSolution::zeros(&q.dims)).collect();
    let mut i = 0;
    g.bench_function("clarabel", |b| {
        b.iter(|| solve_all(&mut clarabel, &qps, &mut sols, &mut i))
    });
    let mut cold = RiccatiBackend::new(RiccatiSettings {
        warm_start: false,
        ..Default::default()
    })
    .unwrap();
    g.bench_function("riccati_cold", |b| {
        b.iter(|| solve_all(&mut cold, &qps, &mut sols, &mut i))
    });
    g.finish();
}

fn copy_solution(from: &OcpQpSolution, to: &mut OcpQpSolution) {
    for (a, b) in [
        (&from.x, &mut to.x),
        (&from.u, &mut to.u),
        (&from.pi, &mut to.pi),
    ] {
        for (p, q) in a.iter().zip(b.iter_mut()) {
            q.copy_from(p);
        }
    }
    for (a, b) in [
        (&from.lam_x, &mut to.lam_x),
        (&from.lam_u, &mut to.lam_u),
        (&from.lam_g, &mut to.lam_g),
    ] {
        for (p, q) in a.iter().zip(b.iter_mut()) {
            q.copy_from(p);
        }
    }
}

/// Warm start as in RTI: the previous tick's solution for a slightly moved QP, at the default
/// tolerances, at `RiccatiSettings::rti()` (what `--qp riccati` runs) and at a looser controller's
/// tolerance (1e-6 residuals, 1e-8 complementarity).
fn warm_start(c: &mut Criterion) {
    let base = qp_set(20);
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
    let mut g = c.benchmark_group("qp_next_tick_n20");
    let configs = [
        (
            "riccati_cold",
            RiccatiSettings {
                warm_start: false,
                ..Default::default()
            },
        ),
        ("riccati_warm_duals_only", RiccatiSettings::default()),
        (
            "riccati_warm",
            RiccatiSettings {
                warm_start_primal: true,
                ..Default::default()
            },
        ),
        ("riccati_rti", RiccatiSettings::rti()),
        (
            "riccati_warm_tol1e-6",
            RiccatiSettings {
                warm_start_primal: true,
                tol: 1e-6,
                tol_comp: 1e-8,
                ..Default::default()
            },
        ),
    ];
    for (name, settings) in configs {
        let mut r = RiccatiBackend::new(settings).unwrap();
        let mut sol = OcpQpSolution::zeros(&base[0].dims);
        let mut i = 0usize;
        g.bench_function(name, |b| {
            b.iter(|| {
                let k = i % next.len();
                i += 1;
                copy_solution(&prev[k], &mut sol);
                let st = r.solve(black_box(&next[k]), &mut sol);
                assert!(st.is_usable(), "{name} failed on QP {k}: {st:?}");
            })
        });
    }
    g.finish();
}

fn horizon_growth(c: &mut Criterion) {
    let mut g = c.benchmark_group("riccati_cold_by_horizon");
    for n in [10, 20, 40, 80] {
        let qps = qp_set(n);
        let mut sols: Vec<_> = qps.iter().map(|q| OcpQpSolution::zeros(&q.dims)).collect();
        let mut r = RiccatiBackend::new(RiccatiSettings {
            warm_start: false,
            ..Default::default()
        })
        .unwrap();
        let mut i = 0;
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| solve_all(&mut r, &qps, &mut sols, &mut i))
        });
    }
    g.finish();
}

criterion_group!(benches, reference_size, warm_start, horizon_growth);
criterion_main!(benches);
