//! The Riccati backend allocates nothing per solve once its workspace exists for the dims
//! (counted by a global allocator wrapper; this file is its own test binary, one test only). Only
//! the test's own thread is counted: the test harness's threads may allocate meanwhile (seen once
//! on a loaded machine: 4 allocations that no solve made, each solve measured alone made none).
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use wbmpc_core::qp::dump::{synthetic_qp, SyntheticSpec};
use wbmpc_core::qp::{OcpQpSolution, QpBackend, QpStatus, RiccatiBackend, RiccatiSettings};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    /// set on the test's thread only (a const-initialised Cell: reading it never allocates)
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTED.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded unchanged to the system allocator
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn riccati_solves_allocate_nothing_after_the_first() {
    COUNTED.with(|c| c.set(true));
    let spec = SyntheticSpec::reference(20);
    let qps: Vec<_> = (0..4).map(|s| synthetic_qp(&spec, 700 + s)).collect();
    let mut r = RiccatiBackend::new(RiccatiSettings::default()).unwrap();
    let mut sol = OcpQpSolution::zeros(&qps[0].dims);
    assert_eq!(r.solve(&qps[0], &mut sol), QpStatus::Solved);
    let mut bad = qps[1].clone();
    bad.q_vec[3][0] = f64::NAN;
    let before = ALLOCS.load(Ordering::Relaxed);
    for qp in &qps {
        // warm-started from the previous solution (cold retries allowed), residual and Farkas checks
        assert!(r.solve(qp, &mut sol).is_usable());
    }
    assert_eq!(r.solve(&bad, &mut sol), QpStatus::NumericalError);
    let during = ALLOCS.load(Ordering::Relaxed) - before;
    assert_eq!(during, 0, "{during} allocations during solves");
    // and the counter does count: a clone allocates
    let c = qps[0].clone();
    assert!(ALLOCS.load(Ordering::Relaxed) > before);
    drop(c);
}
