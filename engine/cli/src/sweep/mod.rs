//! `wbmpc sweep FILE.rhai [run options] --seeds N --out D`: many seeded `wbmpc run`s of one behaviour
//! (and with `--spec SWEEP.toml` a grid over robots, worlds and constants), as one self-contained
//! command line each in `D/jobs.txt`, run here by a local pool of child processes (`pool`) or
//! elsewhere by GNU parallel, a Slurm array or Ray (docs/sweeps.md), and summarised from the run
//! folders `D/runs/<id>/` (`summary`).
pub mod pool;
pub mod spec;
pub mod summary;

use crate::commands::run::RunArgs;
use anyhow::{bail, Context, Result};
use pool::{Job, JobStatus};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Mutex;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
#[command(
    after_help = "Every run is `wbmpc run FILE [run options] --seed S --out D/runs/<id>`, \
listed in D/jobs.txt (one self-contained command a line). A run whose metrics.json exists is \
skipped, so the same command resumes a sweep. --out is the sweep folder; --seed is the first seed \
(default 0). Runs are not recorded (no run.mcap) unless --mcap is given."
)]
pub struct SweepArgs {
    /// the behaviour and the options every run gets (`wbmpc run --help`)
    #[command(flatten)]
    pub run: RunArgs,
    /// runs per grid point, seeds S, S+1, ... (S = --seed, default 0); default: the spec's `seeds`
    #[arg(long)]
    pub seeds: Option<u64>,
    /// runs at once (default: the number of cores)
    #[arg(long)]
    pub jobs: Option<usize>,
    /// a grid over robots, worlds and behaviour constants, and constants sampled per seed (TOML;
    /// docs/sweeps.md)
    #[arg(long, value_name = "SWEEP.toml")]
    pub spec: Option<PathBuf>,
    /// wall-clock limit of one run, s (then SIGTERM: the run brakes and ends; one retry); default
    /// 5 x --max-duration-s + 60
    #[arg(long)]
    pub timeout_s: Option<f64>,
    /// record every run (run.mcap, ~0.9 MB per simulated second)
    #[arg(long)]
    pub mcap: bool,
    /// only write D/jobs.txt (for a cluster); `--summarize-only` later collects the results
    #[arg(long, conflicts_with = "summarize_only")]
    pub plan_only: bool,
    /// only (re)write the summary from the run folders (after GNU parallel, Slurm or Ray ran jobs.txt)
    #[arg(long)]
    pub summarize_only: bool,
}

/// One run of the sweep, planned.
struct PlannedRun {
    job: Job,
    row: summary::Planned,
}

/// Absolute form of a path argument, so a job line runs from any folder.
fn absolute(p: &str) -> String {
    std::path::absolute(p).map_or(p.to_string(), |a| a.display().to_string())
}

