//! `wbmpc run`: the CLI as a thin host of the runtime. Parse the arguments, build a `Session`, loop it on
//! a simulator (`wbmpc_runtime::run_to_end`), hand the records to the recorder, write `metrics.json`.
use crate::commands::model::load_robot;
use crate::exit::io_error;
use crate::paths;
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use wbmpc_behaviour::{BehaviourEngine, PlanWatcher, SwapMode};
use wbmpc_core::model::RobotModel;
use wbmpc_core::world::World;
use wbmpc_runtime::{
    ControllerKind, ParamSource, PlanSource, Push, QpSolver, ReachTarget, RunOptions, RunOutcome,
    Session, SessionSettings, StopRequest, TickRecord,
};
use wbmpc_sim::{KinematicSim, SimBackend};

/// `wbmpc run` prints a progress line every this many seconds of simulated time (and at each stage start)
const PROGRESS_EVERY_S: f64 = 10.0;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SimChoice {
    /// the engine's own kinematic model, integrated exactly (no physics, no Python; world objects
    /// such as a door stay where the world file puts them, and no contacts are reported)
    Kinematic,
    /// pybullet in a child process (1 kHz physics, joint controllers inside the sim)
    Pybullet,
}

/// A name parsed by its type's `FromStr` (the runtime's `QpSolver`, `ControllerKind`), for clap.
pub fn parse_name<T: std::str::FromStr<Err = String>>(s: &str) -> Result<T, String> {
    s.parse()
}

#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct RunArgs {
    /// behaviour: `reach` (built in: EE to --target) or a .rhai file
    #[arg(default_value = "reach")]
    pub behaviour: String,
    /// simulator backend
    #[arg(long, value_enum, default_value_t = SimChoice::Kinematic)]
    pub sim: SimChoice,
    /// world name (sim/worlds/NAME.toml) or path to a world .toml
    #[arg(long, default_value = "empty")]
    pub world: String,
    /// robot name or file
    #[arg(long, default_value = crate::commands::model::DEFAULT_ROBOT)]
    pub robot: String,
    /// controller: wbmpc (the whole-body MPC) or ik-wbc (the IK-based WBC baseline)
    #[arg(long, default_value = "wbmpc", value_parser = parse_name::<ControllerKind>)]
    pub controller: ControllerKind,
    /// QP solver of the MPC: riccati (default), riccati-full or clarabel
    #[arg(long, default_value = "riccati", value_parser = parse_name::<QpSolver>)]
    pub qp: QpSolver,
    /// QP iteration budget per tick (1-1000); default: the solver's own (50 for riccati: not binding; 8 bounds the p99 tick, docs/qp_budget.md). A solve out
    /// of budget is applied when its iterate is good enough, else the plan is held
    #[arg(long, value_name = "N")]
    pub qp_max_iterations: Option<usize>,
    /// --controller ik-wbc: task gain k, 1/s (desired task rate = k * task error); default: the
    /// baseline's own (IkWbcSettings::task_gain)
    #[arg(long, value_name = "PER_S", allow_hyphen_values = true)]
    pub ik_gain: Option<f64>,
    /// run folder (default runs/<behaviour>-<unix time> under the project root)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// built-in reach: EE position target x,y,z in m (world frame)
    #[arg(long, default_value = "1.0,0.4,0.8", allow_hyphen_values = true)]
    pub target: String,
    /// base start pose x,y,theta (m, m, rad); default: the world's robot_start
    #[arg(long, allow_hyphen_values = true)]
    pub start: Option<String>,
    /// built-in reach: come back to the start EE pose afterwards
    #[arg(long)]
    pub and_back: bool,
    /// built-in reach: weight of the manipulability term 1/m(q) (0 = off)
    #[arg(long, default_value_t = 0.01, allow_hyphen_values = true)]
    pub manipulability_weight: f64,
    /// built-in reach: seconds per leg
    #[arg(long, default_value_t = 8.0, allow_hyphen_values = true)]
    pub reach_s: f64,
    /// built-in reach: speed of the EE reference along the straight line from the start EE position to
    /// the target (and back), m/s; 0 = the reference is a step to the target
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub reach_speed: f64,
    /// stop after this much simulated time, s
    #[arg(long, default_value_t = 60.0, allow_hyphen_values = true)]
    pub max_duration_s: f64,
    /// MPC horizon N (knots, dt = 0.1 s; 1-300: 30 s of preview, beyond which the QP's memory and
    /// solve time grow without a better plan)
    #[arg(long, default_value_t = 20)]
    pub horizon: usize,
    /// pace the run to wall-clock time (the default with --watch)
    #[arg(long)]
    pub realtime: bool,
    /// with --watch: run as fast as the machine can instead of in real time
    #[arg(long, requires = "watch", conflicts_with = "realtime")]
    pub fast: bool,
    /// external push t_s,link,fx_n,fy_n,fz_n,duration_s (pybullet; repeatable), e.g. 5,base_link,0,60,0,0.5
    #[arg(long, allow_hyphen_values = true)]
    pub push: Vec<Push>,
    /// dump every failed QP (and with --dump-qp-every N every N-th tick's) as JSON into this folder
    #[arg(long)]
    pub dump_qp: Option<PathBuf>,
    /// with --dump-qp: also dump every N-th tick's QP
    #[arg(long)]
    pub dump_qp_every: Option<usize>,
    /// watch the behaviour file and its imports; recompile and swap in the new plan on every save
    /// (paced in real time, so that there is time to edit; --fast runs faster)
    #[arg(long)]
    pub watch: bool,
    /// with --watch: swap an edited plan in immediately instead of at the next stage boundary
    #[arg(long)]
    pub swap_now: bool,
    /// extra folder of behaviour libraries (repeatable; searched before WBMPC_BEHAVIOUR_PATH and stdlib/)
    #[arg(long = "lib-path")]
    pub lib_path: Vec<PathBuf>,
    /// open the pybullet GUI (needs a display)
    #[arg(long)]
    pub gui: bool,
    /// record the run into this MCAP file (default: run.mcap in the run folder; open it in Foxglove)
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// do not record the run
    #[arg(long, conflicts_with = "record")]
    pub no_record: bool,
    /// serve the run live to Foxglove (open connection > Foxglove WebSocket > ws://127.0.0.1:PORT) while
    /// it goes: the recording's channels over the Foxglove WebSocket protocol on 127.0.0.1 (default port
    /// 8765, 0: any free port); add --realtime to watch a kinematic run at real speed
    #[arg(long, value_name = "PORT", num_args = 0..=1, default_missing_value = "8765")]
    pub live: Option<u16>,
    /// save a chase-camera GIF of the run as run.gif in the run folder (needs --sim pybullet)
    #[arg(long)]
    pub video: bool,
    /// --video frames per second of simulated time (1-50)
    #[arg(long, default_value_t = 10.0, allow_hyphen_values = true)]
    pub video_fps: f64,
    /// perturb the world by its `[perturb]` table with this seed: the same seed gives the same
    /// world on any machine (the perturbed copy is the run folder's world.toml; the draws go to metrics.json)
    #[arg(long)]
    pub seed: Option<u64>,
    /// replace a top-level constant of the behaviour file for this run, e.g. --set CENTRE_W=0.05
    /// (repeatable; the value takes the constant's type)
    #[arg(long = "set", value_name = "NAME=VALUE", value_parser = parse_set)]
    pub set: Vec<(String, String)>,
}

