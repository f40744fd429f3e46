//! `wbmpc ros2` (a behaviour on a robot reached over ROS 2 topics, the run folder of `wbmpc run` plus the
//! node's latency and watchdog in metrics.json's "ros2") and `wbmpc ros2-robot` (a simulator behind the
//! same topics). Thin hosts of `wbmpc-ros2`; topics, QoS and joint mapping come from `--config ros2.toml`,
//! the DDS domain from ROS_DOMAIN_ID (docs/ros2.md).
use crate::commands::model::load_robot;
use crate::commands::run::{
    check_numeric_flags, make_session, make_sim, prepare_out_dir, print_outcome, resolve_world,
    run_on, stop_on_signals, write_atomically, RunArgs, SimChoice,
};
use crate::exit::EnvironmentError;
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::sync::Arc;
use wbmpc_ros2::{domain_id_from_env, RobotBridge, Ros2Config, Ros2Error, Ros2Node, Telemetry};

/// What the node and the simulated robot share: the robot, its world and the topics.
#[derive(clap::Args, Debug, Clone)]
pub struct Ros2Setup {
    /// robot name or file (its joints, limits and URDF; the robot's topics must match it)
    #[arg(long, default_value = crate::commands::model::DEFAULT_ROBOT)]
    pub robot: String,
    /// world name or file (its frames and obstacles; the robot's start, robot_start)
    #[arg(long, default_value = "empty")]
    pub world: String,
    /// ros2.toml: topics, QoS, joint mapping, watchdog, telemetry, the same for node and robot (default:
    /// the defaults in docs/ros2.md)
    #[arg(long, value_name = "ros2.toml")]
    pub config: Option<PathBuf>,
}

#[derive(clap::Args, Debug, Clone)]
pub struct Ros2Args {
    /// behaviour: a .rhai file, or `reach` (the built-in reach of `wbmpc run`)
    pub behaviour: String,
    #[command(flatten)]
    pub setup: Ros2Setup,
    /// run folder (default runs/<behaviour>-<unix time>)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// stop after this much time of the robot's clock, s
    #[arg(long, default_value_t = 60.0, allow_hyphen_values = true)]
    pub max_duration_s: f64,
    /// do not record run.mcap
    #[arg(long)]
    pub no_record: bool,
    /// replace a top-level constant of the behaviour file, as `wbmpc run --set` (repeatable)
    #[arg(long = "set", value_name = "NAME=VALUE", value_parser = crate::commands::run::parse_set)]
    pub set: Vec<(String, String)>,
}

#[derive(clap::Args, Debug, Clone)]
pub struct Ros2RobotArgs {
    /// the simulator behind the topics
    #[arg(long, value_enum, default_value_t = SimChoice::Kinematic)]
    pub sim: SimChoice,
    #[command(flatten)]
    pub setup: Ros2Setup,
    /// stop after this much simulated time, s (default: until SIGINT / SIGTERM)
    #[arg(long, allow_hyphen_values = true)]
    pub max_duration_s: Option<f64>,
    /// no command for this long: zero velocities, s
    #[arg(long, default_value_t = 0.5, allow_hyphen_values = true)]
    pub command_timeout_s: f64,
    /// open the pybullet GUI (needs a display)
    #[arg(long)]
    pub gui: bool,
}

fn load_config(path: Option<&PathBuf>) -> Result<Ros2Config> {
    Ok(match path {
        Some(p) => Ros2Config::load(p)?,
        None => Ros2Config::default(),
    })
}

/// A node on the domain of ROS_DOMAIN_ID; a DDS failure is the environment's (exit 3).
fn make_node(config: &Ros2Config, suffix: &str) -> Result<Ros2Node> {
    let domain = domain_id_from_env()?;
    Ros2Node::new(config, suffix, domain).map_err(environment)
}

fn environment(e: Ros2Error) -> anyhow::Error {
    match e {
        Ros2Error::Config(c) => c.into(),
        other => EnvironmentError(other.to_string()).into(),
    }
}

