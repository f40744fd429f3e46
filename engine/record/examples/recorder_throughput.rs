//! How fast the logging thread writes ticks: `cargo run --release -p wbmpc-record --example
//! recorder_throughput -- RECORDING.mcap` re-records the ticks of an existing recording as fast as the
//! consumer takes them and prints ticks per second and bytes per tick.
use std::sync::Arc;
use std::time::Instant;
use wbmpc_core::model::RobotModel;
use wbmpc_record::{read_mcap, Recorder, RecorderOptions};

fn main() {
    let path = std::env::args()
        .nth(1)
        .expect("usage: recorder_throughput RECORDING.mcap");
    let rec = read_mcap(std::path::Path::new(&path)).expect("read recording");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
    let model = Arc::new(RobotModel::resolve(&rec.data.info.robot, &root).expect("robot"));
    let out = std::env::temp_dir().join(format!("wbmpc-throughput-{}.mcap", std::process::id()));
    let n = rec.data.ticks.len();
    let options = RecorderOptions {
        capacity: n + 1,
        hold_consumer: None,
        consumer_delay: None,
    };
    let mut r = Recorder::create(&out, model, rec.data.info.clone(), options).expect("create");
    let t0 = Instant::now();
    for t in &rec.data.ticks {
        r.record(t.clone());
    }
    let offered = t0.elapsed().as_secs_f64();
    let stats = r.finish(None).expect("finish");
    let total = t0.elapsed().as_secs_f64();
    println!(
        "{n} ticks: producer {:.1} us per tick, logger {:.0} ticks/s ({:.2} ms per tick), {:.1} kB per tick, dropped {}",
        offered / n as f64 * 1e6,
        n as f64 / total,
        total / n as f64 * 1e3,
        stats.bytes as f64 / n as f64 / 1e3,
        stats.ticks_dropped
    );
    let _ = std::fs::remove_file(out);
}
