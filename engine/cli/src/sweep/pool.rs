//! The local pool of `wbmpc sweep`: the jobs' `wbmpc run` command lines as child processes, J at a
//! time. Each run has a wall-clock timeout (SIGTERM, on which `wbmpc run` brakes the robot and writes
//! metrics.json; SIGKILL 10 s later) and one retry when it timed out or ended without a verdict (a
//! crash, a simulator that died: any exit but 0, 1 and 2). A run whose metrics.json exists is skipped,
//! so a sweep started again resumes. Each run folder gets `run.log` (the child's stdout and stderr)
//! and `sweep.json` (attempts, exit code, wall time, timed out).
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// One run: its id, its command line (argv[0] the `wbmpc` binary) and its run folder.
#[derive(Clone, Debug)]
pub struct Job {
    pub id: String,
    pub argv: Vec<String>,
    pub dir: PathBuf,
}

/// How a job went, as `sweep.json` in its run folder records it.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Attempts {
    pub attempts: u32,
    /// the last attempt's exit code (None: killed by a signal)
    pub exit_code: Option<i32>,
    pub timed_out: bool,
    /// wall time of all attempts, s
    pub wall_s: f64,
    /// the last line the run printed on stderr when it ended without metrics.json
    #[serde(default)]
    pub error: Option<String>,
}

/// What the pool did with a job.
#[derive(Clone, Debug, PartialEq)]
pub enum JobStatus {
    /// metrics.json was there already
    Skipped,
    Ran(Attempts),
    /// the sweep was interrupted before the job started
    NotStarted,
}

pub const METRICS: &str = "metrics.json";
pub const ATTEMPTS: &str = "sweep.json";
const TERM_GRACE: Duration = Duration::from_secs(10);
const POLL: Duration = Duration::from_millis(50);

/// Run `jobs` on `workers` threads; `on_done` sees each job as it ends (skipped ones first, in
/// order). `stop` set (the sweep's Ctrl-C): no new job starts, none is retried.
pub fn run_pool(
    jobs: &[Job],
    workers: usize,
    timeout: Duration,
    stop: &AtomicBool,
    on_done: &(dyn Fn(&Job, &JobStatus) + Sync),
) -> Vec<JobStatus> {
    let results: Mutex<Vec<JobStatus>> = Mutex::new(vec![JobStatus::NotStarted; jobs.len()]);
    let mut todo = Vec::new();
    for (i, job) in jobs.iter().enumerate() {
        if job.dir.join(METRICS).is_file() {
            results.lock().expect("results")[i] = JobStatus::Skipped;
            on_done(job, &JobStatus::Skipped);
        } else {
            todo.push(i);
        }
    }
    let next = AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..workers.max(1).min(todo.len().max(1)) {
            s.spawn(|| loop {
                if stop.load(Ordering::SeqCst) {
                    break;
                }
                let k = next.fetch_add(1, Ordering::SeqCst);
                let Some(&i) = todo.get(k) else { break };
                let status = JobStatus::Ran(run_job(&jobs[i], timeout, stop));
                on_done(&jobs[i], &status);
                results.lock().expect("results")[i] = status;
            });
        }
    });
    results.into_inner().expect("results")
}

/// Up to two attempts of one job; writes its `sweep.json`.
fn run_job(job: &Job, timeout: Duration, stop: &AtomicBool) -> Attempts {
    let started = Instant::now();
    let mut a = Attempts::default();
    loop {
        a.attempts += 1;
        let (exit, timed_out, error) = attempt(job, timeout);
        a.exit_code = exit;
        a.timed_out = timed_out;
        a.error = error;
        let verdict = matches!(exit, Some(0..=2)) && !timed_out;
        let interrupted = stop.load(Ordering::SeqCst);
        if interrupted && !verdict {
            // a run the sweep's own Ctrl-C ended is not a result: keep its metrics aside so that
            // the next start of the sweep runs it again
            let _ = std::fs::rename(
                job.dir.join(METRICS),
                job.dir.join("metrics.interrupted.json"),
            );
        }
        if verdict || interrupted || a.attempts >= 2 {
            break;
        }
        // the retry starts clean: a timed-out run's metrics (end_reason interrupted) are not its result
        let _ = std::fs::remove_file(job.dir.join(METRICS));
    }
    a.wall_s = started.elapsed().as_secs_f64();
    if let Ok(text) = serde_json::to_string_pretty(&a) {
        let _ = std::fs::write(job.dir.join(ATTEMPTS), text);
    }
    a
}

/// One attempt: (exit code, timed out, last stderr line when there is no metrics.json).
fn attempt(job: &Job, timeout: Duration) -> (Option<i32>, bool, Option<String>) {
    if let Err(e) = std::fs::create_dir_all(&job.dir) {
        return (
            None,
            false,
            Some(format!("cannot create {}: {e}", job.dir.display())),
        );
    }
    let log_path = job.dir.join("run.log");
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path);
    let (out, err) = match log.and_then(|f| Ok((f.try_clone()?, f))) {
        Ok((a, b)) => (Stdio::from(a), Stdio::from(b)),
        Err(e) => {
            return (
                None,
                false,
                Some(format!("cannot write {}: {e}", log_path.display())),
            )
        }
    };
    let child = Command::new(&job.argv[0])
        .args(&job.argv[1..])
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn();
    let mut child = match child {
        Ok(c) => c,
        Err(e) => {
            return (
                None,
                false,
                Some(format!("cannot start {}: {e}", job.argv[0])),
            )
        }
    };
    let (exit, timed_out) = wait_with_timeout(&mut child, timeout);
    let error = (!job.dir.join(METRICS).is_file()).then(|| last_error_line(&log_path));
    (exit, timed_out, error)
}

/// Wait for `child`; past `timeout` SIGTERM it, and SIGKILL it when it has not ended 10 s later.
fn wait_with_timeout(child: &mut Child, timeout: Duration) -> (Option<i32>, bool) {
    let start = Instant::now();
    let mut termed: Option<Instant> = None;
    loop {
        match child.try_wait() {
            Ok(Some(status)) => return (status.code(), termed.is_some()),
            Ok(None) => {}
            Err(_) => return (None, termed.is_some()),
        }
        match termed {
            None if start.elapsed() > timeout => {
                terminate(child);
                termed = Some(Instant::now());
            }
            Some(t) if t.elapsed() > TERM_GRACE => {
                let _ = child.kill();
                let status = child.wait().ok().and_then(|s| s.code());
                return (status, true);
            }
            _ => {}
        }
        std::thread::sleep(POLL);
    }
}

/// SIGTERM: `wbmpc run` brakes the robot, writes metrics.json and closes its simulator.
fn terminate(child: &Child) {
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
}

fn last_error_line(log: &Path) -> String {
    std::fs::read_to_string(log)
        .ok()
        .and_then(|t| {
            t.lines()
                .rev()
                .find(|l| l.starts_with("error:"))
                .or_else(|| t.lines().rev().find(|l| !l.trim().is_empty()))
                .map(|l| l.trim().to_string())
        })
        .unwrap_or_else(|| "no output".into())
}

/// A shared flag the sweep's SIGINT / SIGTERM set.
pub fn stop_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(signal, flag.clone());
    }
    flag
}
