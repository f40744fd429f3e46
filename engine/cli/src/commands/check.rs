//! `wbmpc check <file.rhai>`: compile, validate and dry-run a behaviour's stage timeline (exit 0, or 2 with
//! `file:line:col: message`); for the CI of behaviour repositories. `wbmpc doc`: the script API.
use crate::commands::model::load_robot;
use crate::commands::run::resolve_world;
use crate::paths;
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct CheckArgs {
    /// behaviour file(s) to check
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// world whose frames the behaviour uses (sim/worlds/NAME.toml or a path)
    #[arg(long, default_value = "door")]
    pub world: String,
    /// robot name or file
    #[arg(long, default_value = crate::commands::model::DEFAULT_ROBOT)]
    pub robot: String,
    /// extra folder of behaviour libraries (repeatable)
    #[arg(long = "lib-path")]
    pub lib_path: Vec<PathBuf>,
}

pub fn run(args: &CheckArgs) -> Result<()> {
    let model = load_robot(&args.robot)?;
    let world = resolve_world(&args.world)?;
    let ctx = paths::project()?.script_context(&model, &world, &args.lib_path);
    for f in &args.files {
        let report = wbmpc_behaviour::check_file(f, &ctx).map_err(|e| anyhow::anyhow!("{e}"))?;
        println!("{}: ok\n{report}", f.display());
    }
    Ok(())
}

pub fn doc() -> Result<()> {
    print!("{}", wbmpc_behaviour::api_reference());
    Ok(())
}