/// `NAME=VALUE` of `--set`: NAME an identifier, VALUE not empty.
pub fn parse_set(s: &str) -> Result<(String, String), String> {
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("'{s}' is not NAME=VALUE"))?;
    let (name, value) = (name.trim(), value.trim());
    let ident = name
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !ident {
        return Err(format!(
            "'{name}' is not a constant name (letters, digits, '_')"
        ));
    }
    if value.is_empty() {
        return Err(format!("--set {name}= needs a value"));
    }
    Ok((name.to_string(), value.to_string()))
}

impl RunArgs {
    /// Whether the run is paced to wall-clock time: --realtime, or --watch without --fast.
    pub fn paced(&self) -> bool {
        self.realtime || (self.watch && !self.fast)
    }
}

/// The command line's defaults (`wbmpc run` with no options), for hosts that build the arguments in
/// code (the experiments); a test keeps them equal to clap's.
impl Default for RunArgs {
    fn default() -> Self {
        RunArgs {
            behaviour: "reach".into(),
            sim: SimChoice::Kinematic,
            world: "empty".into(),
            robot: crate::commands::model::DEFAULT_ROBOT.into(),
            controller: ControllerKind::Wbmpc,
            qp: QpSolver::Riccati,
            qp_max_iterations: None,
            ik_gain: None,
            out: None,
            target: "1.0,0.4,0.8".into(),
            start: None,
            and_back: false,
            manipulability_weight: 0.01,
            reach_s: 8.0,
            reach_speed: 0.0,
            max_duration_s: 60.0,
            horizon: 20,
            realtime: false,
            fast: false,
            push: Vec::new(),
            dump_qp: None,
            dump_qp_every: None,
            watch: false,
            swap_now: false,
            lib_path: Vec::new(),
            gui: false,
            record: None,
            no_record: false,
            live: None,
            video: false,
            video_fps: 10.0,
            seed: None,
            set: Vec::new(),
        }
    }
}

