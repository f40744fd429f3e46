//! `wbmpc bench`: the reference scenario of the solver issue, closed loop on the kinematic simulator,
//! timing every tick and its parts. Compare with `../shared/peers/casadi_rti` (`bash run.sh rti --jit --json`)
//! in the same session: these machines are shared, so only ratios measured together mean anything.
//! The statistics are over the RTI ticks 1..N; tick 0, the initial SQP to convergence, is reported on
//! its own (`first_tick_ms`).
use crate::commands::model::load_robot;
use crate::commands::run::parse_name;
use anyhow::Result;
use nalgebra::Isometry3;
use serde_json::json;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;
use wbmpc_behaviour::Observation;
use wbmpc_core::ocp::{HorizonParams, TaskSpec};
use wbmpc_core::qp::QpStatus;
use wbmpc_core::reference_scenario::{ReferenceScenario, COMBINED_RADIUS_M, OBSTACLES};
use wbmpc_core::solver::ControllerSettings;
use wbmpc_runtime::metrics::{summarize, Summary};
use wbmpc_runtime::{CollisionWorld, ParamSource, QpSolver, Session, SessionSettings, SourceEvent};
use wbmpc_sim::{KinematicSim, SimBackend};

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// closed-loop ticks (even; target A for the first half, B for the second)
    #[arg(long, default_value_t = 200)]
    pub ticks: usize,
    /// horizon length N (knots, 1-300)
    #[arg(long, default_value_t = 20)]
    pub horizon: usize,
    /// QP solver: riccati (default), riccati-full or clarabel
    #[arg(long, default_value = "riccati", value_parser = parse_name::<QpSolver>)]
    pub qp: QpSolver,
    /// QP iteration budget per tick (1-1000); default: the solver's own (50 for riccati: not binding; 8 bounds the p99 tick)
    #[arg(long, value_name = "N")]
    pub qp_max_iterations: Option<usize>,
    /// robot name or file
    #[arg(long, default_value = crate::commands::model::DEFAULT_ROBOT)]
    pub robot: String,
    /// print one JSON object on the last line
    #[arg(long)]
    pub json: bool,
}

/// What one closed-loop benchmark run measured.
pub struct BenchResult {
    pub tick_ms: Vec<f64>,
    pub prepare_ms: Vec<f64>,
    /// measurement to command
    pub feedback_ms: Vec<f64>,
    pub qp_ms: Vec<f64>,
    pub iterations: Vec<usize>,
    pub status_counts: BTreeMap<String, usize>,
    pub final_error_a: f64,
    pub final_error_b: f64,
    pub max_collision_violation_m: f64,
    pub max_joint_limit_violation_rad: f64,
    pub final_x: Vec<f64>,
}

/// The reference scenario's parameters as a session's source: the tick's target over the whole horizon.
struct ReferenceSource {
    sc: ReferenceScenario,
    tick: usize,
}

impl ReferenceSource {
    fn tick_of(&self, t: f64) -> usize {
        (t / self.sc.tick_s).round().max(0.0) as usize
    }
}

impl ParamSource for ReferenceSource {
    fn name(&self) -> String {
        "reference".into()
    }
    fn tasks(&self) -> Vec<TaskSpec> {
        self.sc.tasks.clone()
    }
    fn update(&mut self, _obs: &Observation<'_>) -> Vec<SourceEvent> {
        Vec::new()
    }
    fn sample(
        &mut self,
        obs: &Observation<'_>,
        _dt: f64,
        params: &mut HorizonParams,
    ) -> Result<(), String> {
        self.tick = self.tick_of(obs.t);
        self.sc.params_at(self.tick, params);
        Ok(())
    }
    fn ee_reference(&self) -> Option<Isometry3<f64>> {
        Some(self.sc.target(self.tick))
    }
}

