//! The control loop of `wbmpc run`: at every tick (10 ms) measure, let the parameter source update its
//! stages and sample the horizon, run one controller tick, command the simulator. One direction, no back
//! and forth; Rhai never runs inside the controller's tick.
pub mod behaviour_source;
pub mod controller;
pub mod door;
pub mod metrics;
pub mod source;

use crate::stats::summarize;
use anyhow::Result;
use controller::WholeBodyController;
use metrics::{MaxFinal, MinMeanFinal, RunMetrics, StageSpan};
use nalgebra::DVector;
use source::{ParamSource, RunObservation, SourceEvent};
use std::time::Instant;
use wbmpc_core::model::{KinematicsData, RobotModel};
use wbmpc_core::ocp::{HorizonParams, ShapeField};
use wbmpc_core::solver::ControlMode;
use wbmpc_core::world::{World, WorldJoints};
use wbmpc_sim::{Command, GripperCommand, SimBackend};

/// One tick as the run saw it (kept in memory for metrics, plots and the recorder).
#[derive(Clone, Debug)]
pub struct TickSample {
    pub t: f64,
    pub x: Vec<f64>,
    pub u: Vec<f64>,
    pub ee_position: [f64; 3],
    pub ee_reference: Option<[f64; 3]>,
    pub manipulability: f64,
    pub base_speed_mps: f64,
    pub clearance_m: f64,
    pub solve_ms: f64,
    pub qp_iterations: usize,
    /// the MPC's Levenberg-Marquardt term for the next tick (0 for controllers without one, and in
    /// ticks that did not solve: a safe stop)
    pub lm_damping: f64,
    pub status: String,
    pub mode: ControlMode,
    pub stage: String,
    pub world_joints: Vec<(String, f64)>,
    /// W[i, k] of this tick, row-major by task
    pub weights: Vec<f64>,
    pub task_costs: Vec<f64>,
    /// the active plan version (content hash; empty for sources without plans)
    pub plan_version: String,
    /// predicted states x_0..x_N of the horizon, flattened (empty if the controller has none)
    pub predicted_x: Vec<f64>,
    /// diagnostics raised during this tick (script errors, solver faults, reloads)
    pub diagnostics: Vec<String>,
    /// base (x, y) reference at knot 0 of the first base-position task weighted there (for plots)
    pub base_reference: Option<[f64; 2]>,
}

pub struct RunSetup<'a> {
    pub model: &'a RobotModel,
    pub world: Option<&'a World>,
    pub world_name: String,
    pub tick_s: f64,
    pub max_duration_s: f64,
    /// pace the loop to wall-clock time
    pub realtime: bool,
    /// called after every tick (progress bars, recorders); must not block
    pub on_tick: Option<&'a mut dyn FnMut(&TickSample)>,
    /// external pushes applied by the simulator (physics backends only)
    pub pushes: Vec<Push>,
    /// write QPs here as JSON (`wbmpc qp replay FILE`): every failed one, and every `dump_every`-th tick
    pub dump_qp: Option<(std::path::PathBuf, Option<usize>)>,
}

/// An external force on a robot link: `force_n` (world frame) from `t_s` for `duration_s`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Push {
    pub t_s: f64,
    pub link: String,
    pub force_n: [f64; 3],
    pub duration_s: f64,
}

impl std::str::FromStr for Push {
    type Err = String;
    /// `t,link,fx,fy,fz,duration` e.g. `5,base_link,0,60,0,0.5`
    fn from_str(s: &str) -> Result<Self, String> {
        let p: Vec<&str> = s.split(',').map(str::trim).collect();
        let bad = || {
            format!("push '{s}' must be t_s,link,fx_n,fy_n,fz_n,duration_s (e.g. 5,base_link,0,60,0,0.5)")
        };
        if p.len() != 6 {
            return Err(bad());
        }
        let num = |i: usize| {
            p[i].parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(bad)
        };
        let push = Push {
            t_s: num(0)?,
            link: p[1].to_string(),
            force_n: [num(2)?, num(3)?, num(4)?],
            duration_s: num(5)?,
        };
        if push.t_s < 0.0 || push.duration_s <= 0.0 {
            return Err(bad());
        }
        Ok(push)
    }
}