/// A shell word: quoted when it holds anything but [A-Za-z0-9_./=,:+-].
fn shell_word(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_./=,:+-@%".contains(c));
    if plain {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

fn plan(args: &SweepArgs, out: &Path) -> Result<Vec<PlannedRun>> {
    let spec = match &args.spec {
        Some(p) => spec::SweepSpec::load(p)?,
        None => spec::SweepSpec::default(),
    };
    let Some(seeds) = args.seeds.or(spec.seeds) else {
        bail!("--seeds N is missing (or `seeds = N` in the --spec file)");
    };
    if seeds == 0 {
        bail!("--seeds 0: a sweep needs at least one run");
    }
    let first = args.run.seed.unwrap_or(0);
    let exe = std::env::current_exe().context("cannot find the wbmpc binary")?;
    let points = spec.points();
    let mut runs = Vec::new();
    for (p, point) in points.iter().enumerate() {
        for seed in first..first + seeds {
            let id = if points.len() == 1 {
                format!("s{seed:04}")
            } else {
                format!("p{p:02}-s{seed:04}")
            };
            let dir = out.join("runs").join(&id);
            let mut run = args.run.clone();
            run.seed = Some(seed);
            run.out = Some(dir.clone());
            run.no_record = !args.mcap;
            if let Some(r) = &point.robot {
                run.robot = r.clone();
            }
            if let Some(w) = &point.world {
                run.world = w.clone();
            }
            let mut set: Vec<(String, String)> = run.set.clone();
            for (n, v) in point.set.iter().cloned().chain(spec.sampled(seed)) {
                set.retain(|(m, _)| *m != n);
                set.push((n, v));
            }
            run.set = set.clone();
            // paths absolute, so the line runs from anywhere on a shared filesystem
            if run.behaviour.ends_with(".rhai") {
                run.behaviour = absolute(&run.behaviour);
            }
            for p in [&mut run.world, &mut run.robot] {
                if p.ends_with(".toml") || p.contains('/') {
                    *p = absolute(p);
                }
            }
            run.lib_path = run
                .lib_path
                .iter()
                .map(|l| PathBuf::from(absolute(&l.display().to_string())))
                .collect();
            let mut argv = vec![exe.display().to_string(), "run".to_string()];
            argv.extend(run.to_command_line());
            runs.push(PlannedRun {
                job: Job {
                    id: id.clone(),
                    argv,
                    dir: dir.clone(),
                },
                row: summary::Planned {
                    id,
                    seed,
                    robot: run.robot.clone(),
                    world: run.world.clone(),
                    set,
                    dir,
                },
            });
        }
    }
    Ok(runs)
}

/// `wbmpc sweep`: true when every run succeeded.
pub fn run(args: &SweepArgs) -> Result<bool> {
    let Some(out) = args.run.out.clone() else {
        bail!("--out D is missing: the sweep folder (D/jobs.txt, D/runs/<id>/, D/summary.md)");
    };
    if args.run.watch || args.run.gui || args.run.record.is_some() {
        bail!("--watch, --gui and --record are for a single `wbmpc run`, not a sweep (--mcap records every run)");
    }
    if args.jobs == Some(0) {
        bail!("--jobs 0: at least one run at a time");
    }
    crate::commands::run::check_numeric_flags(&args.run)?;
    let timeout_s = args
        .timeout_s
        .unwrap_or(5.0 * args.run.max_duration_s + 60.0);
    if !(timeout_s.is_finite() && timeout_s > 0.0) {
        bail!("--timeout-s {timeout_s} must be a finite number of seconds > 0");
    }
    let out = PathBuf::from(absolute(&out.display().to_string()));
    std::fs::create_dir_all(out.join("runs")).map_err(|e| {
        crate::exit::io_error(
            format!("cannot create the sweep folder {}", out.display()),
            e,
        )
    })?;
    let runs = plan(args, &out)?;
    let jobs_txt: String = runs
        .iter()
        .map(|r| {
            let words: Vec<String> = r.job.argv.iter().map(|w| shell_word(w)).collect();
            words.join(" ") + "\n"
        })
        .collect();
    std::fs::write(out.join("jobs.txt"), jobs_txt).map_err(|e| {
        crate::exit::io_error(
            format!("cannot write {}", out.join("jobs.txt").display()),
            e,
        )
    })?;
    let title = format!(
        "{} ({} runs, {} sim, world {})",
        args.run.behaviour,
        runs.len(),
        match args.run.sim {
            crate::commands::run::SimChoice::Kinematic => "kinematic",
            crate::commands::run::SimChoice::Pybullet => "pybullet",
        },
        args.run.world
    );
    if args.plan_only {
        println!(
            "{} jobs written to {}",
            runs.len(),
            out.join("jobs.txt").display()
        );
        return Ok(true);
    }
    let started = Instant::now();
    let mut interrupted = false;
    if !args.summarize_only {
        let workers = args
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        interrupted = run_local(&runs, workers, Duration::from_secs_f64(timeout_s))?;
    }
    let rows: Vec<summary::Row> = runs.iter().map(|r| summary::row_of(&r.row)).collect();
    let wall = (!args.summarize_only).then(|| started.elapsed().as_secs_f64());
    let md = summary::write(&out, &title, &rows, wall)?;
    println!("{}", md.lines().take(3).collect::<Vec<_>>().join("\n"));
    println!(
        "summary: {} and {}",
        out.join("summary.md").display(),
        out.join("summary.csv").display()
    );
    if interrupted {
        // the summary of what finished is written first: an interrupted sweep keeps its results
        bail!(crate::exit::EnvironmentError(format!(
            "the sweep was interrupted: the summary holds the {} of {} runs that finished; start \
             the same command again to run what is left",
            rows.iter().filter(|r| r.success.is_some()).count(),
            rows.len()
        )));
    }
    Ok(rows.iter().all(|r| r.success == Some(true)))
}

/// The local pool with a progress bar (a line per run when stderr is not a terminal); true when a
/// signal interrupted it.
fn run_local(runs: &[PlannedRun], workers: usize, timeout: Duration) -> Result<bool> {
    let jobs: Vec<Job> = runs.iter().map(|r| r.job.clone()).collect();
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .progress_chars("=> "),
    );
    let counts = Mutex::new((0usize, 0usize, 0usize)); // (finished with a verdict, succeeded, skipped)
    let stop = pool::stop_flag();
    let on_done = |job: &Job, status: &JobStatus| {
        let planned = runs.iter().find(|r| r.job.id == job.id).map(|r| &r.row);
        let ok = planned.map(summary::row_of).and_then(|r| r.success);
        let mut c = counts.lock().expect("counts");
        if ok.is_some() {
            c.0 += 1;
        }
        if ok == Some(true) {
            c.1 += 1;
        }
        if *status == JobStatus::Skipped {
            c.2 += 1;
        }
        let msg = format!(
            "success {}/{} ({:.0} %){}",
            c.1,
            c.0,
            100.0 * c.1 as f64 / c.0.max(1) as f64,
            if c.2 > 0 {
                format!(", {} skipped (done before)", c.2)
            } else {
                String::new()
            }
        );
        bar.set_message(msg.clone());
        bar.inc(1);
        if bar.is_hidden() {
            let what = match status {
                JobStatus::Skipped => "skipped (metrics.json exists)".to_string(),
                JobStatus::Ran(a) => format!(
                    "{} in {:.1} s wall{}{}",
                    match ok {
                        Some(true) => "success",
                        Some(false) => "FAILED",
                        None => "no metrics",
                    },
                    a.wall_s,
                    if a.attempts > 1 {
                        format!(", {} attempts", a.attempts)
                    } else {
                        String::new()
                    },
                    if a.timed_out { ", timed out" } else { "" }
                ),
                JobStatus::NotStarted => "not started".into(),
            };
            eprintln!(
                "[sweep] {} {what}; {} of {} done, {msg}",
                job.id,
                bar.position(),
                jobs.len()
            );
        }
    };
    pool::run_pool(&jobs, workers, timeout, &stop, &on_done);
    bar.finish();
    Ok(stop.load(Ordering::SeqCst))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_words_quote_what_a_shell_would_split() {
        assert_eq!(shell_word("/a/b.rhai"), "/a/b.rhai");
        assert_eq!(shell_word("CENTRE_W=0.02"), "CENTRE_W=0.02");
        assert_eq!(shell_word("a b"), "'a b'");
        assert_eq!(shell_word("it's"), "'it'\\''s'");
    }
}