/// Run the reference scenario closed loop through a session (tick = dt = 0.1 s, plant = RK4 with 10
/// substeps): the feedback on each measurement, then the preparation of the next tick before the
/// plant steps. `tick_ms` is the wall time of both calls, `feedback_ms` measurement to command.
pub fn run_reference(
    robot: &str,
    horizon: usize,
    ticks: usize,
    qp: QpSolver,
    qp_max_iterations: Option<usize>,
) -> Result<BenchResult> {
    let model = Arc::new(load_robot(robot)?);
    let sc = ReferenceScenario::new(model.clone(), horizon);
    let mut cs = ControllerSettings::for_controls(model.base().n_controls(), model.nu());
    cs.disturbance_time_constant_s = 0.0; // the peers estimate no disturbance (and the plant is exact)
    let settings = SessionSettings {
        qp,
        qp_max_iterations,
        horizon,
        tick_s: sc.tick_s,
        knot_dt_s: Some(sc.settings.dt),
        ..SessionSettings::default()
    };
    let (x0, tick_s, obstacles, ocp_settings) = (
        sc.x0.clone(),
        sc.tick_s,
        sc.obstacles.clone(),
        sc.settings.clone(),
    );
    let target = |tick: usize| sc.target(tick).translation.vector;
    let targets: Vec<_> = (0..ticks).map(target).collect();
    let mut session = Session::with_problem(
        model.clone(),
        CollisionWorld::fixed(obstacles),
        Box::new(ReferenceSource { sc, tick: 0 }),
        settings,
        Some(ocp_settings),
        Some(cs),
    )?;
    let mut sim = KinematicSim::new(model.clone(), 10);
    let mut meas = sim.reset(&x0)?;
    let mut r = BenchResult {
        tick_ms: Vec::with_capacity(ticks),
        prepare_ms: Vec::with_capacity(ticks),
        feedback_ms: Vec::with_capacity(ticks),
        qp_ms: Vec::with_capacity(ticks),
        iterations: Vec::with_capacity(ticks),
        status_counts: BTreeMap::new(),
        final_error_a: f64::NAN,
        final_error_b: f64::NAN,
        max_collision_violation_m: 0.0,
        max_joint_limit_violation_rad: 0.0,
        final_x: Vec::new(),
    };
    let mut prepare_wall_ms = 0.0;
    for (tick, target) in targets.iter().enumerate() {
        let start = Instant::now();
        let out = session.feedback(&meas)?;
        let feedback_wall_ms = start.elapsed().as_secs_f64() * 1e3;
        let rec = out.record;
        r.tick_ms.push(prepare_wall_ms + feedback_wall_ms);
        r.prepare_ms.push(rec.prepare_ms);
        r.feedback_ms.push(rec.feedback_ms);
        r.qp_ms.push(rec.qp_ms);
        r.iterations.push(rec.qp_iterations);
        *r.status_counts
            .entry(rec.status_name().to_string())
            .or_default() += 1;
        let command = out.command.clone();
        // the next tick's preparation, before its measurement
        let start = Instant::now();
        session.prepare(meas.t + tick_s);
        prepare_wall_ms = start.elapsed().as_secs_f64() * 1e3;
        meas = sim.step(&command, tick_s)?;
        let x = &meas.x;
        let err = (model.world_from_ee(x.as_slice()).translation.vector - target).norm();
        if tick + 1 == ticks / 2 {
            r.final_error_a = err;
        }
        if tick + 1 == ticks {
            r.final_error_b = err;
        }
        for c in OBSTACLES {
            let d = ((x[0] - c[0]).powi(2) + (x[1] - c[1]).powi(2)).sqrt();
            r.max_collision_violation_m = r.max_collision_violation_m.max(COMBINED_RADIUS_M - d);
        }
        for (j, joint) in model.arm_joints().iter().enumerate() {
            let q = x[3 + j];
            r.max_joint_limit_violation_rad = r
                .max_joint_limit_violation_rad
                .max(joint.lower - q)
                .max(q - joint.upper);
        }
    }
    r.final_x = meas.x.as_slice().to_vec();
    Ok(r)
}

fn ms(s: &Summary) -> serde_json::Value {
    json!({"median": s.median, "p95": s.p95, "p99": s.p99, "max": s.max, "mean": s.mean})
}

/// The most ticks `wbmpc bench` runs.
const MAX_TICKS: usize = 1_000_000;