impl RunArgs {
    /// The `wbmpc run` arguments that give these `RunArgs` back (every option that differs from its
    /// default), for command lines that others run (`wbmpc sweep`'s jobs.txt); a test parses them back.
    pub fn to_command_line(&self) -> Vec<String> {
        let d = RunArgs::default();
        let mut v = vec![self.behaviour.clone()];
        let mut opt = |flag: &str, value: String| {
            v.push(format!("--{flag}"));
            v.push(value);
        };
        if self.sim != d.sim {
            opt("sim", "pybullet".into());
        }
        if self.world != d.world {
            opt("world", self.world.clone());
        }
        if self.robot != d.robot {
            opt("robot", self.robot.clone());
        }
        if self.controller != d.controller {
            opt("controller", self.controller.as_str().into());
        }
        if self.qp != d.qp {
            opt("qp", self.qp.as_str().into());
        }
        if let Some(n) = self.qp_max_iterations {
            opt("qp-max-iterations", n.to_string());
        }
        if let Some(k) = self.ik_gain {
            opt("ik-gain", k.to_string());
        }
        if let Some(port) = self.live {
            opt("live", port.to_string());
        }
        if let Some(o) = &self.out {
            opt("out", o.display().to_string());
        }
        if self.target != d.target {
            opt("target", self.target.clone());
        }
        if let Some(s) = &self.start {
            opt("start", s.clone());
        }
        if self.manipulability_weight != d.manipulability_weight {
            opt(
                "manipulability-weight",
                self.manipulability_weight.to_string(),
            );
        }
        if self.reach_s != d.reach_s {
            opt("reach-s", self.reach_s.to_string());
        }
        if self.reach_speed != d.reach_speed {
            opt("reach-speed", self.reach_speed.to_string());
        }
        if self.max_duration_s != d.max_duration_s {
            opt("max-duration-s", self.max_duration_s.to_string());
        }
        if self.horizon != d.horizon {
            opt("horizon", self.horizon.to_string());
        }
        for p in &self.push {
            let [fx, fy, fz] = p.force_n;
            opt(
                "push",
                format!("{},{},{fx},{fy},{fz},{}", p.t_s, p.link, p.duration_s),
            );
        }
        if let Some(q) = &self.dump_qp {
            opt("dump-qp", q.display().to_string());
        }
        if let Some(n) = self.dump_qp_every {
            opt("dump-qp-every", n.to_string());
        }
        for l in &self.lib_path {
            opt("lib-path", l.display().to_string());
        }
        if let Some(r) = &self.record {
            opt("record", r.display().to_string());
        }
        if self.video_fps != d.video_fps {
            opt("video-fps", self.video_fps.to_string());
        }
        if let Some(s) = self.seed {
            opt("seed", s.to_string());
        }
        for (name, value) in &self.set {
            opt("set", format!("{name}={value}"));
        }
        for (on, flag) in [
            (self.and_back, "--and-back"),
            (self.realtime, "--realtime"),
            (self.watch, "--watch"),
            (self.fast, "--fast"),
            (self.swap_now, "--swap-now"),
            (self.gui, "--gui"),
            (self.no_record, "--no-record"),
            (self.video, "--video"),
        ] {
            if on {
                v.push(flag.into());
            }
        }
        v
    }
}

pub fn resolve_world(name_or_path: &str) -> Result<World> {
    Ok(paths::project()?.world(name_or_path)?)
}

fn parse_xyz(s: &str) -> Result<[f64; 3]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("'{s}' is not three comma-separated numbers"))?;
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        bail!("'{s}' must be three finite comma-separated numbers");
    }
    Ok([v[0], v[1], v[2]])
}

pub fn make_sim(
    args: &RunArgs,
    model: &Arc<RobotModel>,
    world: &World,
) -> Result<Box<dyn SimBackend>> {
    Ok(match args.sim {
        SimChoice::Kinematic => {
            let mut s = KinematicSim::new(model.clone(), 10);
            // world joints stay where the world file starts them; the door handle can be held
            s.set_world(world);
            Box::new(s)
        }
        SimChoice::Pybullet => {
            let root = paths::project_root()?;
            let config = wbmpc_sim::pybullet::PybulletConfig::new(root.join("sim"), &world.path)
                .gui(args.gui)
                .realtime(args.paced());
            Box::new(wbmpc_sim::pybullet::PybulletSim::start(
                model.clone(),
                &config,
            )?)
        }
    })
}

