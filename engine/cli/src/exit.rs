//! `wbmpc`'s exit codes, and which one an error is: the input was wrong (2), or the environment was
//! (3: a simulator that does not start or stops answering, a disk that refuses a write).
use wbmpc_runtime::RunError;
use wbmpc_sim::SimError;

/// the job succeeded (a run: the behaviour finished and every task check passed)
pub const SUCCESS: u8 = 0;
/// the job ran but failed (a run that ended without success, a failed door check)
pub const JOB_FAILED: u8 = 1;
/// bad input or usage: a flag, a file, a script (the message names it)
pub const BAD_INPUT: u8 = 2;
/// the environment failed: a simulator that fails to start or dies, I/O errors
pub const ENVIRONMENT: u8 = 3;
/// interrupted by SIGINT (Ctrl-C): 128 + 2
pub const INTERRUPTED_SIGINT: u8 = 130;
/// interrupted by SIGTERM: 128 + 15
pub const INTERRUPTED_SIGTERM: u8 = 143;

/// The `--help` footer: the codes above, for the user.
pub const HELP: &str = "Exit codes: 0 success; 1 the job failed (a run without success, a failed task check); \
2 bad input (a flag, file or script; the message names it); 3 environment (a simulator that fails to start \
or dies, I/O errors); 130 / 143 interrupted by SIGINT / SIGTERM (the robot braked, metrics.json written).";

/// An error that is the environment's, not the input's (exit 3).
#[derive(Debug)]
pub struct EnvironmentError(pub String);

impl std::fmt::Display for EnvironmentError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for EnvironmentError {}

/// A job stopped by a signal (exit 128 + its number): the run in progress braked and wrote its
/// metrics.json; what the job would have written after it (an experiment's report) is not there.
#[derive(Debug)]
pub struct Interrupted {
    pub signal: usize,
    pub what: String,
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} interrupted by {}",
            self.what,
            wbmpc_runtime::signal_name(self.signal)
        )
    }
}

impl std::error::Error for Interrupted {}

/// `what` failed with the I/O error `e`: an environment error (exit 3).
pub fn io_error(what: String, e: std::io::Error) -> anyhow::Error {
    EnvironmentError(format!("{what}: {e}")).into()
}

/// The exit code of a command that failed with `e`: 130 / 143 when a signal stopped it, 3 when any
/// cause in its chain is the environment's, otherwise 2.
pub fn code_of(e: &anyhow::Error) -> u8 {
    if let Some(i) = e.chain().find_map(|c| c.downcast_ref::<Interrupted>()) {
        return interrupted(i.signal);
    }
    for cause in e.chain() {
        let environment = cause.is::<EnvironmentError>()
            || matches!(
                cause.downcast_ref::<wbmpc_record::RecordError>(),
                Some(
                    wbmpc_record::RecordError::Write { .. } | wbmpc_record::RecordError::Thread(_)
                )
            )
            || cause
                .downcast_ref::<SimError>()
                .is_some_and(sim_environment)
            || matches!(cause.downcast_ref::<RunError>(), Some(RunError::Start(e)) if sim_environment(e));
        if environment {
            return ENVIRONMENT;
        }
    }
    BAD_INPUT
}

/// A simulator that did not start, died, hung or broke its protocol; a mismatch with the robot file
/// or a refused command is the input's.
fn sim_environment(e: &SimError) -> bool {
    matches!(
        e,
        SimError::Start(_)
            | SimError::Timeout { .. }
            | SimError::Crashed { .. }
            | SimError::Protocol(_)
    )
}

/// The exit code of a run interrupted by `signal` (128 + its number).
pub fn interrupted(signal: usize) -> u8 {
    match signal {
        15 => INTERRUPTED_SIGTERM,
        2 => INTERRUPTED_SIGINT,
        n => u8::try_from(128 + n).unwrap_or(INTERRUPTED_SIGINT),
    }
}

/// The exit code of a closed-loop run (`wbmpc run`, `wbmpc ros2`) that ended with `metrics`, `signal`
/// being the stop signal it received, if any: interrupted, success, the simulator or robot link
/// failing under it (`end_reason` "sim_error: ..."; the environment, 3), else failed.
pub fn of_run(metrics: &wbmpc_runtime::RunMetrics, signal: Option<usize>) -> u8 {
    match signal {
        Some(signal) if metrics.end_reason.starts_with("interrupted") => interrupted(signal),
        _ if metrics.success => SUCCESS,
        _ if metrics.end_reason.starts_with("sim_error") => ENVIRONMENT,
        _ => JOB_FAILED,
    }
}
