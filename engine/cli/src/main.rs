//! `wbmpc`: whole-body MPC for mobile manipulators, driven by Rhai behaviours.
use clap::{Parser, Subcommand};
use std::process::ExitCode;
use wbmpc::{commands, exit};

#[derive(Parser, Debug)]
#[command(name = "wbmpc", version, about = "Whole-body MPC for mobile manipulators, driven by Rhai behaviours", long_about = None, after_help = wbmpc::exit::HELP)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Inspect a robot file: joints, limits, frames, and for a state the EE pose, Jacobian and manipulability
    Model(commands::model::ModelArgs),
    /// Benchmark the controller on the reference scenario (closed loop, kinematic simulator)
    Bench(commands::bench::BenchArgs),
    /// Run a behaviour closed loop on a simulator; writes metrics.json into the run folder
    #[command(after_help = wbmpc::exit::HELP)]
    Run(Box<commands::run::RunArgs>),
    /// Compile, validate and dry-run behaviour scripts (exit 0, or 2 with file:line:col)
    Check(commands::check::CheckArgs),
    /// Print the behaviour script API (every function, with an example)
    Doc,
    /// Work with dumped QPs (`wbmpc run --dump-qp DIR`)
    #[command(subcommand)]
    Qp(commands::qp::QpCommand),
    /// Many seeded runs of a behaviour (a local pool, or jobs.txt for GNU parallel / Slurm / Ray) with a summary
    Sweep(Box<wbmpc::sweep::SweepArgs>),
    /// Reproduce the paper's experiments (manipulability, transition, disturbance, door, all)
    Experiment(wbmpc::experiments::ExperimentArgs),
    /// Render a run's figures (EE/base tracking, W with stages, base speed, manipulability, solve times)
    Plot(commands::plot::PlotArgs),
    /// Print a recording's stage timeline, statuses and summary metrics (and re-render its figures)
    Replay(commands::replay::ReplayArgs),
    /// Run a behaviour on a robot reached over ROS 2 topics (no ROS install; docs/ros2.md)
    #[command(after_help = wbmpc::exit::HELP)]
    Ros2(Box<commands::ros2::Ros2Args>),
    /// Serve a simulator behind the ROS 2 topics of a ros2_control robot (for `wbmpc ros2`)
    #[command(name = "ros2-robot")]
    Ros2Robot(commands::ros2::Ros2RobotArgs),
}

/// `wbmpc doc | head`: a reader that closes stdout ends the output; it is not a crash. SIGPIPE stays
/// ignored (Rust's default), so a simulator child that dies is still reported through its pipe's error;
/// only the panic of `println!` on a closed stdout is turned into a quiet exit.
fn exit_quietly_when_stdout_closes() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let msg = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if msg.starts_with("failed printing to stdout") && msg.contains("Broken pipe") {
            std::process::exit(0);
        }
        default(info);
    }));
}

fn main() -> ExitCode {
    exit_quietly_when_stdout_closes();
    let cli = Cli::parse();
    // logs on stderr, level from RUST_LOG (default: warnings and errors, script `print` and the
    // run's own notes such as hot reloads; ros2-client warns that ROS_DISTRO is unset, which a node
    // without a ROS install always is, and RustDDS logs errors while a participant is torn down
    // normally: both quiet by default); colours only on a terminal
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
                tracing_subscriber::EnvFilter::new(
                    "warn,script=info,run=info,ros2_client=error,rustdds=off",
                )
            }),
        )
        .with_writer(wbmpc::recording::LogWriter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .init();
    let ok = |done: bool| {
        if done {
            exit::SUCCESS
        } else {
            exit::JOB_FAILED
        }
    };
    let result = match &cli.command {
        Command::Run(a) => commands::run::run(a),
        Command::Ros2(a) => commands::ros2::run(a),
        other => run_other(other).map(ok),
    };
    match result {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit::code_of(&e))
        }
    }
}

/// The commands whose outcome is done (true) or failed (false).
fn run_other(command: &Command) -> anyhow::Result<bool> {
    match command {
        Command::Model(a) => commands::model::run(a).map(|()| true),
        Command::Bench(a) => commands::bench::run(a).map(|()| true),
        Command::Run(a) => commands::run::run(a).map(|code| code == exit::SUCCESS),
        Command::Check(a) => commands::check::run(a).map(|()| true),
        Command::Doc => commands::check::doc().map(|()| true),
        Command::Experiment(a) => wbmpc::experiments::run(a),
        Command::Sweep(a) => wbmpc::sweep::run(a),
        Command::Qp(c) => commands::qp::run(c).map(|()| true),
        Command::Plot(a) => commands::plot::run(a).map(|()| true),
        Command::Replay(a) => commands::replay::run(a).map(|()| true),
        Command::Ros2(a) => commands::ros2::run(a).map(|code| code == exit::SUCCESS),
        Command::Ros2Robot(a) => commands::ros2::run_robot(a).map(|()| true),
    }
}