/// The parameter source of `args.behaviour`: the built-in reach, or a compiled .rhai plan (watched for
/// edits with --watch).
pub fn make_source(
    args: &RunArgs,
    model: &RobotModel,
    world: &World,
) -> Result<Box<dyn ParamSource>> {
    if args.behaviour == "reach" {
        if !args.set.is_empty() {
            bail!("--set replaces constants of a .rhai behaviour; the built-in reach has none (use its flags)");
        }
        if !(args.manipulability_weight.is_finite() && args.manipulability_weight >= 0.0) {
            bail!(
                "--manipulability-weight {} must be finite and >= 0",
                args.manipulability_weight
            );
        }
        if !(args.reach_speed.is_finite() && args.reach_speed >= 0.0) {
            bail!("--reach-speed {} must be finite and >= 0", args.reach_speed);
        }
        if !(args.reach_s.is_finite() && args.reach_s > 0.0) {
            bail!("--reach-s {} must be finite and > 0", args.reach_s);
        }
        return Ok(Box::new(ReachTarget::new(
            parse_xyz(&args.target).context("--target")?,
            args.and_back,
            args.reach_s,
            args.reach_speed,
            args.manipulability_weight,
        )));
    }
    let path = Path::new(&args.behaviour);
    if path.extension().is_none_or(|e| e != "rhai") {
        bail!(
            "behaviour '{}' is neither the built-in `reach` nor a .rhai file",
            args.behaviour
        );
    }
    if !path.exists() {
        bail!("behaviour file {} does not exist", path.display());
    }
    let ctx = paths::project()?
        .script_context(model, world, &args.lib_path)
        .with_constants(args.set.iter().cloned().collect());
    let engine = BehaviourEngine::new(ctx);
    let plan = engine
        .compile_file(path)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    if !args.watch {
        return Ok(Box::new(PlanSource::new(plan)));
    }
    let (watcher, events) =
        PlanWatcher::start(engine, &plan).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mode = if args.swap_now {
        SwapMode::Immediately
    } else {
        SwapMode::AtStageBoundary
    };
    let list = |paths: &[PathBuf]| {
        paths
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    eprintln!(
        "[watch] watching {} (folders {}); each save recompiles, the new plan takes over {}; {}",
        list(watcher.files()),
        list(watcher.folders()),
        if args.swap_now {
            "at once"
        } else {
            "at the next stage boundary"
        },
        if args.paced() {
            "running in real time (--fast for faster)"
        } else {
            "running faster than real time (--fast)"
        }
    );
    Ok(Box::new(PlanSource::new(plan).watch(watcher, events, mode)))
}

/// The session `args` describe, starting where the world (or --start) puts the robot.
pub fn make_session(args: &RunArgs, model: &Arc<RobotModel>, world: &World) -> Result<Session> {
    if args.ik_gain.is_some() && args.controller != ControllerKind::IkWbc {
        bail!("--ik-gain is the IK-WBC baseline's task gain: use it with --controller ik-wbc");
    }
    let source = make_source(args, model, world)?;
    let settings = SessionSettings {
        controller: args.controller,
        qp: args.qp,
        qp_max_iterations: args.qp_max_iterations,
        horizon: args.horizon,
        ik_gain: args.ik_gain,
        ..SessionSettings::default()
    };
    let mut session = Session::with_source(
        model.clone(),
        wbmpc_runtime::CollisionWorld::of_world(world),
        source,
        settings,
    )?;
    session.set_start_from(world);
    if let Some(start) = &args.start {
        let v = parse_xyz(start).with_context(|| "--start must be x,y,theta".to_string())?;
        session.set_start_pose(v[0], v[1], v[2]);
    }
    Ok(session)
}

/// Every numeric flag of `wbmpc run` within its range, checked before anything starts; the message
/// names the flag. (The built-in reach's own flags are checked where the reach is built.)
pub fn check_numeric_flags(args: &RunArgs) -> Result<()> {
    let d = args.max_duration_s;
    if !(d.is_finite() && d > 0.0) {
        bail!("--max-duration-s {d} must be a finite number of seconds > 0");
    }
    let max_horizon = wbmpc_runtime::settings::MAX_HORIZON;
    if args.horizon == 0 || args.horizon > max_horizon {
        bail!(
            "--horizon {} must be within 1..={max_horizon} knots (at 0.1 s per knot, 30 s of preview; a longer \
             horizon costs memory and solve time linearly without improving a plan)",
            args.horizon
        );
    }
    if let Some(k) = args.ik_gain {
        if !(k.is_finite() && k > 0.0) {
            bail!("--ik-gain {k} must be a finite gain > 0 (1/s)");
        }
    }
    if args.dump_qp_every == Some(0) {
        bail!("--dump-qp-every 0 must be a whole number of ticks >= 1");
    }
    if args.dump_qp_every.is_some() && args.dump_qp.is_none() {
        bail!("--dump-qp-every needs --dump-qp DIR");
    }
    let fps = args.video_fps;
    if !(fps.is_finite() && (1.0..=50.0).contains(&fps)) {
        bail!("--video-fps {fps} must be within 1..=50 frames per second of simulated time");
    }
    Ok(())
}

/// The run folder: `--out`, or runs/<behaviour>-<unix time>; created and checked writable (a probe
/// file written and removed) before the run starts, so a bad folder costs no run.
pub fn prepare_out_dir(args: &RunArgs) -> Result<PathBuf> {
    let out_dir = match &args.out {
        Some(d) => d.clone(),
        None => {
            let stamp = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0);
            let name = Path::new(&args.behaviour)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "run".into());
            paths::project_root()?
                .join("runs")
                .join(format!("{name}-{stamp}"))
        }
    };
    let flag = if args.out.is_some() { "--out " } else { "" };
    std::fs::create_dir_all(&out_dir).map_err(|e| {
        io_error(
            format!("cannot create the run folder {flag}{}", out_dir.display()),
            e,
        )
    })?;
    if out_dir.join("metrics.json").is_file() {
        tracing::warn!(
            "the run folder {flag}{} already holds a run: its metrics.json and recording are \
             replaced, files this run does not write stay",
            out_dir.display()
        );
    }
    let probe = out_dir.join(".wbmpc-write-test");
    std::fs::write(&probe, b"probe")
        .and_then(|()| std::fs::remove_file(&probe))
        .map_err(|e| {
            io_error(
                format!(
                    "the run folder {flag}{} is not writable (metrics.json goes there)",
                    out_dir.display()
                ),
                e,
            )
        })?;
    Ok(out_dir)
}