pub fn run(args: &BenchArgs) -> Result<()> {
    if args.ticks < 2 || !args.ticks.is_multiple_of(2) {
        anyhow::bail!("--ticks must be even and >= 2 (got {})", args.ticks);
    }
    // the per-tick timings are allocated up front: a bound keeps a typo from taking the memory
    if args.ticks > MAX_TICKS {
        anyhow::bail!(
            "--ticks {} must be at most {MAX_TICKS} (about 3 hours of 10 ms ticks)",
            args.ticks
        );
    }
    let max_horizon = wbmpc_runtime::settings::MAX_HORIZON;
    if args.horizon == 0 || args.horizon > max_horizon {
        anyhow::bail!(
            "--horizon {} must be within 1..={max_horizon} knots (30 s of preview at 0.1 s per knot; the \
             scenario's QP grows linearly with N)",
            args.horizon
        );
    }
    let r = run_reference(
        &args.robot,
        args.horizon,
        args.ticks,
        args.qp,
        args.qp_max_iterations,
    )?;
    // tick 0 is the initial SQP to convergence (as in the peers), not an RTI tick: reported apart
    let first_tick_ms = r.tick_ms[0];
    let (tick, prep, feedback, qp) = (
        summarize(&r.tick_ms[1..]),
        summarize(&r.prepare_ms[1..]),
        summarize(&r.feedback_ms[1..]),
        summarize(&r.qp_ms[1..]),
    );
    let its: Vec<f64> = r.iterations[1..].iter().map(|&i| i as f64).collect();
    let it = summarize(&its);
    println!("wbmpc bench: reference scenario (panda-diffdrive, N = {}, dt = 0.1 s, {} ticks, qp = {}, kinematic plant)", args.horizon, args.ticks, args.qp.as_str());
    println!(
        "  first tick (initial SQP to convergence): {first_tick_ms:.3} ms; RTI ticks 1-{}:",
        args.ticks - 1
    );
    println!("                 median      p95      p99      max   [ms]");
    for (name, s) in [
        ("tick", &tick),
        ("prepare", &prep),
        ("feedback", &feedback),
        ("qp", &qp),
    ] {
        println!(
            "  {name:<12} {:>8.3} {:>8.3} {:>8.3} {:>8.3}",
            s.median, s.p95, s.p99, s.max
        );
    }
    let budget = args
        .qp_max_iterations
        .unwrap_or(args.qp.default_max_iterations());
    let limited = r
        .status_counts
        .iter()
        .filter(|(k, _)| QpStatus::parse(k).is_some_and(QpStatus::is_budget_limited));
    println!(
        "  qp iterations  median {:.0}, p99 {:.0}, max {:.0} (budget {budget}); out of budget: {} ticks",
        it.median,
        it.p99,
        it.max,
        limited.map(|(_, v)| v).sum::<usize>()
    );
    println!(
        "  status         {}",
        r.status_counts
            .iter()
            .map(|(k, v)| format!("{k}: {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "  final EE position error  A {:.2e} m, B {:.2e} m",
        r.final_error_a, r.final_error_b
    );
    println!(
        "  max violation  collision {:.2e} m, joint limits {:.2e} rad",
        r.max_collision_violation_m.max(0.0),
        r.max_joint_limit_violation_rad.max(0.0)
    );
    if args.json {
        let out = json!({
            "scenario": "reference",
            "robot": args.robot,
            "qp": args.qp,
            "horizon": args.horizon,
            "ticks": args.ticks,
            "first_tick_ms": first_tick_ms,
            "tick_ms": ms(&tick),
            "prepare_ms": ms(&prep),
            "feedback_ms": ms(&feedback),
            "qp_ms": ms(&qp),
            "qp_iterations": {"median": it.median, "p99": it.p99, "max": it.max, "budget": budget},
            "final_position_error_m": {"A": r.final_error_a, "B": r.final_error_b},
            "max_collision_violation_m": r.max_collision_violation_m.max(0.0),
            "max_joint_limit_violation_rad": r.max_joint_limit_violation_rad.max(0.0),
            "status_counts": r.status_counts,
        });
        println!("{}", serde_json::to_string(&out)?);
    }
    Ok(())
}
