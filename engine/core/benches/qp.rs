//! QP backends on seeded synthetic OCP QPs of the reference size (N = 20, nx = 10, nu = 9), and the
//! Riccati interior point as the horizon grows (N = 10, 20, 40, 80).
//! Run: `cargo bench -p wbmpc-core --bench qp -- --warm-up-time 1 --measurement-time 3`
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::hint::black_box;
use wbmpc_core::solver::qp_dump::{synthetic_qp, SyntheticSpec};
use wbmpc_core::solver::{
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

criterion_group!(benches, reference_size, horizon_growth);
criterion_main!(benches);