/// `world` perturbed by its `[perturb]` table with `seed`, written to `dir/world.toml`; a world
/// without the table is an error (a seed that changes nothing is a mistake worth naming).
fn perturb_world(
    world: &World,
    seed: u64,
    dir: &Path,
) -> Result<(World, Option<wbmpc_core::world::Perturbation>)> {
    if world.perturb.is_empty() {
        bail!(
            "--seed {seed}: world '{}' ({}) has no [perturb] table, so a seed changes nothing (sim/worlds/door.toml has an example)",
            world.name,
            world.path.display()
        );
    }
    let draw = world.perturb.draw_seed(seed);
    let (perturbed, record) = world.perturbed(&draw, &dir.join("world.toml"))?;
    Ok((perturbed, Some(record)))
}

/// Write `bytes` to `path` atomically: a temporary file beside it, then a rename, so a failed write
/// leaves the previous file (or none), never a truncated one.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "file".into());
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let written = std::fs::write(&tmp, bytes).and_then(|()| std::fs::rename(&tmp, path));
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written.map_err(|e| io_error(format!("cannot write {}", path.display()), e))
}

/// Build everything from the arguments and run; returns the outcome and the run folder.
pub fn run_with(args: &RunArgs) -> Result<(RunOutcome, PathBuf)> {
    run_until(args, None, true)
}

/// `run_with`, ended early through the safe stop when `stop` is requested (the signal handlers of
/// `wbmpc run`). metrics.json is written first, then the recording is finished: a recorder that fails
/// (a full disk) costs the MCAP, never the metrics. `keep_records`: the outcome holds every tick's
/// record (`RunOptions::keep_records`; off for long runs: the MCAP has them).
pub fn run_until(
    args: &RunArgs,
    stop: Option<StopRequest>,
    keep_records: bool,
) -> Result<(RunOutcome, PathBuf)> {
    check_numeric_flags(args)?;
    let model = Arc::new(load_robot(&args.robot)?);
    let nominal = resolve_world(&args.world)?;
    // a seeded run needs its folder first: the perturbed world is written there for the simulator
    let early_dir = args.seed.map(|_| prepare_out_dir(args)).transpose()?;
    let (world, perturbation) = match args.seed {
        Some(seed) => perturb_world(
            &nominal,
            seed,
            early_dir.as_deref().unwrap_or(Path::new(".")),
        )?,
        None => (nominal.clone(), None),
    };
    let mut session = make_session(args, &model, &world)?;
    if let (Some(start), Some(_)) = (&args.start, &perturbation) {
        // --start is the nominal start: the drawn robot_start offsets apply around it
        let v = parse_xyz(start).with_context(|| "--start must be x,y,theta".to_string())?;
        let (d, n) = (&world.robot_start, &nominal.robot_start);
        session.set_start_pose(
            v[0] + d.xy_m.x - n.xy_m.x,
            v[1] + d.xy_m.y - n.xy_m.y,
            v[2] + d.yaw_rad - n.yaw_rad,
        );
    }
    let out_dir = match early_dir {
        Some(d) => d,
        None => prepare_out_dir(args)?,
    };
    let video = args
        .video
        .then(|| wbmpc_record::video::VideoSink::new(args.video_fps));
    let sim = match &video {
        Some(sink) => crate::recording::video_sim(args, &model, &world, sink)?,
        None => make_sim(args, &model, &world)?,
    };
    run_on(
        args,
        &model,
        &world,
        perturbation,
        session,
        &out_dir,
        sim,
        video,
        stop,
        keep_records,
        &mut |_| {},
    )
}

