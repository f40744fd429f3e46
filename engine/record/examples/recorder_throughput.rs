//! How fast the logging thread writes ticks: `cargo run --release -p wbmpc-record --example
//! recorder_throughput -- RECORDING.mcap` re-records the ticks of an existing recording as fast as the
//! consumer takes them and prints ticks per second and bytes per tick.
use std::sync::Arc;
use std::time::Instant;
use wbmpc_core::model::RobotModel;
use wbmpc_core::world::World;
use wbmpc_record::{read_mcap, Recorder, RecorderOptions};

fn main() {
    let path = std::env::args()
        .nth(1)
        .expect("usage: recorder_throughput RECORDING.mcap");
    let rec = read_mcap(std::path::Path::new(&path)).expect("read recording");
    let sim = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim");
    let model =
        Arc::new(RobotModel::resolve(&rec.data.info.robot, &sim.join("robots")).expect("robot"));
    let world = World::resolve(&rec.data.info.world, &sim.join("worlds")).expect("world");
    let out = std::env::temp_dir().join(format!("wbmpc-throughput-{}.mcap", std::process::id()));
    let n = rec.data.ticks.len();
    let options = RecorderOptions {
        capacity: n + 1,
        ..Default::default()
    };
    let mut r = Recorder::create(Some(&out), model, &world, rec.data.info.clone(), options)
        .expect("create");
    let t0 = Instant::now();
    for t in &rec.data.ticks {
        r.record(t.clone());
    }
    let offered = t0.elapsed().as_secs_f64();
    let stats = r.finish(None).expect("finish");
    let total = t0.elapsed().as_secs_f64();
    let sim_minutes = n as f64 * rec.data.info.tick_s / 60.0;
    println!(
        "{n} ticks: producer {:.1} us per tick, logger {:.0} ticks/s ({:.2} ms per tick), {:.1} kB per tick ({:.1} MB per minute of run), dropped {}",
        offered / n as f64 * 1e6,
        n as f64 / total,
        total / n as f64 * 1e3,
        stats.bytes as f64 / n as f64 / 1e3,
        stats.bytes as f64 / 1e6 / sim_minutes,
        stats.ticks_dropped
    );
    let _ = std::fs::remove_file(out);
}