pub struct RunOutcome {
    pub metrics: RunMetrics,
    pub samples: Vec<TickSample>,
    pub task_names: Vec<String>,
}

/// Run a behaviour to its end (or the time limit, a safe stop, or a simulator error).
pub fn execute(
    setup: RunSetup,
    source: &mut dyn ParamSource,
    sim: &mut dyn SimBackend,
    ctl: &mut dyn WholeBodyController,
    params: &mut HorizonParams,
    x0: &DVector<f64>,
    task_names: Vec<String>,
) -> Result<RunOutcome> {
    let RunSetup {
        model,
        world,
        world_name,
        tick_s,
        max_duration_s,
        realtime,
        mut on_tick,
        pushes,
        dump_qp,
    } = setup;
    let mut next_push = 0;
    let dt = 0.1; // knot spacing of the OCP (OcpSettings::dt); references are sampled at t + k dt
    let mut meas = sim.reset(x0)?;
    let mut field = ShapeField::default();
    let shape_names = world.map(|w| w.shape_names()).unwrap_or_default();
    let mut door_tracker = world.and_then(|w| door::DoorTracker::new(model, w));
    let mut wj = WorldJoints::new();
    let mut kin = KinematicsData::new(model);
    let mut samples: Vec<TickSample> = Vec::with_capacity((max_duration_s / tick_s) as usize + 1);
    let mut stages: Vec<StageSpan> = Vec::new();
    let mut diagnostics = Vec::new();
    let mut plan_versions = Vec::new();
    let mut plan_version = String::new();
    let mut gripper = GripperCommand::Hold;
    let mut success = false;
    let mut end_reason = "time_limit".to_string();
    let mut solver_failures = 0;
    let wall = Instant::now();
    let max_ticks = (max_duration_s / tick_s).round() as usize;
    let mut prev_x = meas.x.clone();
    let mut obs = RunObservation {
        t: meas.t,
        x: meas.x.clone(),
        world_from_ee: nalgebra::Isometry3::identity(),
        world_joints: Vec::new(),
        grasped: false,
        contacts: Vec::new(),
    };
    for tick in 0..max_ticks {
        let diagnostics_before = diagnostics.len();
        let t = meas.t;
        let world_from_ee = model.world_from_ee(meas.x.as_slice());
        // refreshed in place: no allocation per tick once the buffers have grown
        obs.t = t;
        obs.x.copy_from(&meas.x);
        obs.world_from_ee = world_from_ee;
        obs.world_joints.clone_from(&meas.world_joints);
        obs.grasped = meas.grasped;
        obs.contacts.clear();
        obs.contacts.extend(
            meas.contacts
                .iter()
                .map(|c| (c.robot_link.clone(), c.other.clone())),
        );
        let obs = &obs;
        if let Some(w) = world {
            wj.update_from(&meas.world_joints);
            w.shapes_2d_into(&wj, &mut field.shapes);
        }
        let mut finished = None;
        for ev in source.update(obs) {
            match ev {
                SourceEvent::StageStarted { name, t } => {
                    if let Some(last) = stages.last_mut() {
                        last.end_s = t;
                    }
                    stages.push(StageSpan {
                        name,
                        start_s: t,
                        end_s: t,
                    });
                }
                SourceEvent::Gripper(g) => gripper = g,
                SourceEvent::Finished { success: s } => finished = Some(s),
                SourceEvent::PlanVersion { version, t } => {
                    plan_version.clone_from(&version);
                    plan_versions.push(format!("{version}@{t:.2}s"))
                }
                SourceEvent::Diagnostic(d) => {
                    tracing::warn!("{d}");
                    diagnostics.push(d);
                }
            }
        }
        // obstacles the stage running now leaves out of the collision constraints (contact is the point)
        door::drop_ignored(&mut field.shapes, &shape_names, source.ignored_obstacles());
        if let Some(d) = door_tracker.as_mut() {
            let stage = source.stage();
            d.observe(
                t,
                &stage,
                meas.x.as_slice(),
                &meas.world_joints,
                meas.grasped,
                &obs.contacts,
                source.ignored_obstacles(),
            );
        }
        if let Some(s) = finished {
            success = s;
            end_reason = "finished".into();
            break;
        }
        if let Err(e) = source.sample(obs, dt, params) {
            diagnostics.push(format!("t = {t:.2} s: {e}"));
        }
        let report = ctl.tick(&meas.x, params, &field);
        if let (Some((dir, every)), Some(status)) = (&dump_qp, report.qp_status) {
            let periodic = every.is_some_and(|n| n > 0 && tick % n == 0);
            if !status.is_usable() || periodic {
                if let Some((qp, backend)) = ctl.last_qp() {
                    let label = format!("t{:08.3}s_tick{tick}_{}", t, status.as_str());
                    let dump = wbmpc_core::solver::qp_dump::QpDump::new(label.clone(), qp.clone())
                        .with_result(backend, status, None);
                    if let Err(e) = std::fs::create_dir_all(dir)
                        .map_err(|e| e.to_string())
                        .and_then(|()| {
                            dump.save(&dir.join(format!("{label}.json")))
                                .map_err(|e| e.to_string())
                        })
                    {
                        diagnostics.push(format!("t = {t:.2} s: cannot dump the QP: {e}"));
                    }
                }
            }
        }
        if report.mode != ControlMode::Tracking {
            solver_failures += 1;
            if let (Some(st), true) = (report.qp_status, diagnostics.len() < 100) {
                diagnostics.push(
                    format!("t = {t:.2} s: QP {st}, controller {:?}", report.mode).to_lowercase(),
                );
            }
        }
        if let Some(f) = &report.fault {
            if diagnostics.len() < 100 {
                diagnostics.push(format!("t = {t:.2} s: {f}"));
            }
        }
        let (u, x_ref) = ctl.command();
        let cmd = Command {
            u: u.clone(),
            x_ref: x_ref.clone(),
            gripper,
        };
        gripper = GripperCommand::Hold;
        // metrics of the state this tick acted on
        let m = model.manipulability(&meas.x.as_slice()[3..], 0.0, &mut kin);
        let base_speed = if tick == 0 {
            0.0
        } else {
            ((meas.x[0] - prev_x[0]).powi(2) + (meas.x[1] - prev_x[1]).powi(2)).sqrt() / tick_s
        };
        prev_x.copy_from(&meas.x);
        let clearance = clearance(model, &meas.x, &field, &mut kin);
        let sample = TickSample {
            t,
            x: meas.x.as_slice().to_vec(),
            u: u.as_slice().to_vec(),
            ee_position: world_from_ee.translation.vector.into(),
            ee_reference: source.ee_reference().map(|p| p.translation.vector.into()),
            manipulability: m,
            base_speed_mps: base_speed,
            clearance_m: clearance,
            solve_ms: (report.timings.prepare_s + report.timings.qp_s + report.timings.damping_s)
                * 1e3,
            qp_iterations: report.timings.qp_iterations,
            lm_damping: report.timings.lm_damping,
            status: report.qp_status.map_or_else(
                || format!("{:?}", report.mode).to_lowercase(),
                |s| s.as_str().to_string(),
            ),
            mode: report.mode,
            stage: source.stage(),
            world_joints: meas.world_joints.clone(),
            weights: (0..params.weights.n_tasks())
                .flat_map(|i| params.weights.row(wbmpc_core::ocp::TaskId(i)).to_vec())
                .collect(),
            task_costs: ctl.task_costs().to_vec(),
            plan_version: plan_version.clone(),
            predicted_x: ctl
                .predicted()
                .map(|tr| tr.x.iter().flat_map(|x| x.iter().copied()).collect())
                .unwrap_or_default(),
            diagnostics: diagnostics[diagnostics_before..].to_vec(),
            base_reference: base_reference(params),
        };
        if let Some(cb) = on_tick.as_mut() {
            cb(&sample);
        }
        samples.push(sample);
        if report.mode == ControlMode::Stopped {
            end_reason = "safe_stop".into();
            break;
        }
        while next_push < pushes.len() && pushes[next_push].t_s <= t + 1e-9 {
            let p = &pushes[next_push];
            next_push += 1;
            match sim.apply_force(&p.link, p.force_n, p.duration_s) {
                Ok(true) => diagnostics.push(format!(
                    "t = {t:.2} s: push {:?} N on {} for {} s",
                    p.force_n, p.link, p.duration_s
                )),
                Ok(false) => diagnostics.push(format!(
                    "t = {t:.2} s: the {} simulator has no physics: push ignored",
                    sim.name()
                )),
                Err(e) => diagnostics.push(format!("t = {t:.2} s: push failed: {e}")),
            }
        }
        meas = match sim.step(&cmd, tick_s) {
            Ok(m) => m,
            Err(e) => {
                end_reason = format!("sim_error: {e}");
                diagnostics.push(e.to_string());
                break;
            }
        };
        if realtime {
            let ahead = meas.t - wall.elapsed().as_secs_f64();
            if ahead > 0.0 {
                std::thread::sleep(std::time::Duration::from_secs_f64(ahead));
            }
        }
    }
    if let Some(last) = stages.last_mut() {
        last.end_s = meas.t;
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let mut metrics = summarize_run(
        source.name(),
        ctl.name(),
        sim.name(),
        world_name,
        success,
        end_reason,
        meas.t,
        wall_s,
        stages,
        solver_failures,
        diagnostics,
        model,
        &samples,
    );
    metrics.plan_versions = plan_versions;
    let finished_ok = metrics.end_reason == "finished" && metrics.success;
    metrics.door = door_tracker.map(|d| {
        d.finish(
            metrics.duration_s,
            metrics.joint_limit_violation_max,
            finished_ok,
        )
    });
    Ok(RunOutcome {
        metrics,
        samples,
        task_names,
    })
}

/// Smallest distance between a collision circle and the world's obstacles (m; +inf without obstacles).
fn clearance(
    model: &RobotModel,
    x: &DVector<f64>,
    field: &ShapeField,
    kin: &mut KinematicsData,
) -> f64 {
    use wbmpc_core::ocp::DistanceField;
    if field.shapes.is_empty() {
        return f64::INFINITY;
    }
    model.forward_kinematics(&x.as_slice()[3..], kin);
    let mut best = f64::INFINITY;
    for i in 0..model.collision_circles().len() {
        let p = model.collision_circle_center(x.as_slice(), i, kin);
        let (d, _) = field.distance_and_gradient(&nalgebra::Point2::new(p.x, p.y));
        best = best.min(d - model.collision_circles()[i].radius);
    }
    best
}

#[allow(clippy::too_many_arguments)]
fn summarize_run(
    behaviour: String,
    controller: &str,
    sim: &str,
    world: String,
    success: bool,
    end_reason: String,
    duration_s: f64,
    wall_s: f64,
    stages: Vec<StageSpan>,
    solver_failures: usize,
    diagnostics: Vec<String>,
    model: &RobotModel,
    s: &[TickSample],
) -> RunMetrics {
    let solve: Vec<f64> = s.iter().map(|t| t.solve_ms).collect();
    let errs: Vec<f64> = s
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
    let manip: Vec<f64> = s.iter().map(|t| t.manipulability).collect();
    let mut jl: f64 = 0.0;
    for t in s {
        for (j, joint) in model.arm_joints().iter().enumerate() {
            jl = jl
                .max(joint.lower - t.x[3 + j])
                .max(t.x[3 + j] - joint.upper);
        }
    }
    RunMetrics {
        behaviour,
        controller: controller.into(),
        sim: sim.into(),
        world,
        success,
        end_reason,
        duration_s,
        ticks: s.len(),
        stages,
        solve_ms: summarize(&solve).into(),
        solver_failures,
        ee_position_error_m: MaxFinal {
            max: errs.iter().cloned().fold(0.0, f64::max),
            r#final: errs.last().copied().unwrap_or(f64::NAN),
        },
        manipulability: MinMeanFinal {
            min: manip.iter().cloned().fold(f64::INFINITY, f64::min),
            mean: manip.iter().sum::<f64>() / manip.len().max(1) as f64,
            r#final: manip.last().copied().unwrap_or(f64::NAN),
        },
        base_speed_max_mps: s.iter().map(|t| t.base_speed_mps).fold(0.0, f64::max),
        collision_clearance_min_m: s
            .iter()
            .map(|t| t.clearance_m)
            .fold(f64::INFINITY, f64::min),
        joint_limit_violation_max: jl.max(0.0),
        arm_command_chatter_ticks: arm_command_chatter_ticks(s, model.base().n_controls()),
        base_limit_ticks: base_limit_ticks(
            s.iter().map(|t| t.u.as_slice()),
            model.base_control_max(),
        ),
        realtime_factor: if wall_s > 0.0 {
            duration_s / wall_s
        } else {
            f64::NAN
        },
        plan_versions: Vec::new(),
        diagnostics,
        recording: None,
        door: None,
    }
}

/// Ticks at which some arm joint's commanded velocity turned sharply: |u[t+1] - 2 u[t] + u[t-1]| above
/// `CHATTER_RADPS` (`u` from index `n_base_u` on). Smooth motion at 100 Hz stays far below it; a
/// command stepping once (a stage switch, a safe stop) counts twice; a plan flipping between two
/// branches counts every tick.
pub fn arm_command_chatter_ticks(s: &[TickSample], n_base_u: usize) -> usize {
    s.windows(3)
        .filter(|w| {
            (n_base_u..w[1].u.len())
                .any(|j| (w[2].u[j] - 2.0 * w[1].u[j] + w[0].u[j]).abs() > CHATTER_RADPS)
        })
        .count()
}

/// see `arm_command_chatter_ticks`, rad/s
pub const CHATTER_RADPS: f64 = 0.5;

/// Ticks at which some base control (a wheel speed of a diff-drive base; vx, vy, omega of an omni base)
/// is commanded within 1 % of its limit `max` (`RobotModel::base_control_max`): the base driven as hard as
/// it can, e.g. spinning on the spot or fighting the arm for reach.
/// `commands`: the commanded controls u of each tick, base first.
pub fn base_limit_ticks<'a>(commands: impl IntoIterator<Item = &'a [f64]>, max: &[f64]) -> usize {
    commands
        .into_iter()
        .filter(|u| {
            max.iter()
                .zip(u.iter())
                .any(|(m, u)| u.abs() >= (1.0 - BASE_LIMIT_FRACTION) * m)
        })
        .count()
}