/// Run `session` on the robot `sim` into the run folder `out_dir` (recording, metrics.json) as `wbmpc run`
/// does; for hosts that bring their own robot (`wbmpc ros2`). `perturbation`: what `--seed` drew for
/// `world` (recorded in metrics.json); `video`: the sink `sim` feeds (--video);
/// `tick_hook` sees every record first (the ROS 2 node's telemetry).
#[allow(clippy::too_many_arguments)]
pub fn run_on(
    args: &RunArgs,
    model: &Arc<RobotModel>,
    world: &World,
    perturbation: Option<wbmpc_core::world::Perturbation>,
    mut session: Session,
    out_dir: &Path,
    mut sim: Box<dyn SimBackend + '_>,
    video: Option<wbmpc_record::video::VideoSink>,
    stop: Option<StopRequest>,
    keep_records: bool,
    tick_hook: &mut dyn FnMut(&TickRecord),
) -> Result<(RunOutcome, PathBuf)> {
    let out_dir = out_dir.to_path_buf();
    let record_info = run_info(&session, world, sim.name());
    let mut recording = crate::recording::RunRecording::start(
        crate::recording::record_path(args, &out_dir).as_deref(),
        model.clone(),
        world,
        record_info,
        args.max_duration_s,
        wbmpc_record::RecorderOptions {
            live: args.live,
            mesh_search: crate::recording::mesh_search(),
            ..Default::default()
        },
    )?;
    if let Some(sink) = &video {
        // the GIF, and the same frames as PNG on the recording's /camera/chase
        sink.start(&out_dir.join("run.gif"), recording.image_sink())?;
    }
    // progress on stderr: each stage as it starts, and every 10 s of simulated time
    // (a source without stages reports "": nothing to print for it)
    let (mut last_stage, mut next_progress_s) = (String::new(), PROGRESS_EVERY_S);
    let mut on_tick = |s: &TickRecord| {
        tick_hook(s);
        let at_mark = s.t + 1e-9 >= next_progress_s;
        if s.stage != last_stage {
            eprintln!("[run] t = {:6.2} s: stage '{}'", s.t, s.stage);
            last_stage.clone_from(&s.stage);
        } else if at_mark {
            eprintln!("[run] t = {:6.2} s", s.t);
        }
        if at_mark && s.t.is_finite() {
            next_progress_s =
                ((s.t + 1e-9) / PROGRESS_EVERY_S).floor() * PROGRESS_EVERY_S + PROGRESS_EVERY_S;
        }
        // target "run": shown from info up by default (hot reloads, pushes)
        for d in &s.diagnostics {
            match d.level {
                wbmpc_runtime::Level::Error => tracing::error!(target: "run", "{d}"),
                wbmpc_runtime::Level::Warning => tracing::warn!(target: "run", "{d}"),
                wbmpc_runtime::Level::Info => tracing::info!(target: "run", "{d}"),
                wbmpc_runtime::Level::Debug => tracing::debug!(target: "run", "{d}"),
            }
        }
        recording.on_tick(s)
    };
    let options = RunOptions {
        max_duration_s: args.max_duration_s,
        // pybullet paces itself in real time
        realtime: args.paced() && args.sim == SimChoice::Kinematic,
        pushes: args.push.clone(),
        dump_qp: args.dump_qp.clone().map(|d| (d, args.dump_qp_every)),
        world: Some(world.clone()),
        stop,
        keep_records,
    };
    let run = wbmpc_runtime::run_to_end(&mut session, sim.as_mut(), options, &mut on_tick);
    drop(sim); // reaps the simulator; the camera wrapper holds the video's last frames
    let mut outcome = match run {
        Ok(o) => o,
        Err(e) => {
            // nothing ran: close the recording quietly (it holds no ticks) and report the cause
            drop(recording);
            return Err(e.into());
        }
    };
    outcome.metrics.perturbation = perturbation;
    outcome.metrics.constants = args.set.iter().cloned().collect();
    // the metrics first, whatever happens to the recorders below
    let metrics_path = out_dir.join("metrics.json");
    write_atomically(
        &metrics_path,
        serde_json::to_string_pretty(&outcome.metrics)?.as_bytes(),
    )?;
    let mut record = serde_json::Map::new();
    let mut lost = Vec::new();
    // the video first: its encoder still hands frames to the recording
    if let Some(sink) = &video {
        match sink.finish() {
            Ok(stats) => {
                record.insert("video".into(), serde_json::to_value(stats)?);
            }
            Err(e) => lost.push(format!("the video was lost: {e}")),
        }
    }
    let mcap_path = crate::recording::record_path(args, &out_dir);
    match recording.finish(&outcome.metrics) {
        Ok(Some(stats)) => {
            if stats.ticks_dropped > 0 {
                outcome.metrics.diagnostics.push(format!(
                    "recorder dropped {} of {} ticks (logging thread too slow)",
                    stats.ticks_dropped, stats.ticks_offered
                ));
            }
            record.insert("mcap".into(), serde_json::to_value(&stats)?);
        }
        Ok(None) => {}
        Err(e) => lost.push(format!(
            "the recording {} is incomplete or missing (its summary and index at least; metrics.json is complete): {e}",
            mcap_path.as_deref().map_or("?".into(), |p| p.display().to_string())
        )),
    }
    for l in &lost {
        tracing::warn!("{l}");
    }
    outcome.metrics.diagnostics.extend(lost);
    outcome.metrics.recording = (!record.is_empty()).then_some(serde_json::Value::Object(record));
    write_atomically(
        &metrics_path,
        serde_json::to_string_pretty(&outcome.metrics)?.as_bytes(),
    )?;
    Ok((outcome, out_dir))
}

