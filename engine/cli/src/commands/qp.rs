//! `wbmpc qp replay FILE...`: re-solve dumped QPs (from `wbmpc run --dump-qp DIR`) offline with a chosen
//! backend and compare with what the dump recorded.
use anyhow::Result;
use std::path::PathBuf;
use wbmpc_core::qp::dump::{replay, QpDump};
use wbmpc_runtime::QpSolver;

#[derive(clap::Subcommand, Debug)]
pub enum QpCommand {
    /// Re-solve dumped QPs and print status, time and the difference to the recorded solution
    Replay {
        /// QP dump files (JSON)
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// backend to solve with
        #[arg(long, default_value = "riccati", value_parser = crate::commands::run::parse_name::<QpSolver>)]
        qp: QpSolver,
    },
}

pub fn run(cmd: &QpCommand) -> Result<()> {
    match cmd {
        QpCommand::Replay { files, qp } => {
            let mut backend = qp.build()?;
            for f in files {
                let dump = QpDump::load(f)?;
                if let Err(e) = dump.qp.validate() {
                    println!("{}: invalid QP data: {e}", f.display());
                }
                let r = replay(&dump, backend.as_mut());
                let d = &dump.qp.dims;
                println!(
                    "{}: N = {}, nx = {}, nu = {}; recorded {} by {}; {} now: {} in {:.3} ms, {} iterations{}",
                    f.display(),
                    d.n,
                    d.nx,
                    d.nu,
                    dump.status.map_or("no status", |s| s.as_str()),
                    dump.backend.as_deref().unwrap_or("?"),
                    r.backend,
                    r.status,
                    r.solve_time_s * 1e3,
                    r.solution.iterations,
                    r.max_primal_diff.map_or(String::new(), |d| format!(", max |primal difference| {d:.2e}"))
                );
            }
            Ok(())
        }
    }
}
