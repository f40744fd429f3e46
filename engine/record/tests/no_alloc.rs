//! Once its buffers have grown, handing a tick to the recorder allocates nothing on the caller's thread
//! (the control loop), whether the tick is taken or dropped. Counted with a global allocator that counts
//! only the allocations of threads that asked to be counted.
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use wbmpc_record::{Recorder, RecorderOptions, RunInfo, TickRecord as Tick};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);
thread_local! {
    static COUNT_HERE: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNT_HERE.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNT_HERE.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn sample(k: usize, src: &Tick) -> impl FnOnce(&mut Tick) + '_ {
    move |t: &mut Tick| {
        t.t = k as f64 * 0.01;
        t.x.clone_from(&src.x);
        t.u.clone_from(&src.u);
        t.qp_status = src.qp_status;
        t.mode = src.mode;
        t.stage.clone_from(&src.stage);
        t.weights.clone_from(&src.weights);
        t.task_costs.clone_from(&src.task_costs);
        t.predicted_x.clone_from(&src.predicted_x);
        t.ee_reference = src.ee_reference;
    }
}

fn counted(f: impl FnOnce()) -> u64 {
    COUNT_HERE.with(|c| c.set(true));
    let before = ALLOCS.load(Ordering::Relaxed);
    f();
    let n = ALLOCS.load(Ordering::Relaxed) - before;
    COUNT_HERE.with(|c| c.set(false));
    n
}

fn empty_world() -> wbmpc_core::world::World {
    let worlds = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/worlds");
    wbmpc_core::world::World::load(worlds.join("empty.toml")).unwrap()
}

fn setup() -> (Arc<wbmpc_core::model::RobotModel>, RunInfo, Tick) {
    let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
    let model =
        Arc::new(wbmpc_core::model::RobotModel::resolve("panda-diffdrive", &robots).unwrap());
    let n_knots = 21;
    let info = RunInfo {
        robot: model.name().into(),
        behaviour: "test".into(),
        sim: "none".into(),
        world: "empty".into(),
        tick_s: 0.01,
        knot_dt_s: 0.1,
        n_knots,
        state_names: model.state_names(),
        control_names: model.control_names(),
        task_names: vec!["ee_pose".into()],
    };
    let x = model.default_state().as_slice().to_vec();
    let src = Tick {
        x: x.clone(),
        u: vec![0.1; model.nu()],
        qp_status: Some(wbmpc_core::qp::QpStatus::Solved),
        mode: wbmpc_core::solver::ControlMode::Tracking,
        stage: "reach".into(),
        weights: vec![1.0; n_knots],
        task_costs: vec![0.5],
        predicted_x: x.iter().cycle().take(x.len() * n_knots).copied().collect(),
        ee_reference: Some([1.0, 0.4, 0.8]),
        ..Tick::default()
    };
    (model, info, src)
}

/// Consumer held: the first `capacity` ticks fill the channel (fresh buffers), every later tick is
/// refused and its buffer kept for the next: dropping allocates nothing at all.
#[test]
fn dropping_ticks_allocates_nothing() {
    let (model, info, src) = setup();
    let path = std::env::temp_dir().join(format!("wbmpc-noalloc-held-{}.mcap", std::process::id()));
    let (release, hold) = std::sync::mpsc::channel();
    let capacity = 16;
    let mut rec = Recorder::create(
        Some(&path),
        model,
        &empty_world(),
        info,
        RecorderOptions {
            capacity,
            hold_consumer: Some(hold),
            ..Default::default()
        },
    )
    .unwrap();
    for k in 0..=capacity {
        rec.record_with(sample(k, &src));
    }
    assert_eq!(rec.ticks_dropped(), 1);
    let allocs = counted(|| {
        for k in 0..1000 {
            rec.record_with(sample(capacity + 1 + k, &src));
        }
    });
    assert_eq!(allocs, 0);
    assert_eq!(rec.ticks_dropped(), 1001);
    release.send(()).unwrap();
    let stats = rec.finish(None).unwrap();
    assert_eq!(stats.ticks_recorded, capacity as u64);
    let _ = std::fs::remove_file(&path);
}

/// Consumer running: written buffers come back and are refilled in place. Over 500 ticks the loop
/// allocates only for new buffers when none had come back yet, not ~10 times every tick.
#[test]
fn steady_recording_reuses_buffers() {
    let (model, info, src) = setup();
    let path = std::env::temp_dir().join(format!("wbmpc-noalloc-run-{}.mcap", std::process::id()));
    let mut rec = Recorder::create(
        Some(&path),
        model,
        &empty_world(),
        info,
        RecorderOptions::default(),
    )
    .unwrap();
    for k in 0..100 {
        rec.record_with(sample(k, &src));
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let allocs = counted(|| {
        for k in 100..600 {
            rec.record_with(sample(k, &src));
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    });
    let stats = rec.finish(None).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(stats.ticks_dropped, 0);
    eprintln!("{allocs} allocations on the loop thread for 500 ticks");
    // Without reuse every tick allocates ~10 times (5000 here). How many buffers come back in time depends
    // on scheduling: 0-9 on an idle machine, 513 seen with the other test of this binary loading both cores.
    // The bound separates reuse from no reuse without depending on the scheduler.
    assert!(allocs <= 1500, "{allocs} allocations for 500 ticks");
}