/// SIGINT and SIGTERM set `StopRequest` (the loop brakes the robot and ends the run cleanly); a
/// second one while the first is handled exits at once with 130 / 143 (the recorder's chunks on disk
/// keep all but the last half second of the MCAP readable by a streaming reader).
pub fn stop_on_signals() -> Result<StopRequest> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    use std::sync::atomic::AtomicBool;
    let stop = StopRequest::new();
    let pending = Arc::new(AtomicBool::new(false));
    for (signal, code) in [
        (SIGINT, crate::exit::INTERRUPTED_SIGINT),
        (SIGTERM, crate::exit::INTERRUPTED_SIGTERM),
    ] {
        // handlers run in this order: exit if one is pending already, then mark this one
        signal_hook::flag::register_conditional_shutdown(signal, i32::from(code), pending.clone())
            .context("cannot install the signal handlers")?;
        signal_hook::flag::register(signal, pending.clone())
            .context("cannot install the signal handlers")?;
        signal_hook::flag::register_usize(signal, stop.flag().clone(), signal as usize)
            .context("cannot install the signal handlers")?;
    }
    Ok(stop)
}

/// What a recording of `session` in `world` on the `sim` backend says the run is.
pub fn run_info(session: &Session, world: &World, sim: &str) -> wbmpc_record::RunInfo {
    let model = session.model();
    wbmpc_record::RunInfo {
        robot: model.name().to_string(),
        behaviour: session.behaviour_name(),
        sim: sim.to_string(),
        world: world.name.clone(),
        tick_s: session.tick_s(),
        knot_dt_s: session.knot_dt_s(),
        n_knots: session.n_knots(),
        state_names: model.state_names(),
        control_names: model.control_names(),
        task_names: session.task_names().to_vec(),
    }
}

/// The lines `wbmpc run` prints at the end of a run: the outcome, errors and timings, the door's check,
/// the first notes, the recordings and the run folder.
pub fn print_outcome(m: &wbmpc_runtime::RunMetrics, out_dir: &Path) {
    println!(
        "{} on {} ({} sim, world '{}'): {} after {:.2} s sim time ({} ticks, {:.1}x real time, end: {})",
        m.behaviour,
        m.controller,
        m.sim,
        m.world,
        if m.success { "success" } else { "FAILED" },
        m.duration_s,
        m.ticks,
        m.realtime_factor,
        m.end_reason
    );
    println!("  {}", summary_figures(m));
    if let Some(d) = &m.door {
        println!(
            "  door: {} (far side {}, closed after {}, unintended contacts {}, joint limits ok {}, within time {})",
            if d.success { "success" } else { "FAILED" },
            d.far_side,
            d.closed_after,
            d.unintended_contacts.len(),
            d.joint_limits_ok,
            d.within_time
        );
    }
    const NOTES_SHOWN: usize = 5;
    for d in m.diagnostics.iter().take(NOTES_SHOWN) {
        println!("  note: {d}");
    }
    if m.diagnostics.len() > NOTES_SHOWN {
        println!(
            "  ({} more notes in metrics.json's diagnostics)",
            m.diagnostics.len() - NOTES_SHOWN
        );
    }
    if let Some(r) = &m.recording {
        for (what, s) in r.as_object().into_iter().flatten() {
            println!(
                "  {what}: {} ({} bytes{})",
                s["path"].as_str().unwrap_or("?"),
                s["bytes"],
                match what.as_str() {
                    "mcap" => format!(
                        ", {} ticks, {} dropped",
                        s["ticks_recorded"], s["ticks_dropped"]
                    ),
                    _ => format!(", {} frames", s["frames"]),
                }
            );
        }
    }
    println!("run folder: {}", out_dir.display());
}