/// see `base_limit_ticks`
pub const BASE_LIMIT_FRACTION: f64 = 0.01;

/// (x, y) reference at knot 0 of the first base-position task with a positive weight there.
fn base_reference(params: &HorizonParams) -> Option<[f64; 2]> {
    params
        .refs
        .iter()
        .enumerate()
        .find_map(|(i, r)| match r.first() {
            Some(wbmpc_core::ocp::TaskReference::Position2(p))
                if params
                    .weights
                    .row(wbmpc_core::ocp::TaskId(i))
                    .first()
                    .is_some_and(|w| *w > 0.0) =>
            {
                Some([p.x, p.y])
            }
            _ => None,
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base_limit_ticks_counts_ticks_with_a_base_control_at_its_limit() {
        let max = [10.0, 10.0];
        let ticks: [&[f64]; 5] = [
            &[0.0, 0.0, 2.175],    // an arm joint at its limit is not counted
            &[9.95, 3.0, 0.0],     // within 1 %
            &[-3.0, -10.0, 0.0],   // at the limit, backwards
            &[9.8, -9.8, 0.0],     // 2 % below
            &[f64::NAN, 0.0, 0.0], // no command is not a limit
        ];
        assert_eq!(base_limit_ticks(ticks, &max), 2);
        assert_eq!(base_limit_ticks(ticks, &[20.0, 20.0]), 0);
    }
}