/// `wbmpc ros2`: exit 0 success, 1 failed (a watchdog stop included), 130 / 143 interrupted.
pub fn run(a: &Ros2Args) -> Result<u8> {
    let args = RunArgs {
        behaviour: a.behaviour.clone(),
        robot: a.setup.robot.clone(),
        world: a.setup.world.clone(),
        out: a.out.clone(),
        max_duration_s: a.max_duration_s,
        no_record: a.no_record,
        set: a.set.clone(),
        ..RunArgs::default()
    };
    check_numeric_flags(&args)?;
    let model = Arc::new(load_robot(&args.robot)?);
    let world = resolve_world(&args.world)?;
    let config = load_config(a.setup.config.as_ref())?;
    config.validate(&model).with_context(|| {
        format!(
            "--config {}",
            a.setup
                .config
                .as_ref()
                .map_or("(defaults)".into(), |p| p.display().to_string())
        )
    })?;
    let session = make_session(&args, &model, &world)?;
    let out_dir = prepare_out_dir(&args)?;
    let mut node = make_node(&config, "")?;
    let bridge = RobotBridge::new(&mut node, &model, &config).map_err(environment)?;
    let mut telemetry = Telemetry::new(&mut node, &model, &config).map_err(environment)?;
    let stats = bridge.stats();
    eprintln!(
        "[ros2] node /{} on ROS_DOMAIN_ID {}: waiting for {} (up to {} s)",
        config.node.name,
        node.domain_id(),
        config.state.joint_states,
        config.watchdog.startup_timeout_s
    );
    let stop = stop_on_signals()?;
    let (outcome, out_dir) = run_on(
        &args,
        &model,
        &world,
        None,
        session,
        &out_dir,
        Box::new(bridge),
        None,
        Some(stop.clone()),
        false, // keep_records: a node may run for hours
        &mut |r| telemetry.on_tick(r),
    )?;
    let mut stats = stats.lock().map(|s| s.clone()).unwrap_or_default();
    stats.summarise();
    // metrics.json as `wbmpc run` wrote it, with the node's own figures
    let mut metrics = serde_json::to_value(&outcome.metrics)?;
    metrics["ros2"] = serde_json::to_value(&stats)?;
    write_atomically(
        &out_dir.join("metrics.json"),
        serde_json::to_string_pretty(&metrics)?.as_bytes(),
    )?;
    print_outcome(&outcome.metrics, &out_dir);
    if let Some(l) = &stats.state_to_command_ms {
        println!(
            "  ros2: {} states answered, {} refused; state to command median {:.3} ms, p99 {:.3} ms, max {:.3} ms",
            stats.states, stats.refused, l.median, l.p99, l.max
        );
    }
    if let Some(w) = &stats.watchdog_stop {
        println!("  ros2 watchdog: {w}");
    }
    // a watchdog stop is the run failing (docs/ros2.md), not the environment: the node stopped the
    // robot itself
    Ok(
        match crate::exit::of_run(&outcome.metrics, stop.requested()) {
            crate::exit::ENVIRONMENT if stats.watchdog_stop.is_some() => crate::exit::JOB_FAILED,
            code => code,
        },
    )
}

/// `wbmpc ros2-robot`: serves until SIGINT / SIGTERM or --max-duration-s, then prints its figures as
/// JSON on stdout.
pub fn run_robot(a: &Ros2RobotArgs) -> Result<()> {
    if let Some(d) = a.max_duration_s {
        if !(d.is_finite() && d > 0.0) {
            anyhow::bail!("--max-duration-s {d} must be a finite number of seconds > 0");
        }
    }
    let t = a.command_timeout_s;
    if !(t.is_finite() && t > 0.0) {
        anyhow::bail!("--command-timeout-s {t} must be a finite number of seconds > 0");
    }
    let args = RunArgs {
        sim: a.sim,
        robot: a.setup.robot.clone(),
        world: a.setup.world.clone(),
        gui: a.gui,
        ..RunArgs::default()
    };
    let model = Arc::new(load_robot(&args.robot)?);
    let world = resolve_world(&args.world)?;
    let config = load_config(a.setup.config.as_ref())?;
    config.validate(&model)?;
    let mut start = model.default_state();
    let s = &world.robot_start;
    (start[0], start[1], start[2]) = (s.xy_m.x, s.xy_m.y, s.yaw_rad);
    let mut sim = make_sim(&args, &model, &world)?;
    let mut node = make_node(&config, "_robot")?;
    let stop = stop_on_signals()?;
    eprintln!(
        "[ros2-robot] {} ({} sim, world '{}') on ROS_DOMAIN_ID {}: publishing {}",
        model.name(),
        sim.name(),
        world.name,
        node.domain_id(),
        config.state.joint_states
    );
    let options = wbmpc_ros2::ServeOptions {
        tick_s: wbmpc_runtime::SessionSettings::default().tick_s,
        max_duration_s: a.max_duration_s,
        command_timeout_s: t,
        start,
        stop,
    };
    let stats = wbmpc_ros2::serve(&mut node, &model, &config, sim.as_mut(), &options)
        .map_err(environment)?;
    eprintln!(
        "[ros2-robot] {} after {:.2} s: {} states, {} commands ({} ticks on time, {} late), {} refused",
        stats.end_reason, stats.duration_s, stats.states, stats.commands, stats.on_time, stats.late, stats.refused
    );
    println!("{}", serde_json::to_string(&stats)?);
    Ok(())
}
