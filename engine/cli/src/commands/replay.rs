//! `wbmpc replay <file.mcap>`: the stage timeline, status counts and summary metrics of a recording, read
//! back with the mcap crate, and optionally its figures again (`--plots DIR`).

/// println! that stops quietly when stdout is closed (`wbmpc replay ... | head`) instead of panicking.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}
use crate::commands::plot::{resolve_recording, FormatChoice};
use anyhow::{bail, Result};
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
pub struct ReplayArgs {
    /// an .mcap recording (or a run folder with run.mcap)
    pub file: PathBuf,
    /// re-render the figures from the recording into this folder
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// image format for --plots
    #[arg(long, value_enum, default_value_t = FormatChoice::Png)]
    pub format: FormatChoice,
    /// re-render the run's video from the camera frames in the recording (runs made with --video)
    #[arg(long, value_name = "FILE.gif")]
    pub gif: Option<PathBuf>,
}

fn fmt_num(v: &serde_json::Value, key: &str) -> String {
    v.pointer(key)
        .and_then(|x| x.as_f64())
        .map_or_else(|| "-".into(), |x| format!("{x:.4}"))
}

pub fn run(args: &ReplayArgs) -> Result<()> {
    let file = resolve_recording(&args.file)?;
    let rec = wbmpc_record::read_mcap(&file)?;
    if let Some(why) = &rec.truncated {
        eprintln!("warning: {}: {why}", file.display());
    }
    let d = &rec.data;
    let i = &d.info;
    let (t0, t1) = (d.ticks[0].t, d.ticks[d.ticks.len() - 1].t);
    say!(
        "{}: {} on robot {} ({} sim, world '{}'), {} ticks from {t0:.2} s to {t1:.2} s (recording format {}{})",
        file.display(),
        i.behaviour,
        i.robot,
        i.sim,
        i.world,
        d.ticks.len(),
        rec.format,
        if rec.format < wbmpc_record::schema::RECORDING_FORMAT {
            ": an older one, all JSON, without the 3-D scene; read as it is"
        } else {
            ""
        }
    );
    say!("channels:");
    for c in &rec.channels {
        say!(
            "  {:<22} {:<26} {:>7} messages",
            c.topic,
            c.schema,
            c.messages
        );
    }
    say!("stage timeline:");
    for s in d.stages() {
        let version = d
            .ticks
            .iter()
            .find(|t| t.t >= s.start_s && t.stage == s.name)
            .map(|t| t.plan_version.as_str())
            .unwrap_or("");
        say!(
            "  {:>8.2} s - {:>8.2} s  ({:>6.2} s)  {}{}",
            s.start_s,
            s.end_s,
            s.end_s - s.start_s,
            if s.name.is_empty() { "(none)" } else { &s.name },
            if version.is_empty() {
                String::new()
            } else {
                format!("  plan {version}")
            }
        );
    }
    say!("status counts (QP status / controller mode):");
    for (status, mode, n) in d.status_counts() {
        say!("  {status:<24} {mode:<10} {n:>7}");
    }
    // the same statistics as the run's metrics.json
    let solve: Vec<f64> = d
        .ticks
        .iter()
        .map(|t| t.solve_ms)
        .filter(|v| v.is_finite())
        .collect();
    let solve = wbmpc_runtime::metrics::summarize(&solve);
    let err: Vec<f64> = d
        .ticks
        .iter()
        .filter_map(|t| {
            t.ee_reference.map(|r| {
                ((t.ee_position[0] - r[0]).powi(2)
                    + (t.ee_position[1] - r[1]).powi(2)
                    + (t.ee_position[2] - r[2]).powi(2))
                .sqrt()
            })
        })
        .collect();
    say!("summary (from the recorded ticks):");
    say!(
        "  solve ms median {:.3} p95 {:.3} max {:.3}; EE error final {} m, max {} m",
        solve.median,
        solve.p95,
        solve.max,
        err.last().map_or("-".into(), |e| format!("{e:.4}")),
        err.iter()
            .copied()
            .reduce(f64::max)
            .map_or("-".into(), |e| format!("{e:.4}")),
    );
    say!(
        "  manipulability min {:.4}, base speed max {:.3} m/s, min clearance {:.3} m",
        d.ticks
            .iter()
            .map(|t| t.manipulability)
            .fold(f64::INFINITY, f64::min),
        d.ticks.iter().map(|t| t.base_speed_mps).fold(0.0, f64::max),
        d.ticks
            .iter()
            .map(|t| t.clearance_m)
            .fold(f64::INFINITY, f64::min),
    );
    if let Some(m) = &d.metrics {
        say!(
            "run metrics: success {}, end {}, duration {} s, solver failures {}, EE error final {} m",
            m["success"],
            m["end_reason"],
            fmt_num(m, "/duration_s"),
            m["solver_failures"],
            fmt_num(m, "/ee_position_error_m/final")
        );
    } else {
        say!("run metrics: none (the recording ended without a summary: did the run stop early?)");
    }
    if let Some(r) = &rec.recorder {
        say!(
            "recorder: {} ticks offered, {} recorded, {} dropped",
            r["ticks_offered"],
            r["ticks_recorded"],
            r["ticks_dropped"]
        );
    }
    if !rec.diagnostics.is_empty() {
        say!("diagnostics ({}):", rec.diagnostics.len());
        for x in rec.diagnostics.iter().take(20) {
            say!("  {:>8.2} s  [{}] {}", x.t, x.level.as_str(), x.message);
        }
    }
    if let Some(dir) = &args.plots {
        for f in wbmpc_record::plot_run(d, dir, args.format.into())? {
            say!("{}", f.display());
        }
    }
    if let Some(path) = &args.gif {
        if rec.images.is_empty() {
            bail!(
                "{} has no camera frames (/camera/chase): record the run with --sim pybullet --video",
                file.display()
            );
        }
        let dt = if rec.images.len() > 1 {
            (rec.images[rec.images.len() - 1].0 - rec.images[0].0) / (rec.images.len() - 1) as f64
        } else {
            0.1
        };
        let mut gif =
            wbmpc_record::video::GifWriter::create(path, (dt * 100.0).round().max(1.0) as u16)?;
        for (t, png) in &rec.images {
            let (w, h, rgb) = wbmpc_record::video::decode_png(png)
                .map_err(|e| anyhow::anyhow!("camera frame at t = {t:.2} s: {e}"))?;
            gif.add(w as u16, h as u16, &rgb)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        }
        let n = gif
            .finish()
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        say!("{} ({n} frames from the recording)", path.display());
    }
    Ok(())
}