/// `wbmpc run`: its exit code (`crate::exit::of_run`): 0 success, 1 failed, 3 the simulator failed,
/// 130 / 143 interrupted.
pub fn run(args: &RunArgs) -> Result<u8> {
    let stop = stop_on_signals()?;
    let (outcome, out_dir) = run_until(args, Some(stop.clone()), false)?;
    print_outcome(&outcome.metrics, &out_dir);
    Ok(crate::exit::of_run(&outcome.metrics, stop.requested()))
}

/// The summary line's figures: only those the run has (no EE task: no EE error; a run without a
/// solve: no solve times), a max and its final with the same decimals.
fn summary_figures(m: &wbmpc_runtime::RunMetrics) -> String {
    let mut parts = Vec::new();
    let ee = &m.ee_position_error_m;
    if ee.r#final.is_finite() && ee.max.is_finite() {
        parts.push(format!(
            "EE error final {:.4} m (max {:.4} m)",
            ee.r#final, ee.max
        ));
    }
    let base: Vec<f64> = m
        .stages
        .iter()
        .filter_map(|s| s.base_position_error_m.as_ref().map(|e| e.max))
        .filter(|v| v.is_finite())
        .collect();
    if let Some(max) = base.iter().copied().reduce(f64::max) {
        parts.push(format!("base error max {max:.4} m"));
    }
    let mm = &m.manipulability;
    if [mm.min, mm.mean, mm.r#final].iter().all(|v| v.is_finite()) {
        parts.push(format!(
            "manipulability min/mean/final {:.4}/{:.4}/{:.4}",
            mm.min, mm.mean, mm.r#final
        ));
    }
    if m.solve_ms.median.is_finite() && m.solve_ms.p95.is_finite() {
        parts.push(format!(
            "solve median {:.2} ms p95 {:.2} ms",
            m.solve_ms.median, m.solve_ms.p95
        ));
    }
    parts.push(format!("solver failures {}", m.solver_failures));
    if m.collision_clearance_min_m.is_finite() {
        parts.push(format!(
            "collision clearance min {:.4} m ({})",
            m.collision_clearance_min_m, m.collision_clearance_min_pair
        ));
    }
    // a door run's contacts are judged by its door check (its own line)
    if m.unintended_contacts > 0 && m.door.is_none() {
        parts.push(format!("unintended contacts {}", m.unintended_contacts));
    }
    parts.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Wrapper {
        #[command(flatten)]
        args: RunArgs,
    }

    #[test]
    fn a_command_line_parses_back_to_its_run_args() {
        let args = RunArgs {
            behaviour: "/x/door.rhai".into(),
            sim: SimChoice::Pybullet,
            world: "door".into(),
            robot: "panda-omni".into(),
            controller: ControllerKind::IkWbc,
            qp: QpSolver::Clarabel,
            qp_max_iterations: Some(12),
            ik_gain: Some(1.5),
            live: Some(0),
            out: Some("/tmp/r 1".into()),
            target: "1,2,3".into(),
            start: Some("-0.1,0.2,0.3".into()),
            and_back: true,
            manipulability_weight: 0.1,
            reach_s: 3.0,
            reach_speed: 0.3,
            max_duration_s: 12.5,
            horizon: 30,
            realtime: false,
            fast: true,
            push: vec!["5,base_link,0,60.5,-1,0.5".parse().unwrap()],
            dump_qp: Some("/tmp/qp".into()),
            dump_qp_every: Some(3),
            watch: true,
            swap_now: true,
            lib_path: vec!["/lib".into()],
            gui: true,
            record: Some("/tmp/a.mcap".into()),
            no_record: false,
            video: true,
            video_fps: 20.0,
            seed: Some(7),
            set: vec![("A".into(), "1".into()), ("B".into(), "x y".into())],
        };
        let mut argv = vec!["run".to_string()];
        argv.extend(args.to_command_line());
        assert_eq!(Wrapper::try_parse_from(&argv).unwrap().args, args);
        let d = RunArgs::default();
        assert_eq!(d.to_command_line(), ["reach"]);
    }

    #[test]
    fn set_takes_a_name_and_a_value() {
        assert_eq!(parse_set(" W = 0.5 "), Ok(("W".into(), "0.5".into())));
        assert!(parse_set("W").unwrap_err().contains("NAME=VALUE"));
        assert!(parse_set("1W=2")
            .unwrap_err()
            .contains("not a constant name"));
        assert!(parse_set("W=").unwrap_err().contains("needs a value"));
    }

    #[test]
    fn default_run_args_are_the_command_lines_defaults() {
        let parsed = Wrapper::try_parse_from(["run"]).unwrap().args;
        assert_eq!(RunArgs::default(), parsed);
    }
}
