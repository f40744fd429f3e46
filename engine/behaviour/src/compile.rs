//! `BehaviourEngine`: runs a behaviour script once, under its budget, in a fresh Rhai engine with the
//! confined resolver and the API, then validates what it declared into a numeric `Plan`.
use crate::api::{self, type_of};
use crate::context::ScriptContext;
use crate::defs::*;
use crate::error::{Origin, ScriptError, ScriptErrorKind};
use crate::plan::*;
use crate::resolver::{ConfinedResolver, API_VERSION};
use crate::session::Session;
use rhai::{Dynamic, Engine, Scope};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use wbmpc_core::ocp::{TaskId, TaskKind, TaskSpec};

/// FNV-1a, 64 bit: a stable content hash (std's hasher may change between Rust versions).
pub(crate) fn fnv1a(hash: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(hash, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}
const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// Compiles behaviour scripts into plans. Cheap to clone; each compile builds its own Rhai engine,
/// so nothing (modules, constants, budgets) leaks from one compile into the next.
#[derive(Clone, Debug)]
pub struct BehaviourEngine {
    ctx: ScriptContext,
}

impl BehaviourEngine {
    pub fn new(ctx: ScriptContext) -> Self {
        BehaviourEngine { ctx }
    }
    pub fn context(&self) -> &ScriptContext {
        &self.ctx
    }

    /// Read, run and validate a behaviour file.
    pub fn compile_file(&self, path: &Path) -> Result<Plan, ScriptError> {
        let text = std::fs::read_to_string(path).map_err(|e| ScriptError::io(path, &e))?;
        self.compile_source(path, &text)
    }

    /// Compile `text` as if it were the file `path` (imports resolve from `path`'s folder).
    pub fn compile_source(&self, path: &Path, text: &str) -> Result<Plan, ScriptError> {
        let session = Session::new(self.ctx.clone(), path, api::function_names());
        session.add_source(path, text);
        let mut engine = self.make_engine(&session, path);
        let overrides = crate::constants::Overrides::install(
            &mut engine,
            &self.ctx.constants,
            path.display().to_string(),
        );
        session.arm_deadline();
        let mut ast = match engine.compile_into_self_contained(&Scope::new(), text) {
            Ok(ast) => ast,
            Err(e) => {
                return Err(session
                    .take_import_error()
                    .unwrap_or_else(|| session.convert(&e, path)))
            }
        };
        ast.set_source(path.display().to_string());
        session.arm_deadline();
        let mut top_level = Scope::new();
        let value: Dynamic = engine
            .eval_ast_with_scope(&mut top_level, &ast)
            .map_err(|e| {
                session
                    .take_import_error()
                    .unwrap_or_else(|| session.convert(&e, path))
            })?;
        overrides.check_unused(&top_level).map_err(|m| {
            ScriptError::new(ScriptErrorKind::Validation, Origin::new(path, 0, 0), m)
        })?;
        let def = value.clone().try_cast::<BehaviourDef>().ok_or_else(|| {
            ScriptError::new(
                ScriptErrorKind::Validation,
                Origin::new(path, 0, 0),
                format!("the script must end with its behaviour (e.g. `b` on the last line); it returned {}", type_of(&value)),
            )
        })?;
        let mut plan = build_plan(def, &self.ctx)?;
        let files = session.files();
        let mut sorted: Vec<&(PathBuf, String)> = files.iter().skip(1).collect();
        sorted.sort_by(|a, b| a.0.cmp(&b.0));
        let mut h = fnv1a(
            FNV_OFFSET,
            format!("wbmpc behaviour api {API_VERSION}\n").as_bytes(),
        );
        for (p, t) in files.iter().take(1).chain(sorted.iter().copied()) {
            h = fnv1a(h, p.display().to_string().as_bytes());
            h = fnv1a(h, &[0]);
            h = fnv1a(h, t.as_bytes());
            h = fnv1a(h, &[0]);
        }
        plan.version = h;
        plan.files = files.into_iter().map(|(p, _)| p).collect();
        plan.warnings = session.warnings();
        Ok(plan)
    }

    fn make_engine(&self, session: &Arc<Session>, path: &Path) -> Engine {
        let limits = &self.ctx.limits;
        let mut engine = Engine::new();
        engine.set_strict_variables(true);
        engine.disable_symbol("eval");
        engine
            .set_max_operations(limits.max_operations)
            .set_max_call_levels(limits.max_call_levels)
            .set_max_string_size(limits.max_string_size)
            .set_max_array_size(limits.max_array_size)
            .set_max_map_size(limits.max_map_size)
            .set_max_modules(limits.max_modules);
        let s = session.clone();
        engine.on_progress(move |ops| {
            if ops % 512 == 0 && s.deadline_passed() {
                Some(Dynamic::from("wall clock"))
            } else {
                None
            }
        });
        let name = path.display().to_string();
        // script `print` goes to the log (target "script", shown by default; RUST_LOG=script=off hides it)
        engine.on_print(move |s| tracing::info!(target: "script", "[{name}] {s}"));
        let (mut roots, mut missing_roots) = (Vec::new(), Vec::new());
        let own = path
            .parent()
            .map(|p| {
                if p.as_os_str().is_empty() {
                    Path::new(".")
                } else {
                    p
                }
            })
            .unwrap_or(Path::new("."));
        for root in std::iter::once(own.to_path_buf()).chain(self.ctx.search_path.iter().cloned()) {
            match root.canonicalize() {
                Ok(real) if real.is_dir() => {
                    if !roots.contains(&real) {
                        roots.push(real);
                    }
                }
                // missing, not a folder, or not readable: named in a "cannot find library" error
                _ => {
                    let shown = std::path::absolute(&root).unwrap_or(root);
                    if !missing_roots.contains(&shown) {
                        missing_roots.push(shown);
                    }
                }
            }
        }
        engine.set_module_resolver(ConfinedResolver::new(session.clone(), roots, missing_roots));
        api::register(&mut engine);
        // the script API finds the session in the engine's tag
        engine.set_default_tag(Dynamic::from(session.clone()));
        engine
    }
}

fn validation(origin: Origin, msg: impl Into<String>) -> ScriptError {
    ScriptError::new(ScriptErrorKind::Validation, origin, msg)
}

fn kind_name(kind: &TaskKind) -> &'static str {
    match kind {
        TaskKind::EePose { .. } => "ee_pose",
        TaskKind::EePosition => "ee_position",
        TaskKind::BasePosition => "base_position",
        TaskKind::BaseHeading => "base_heading",
        TaskKind::WheelVelocity => "wheel_velocity",
        TaskKind::Posture => "posture",
    }
}

fn resolve_condition(
    c: &CondDef,
    stage: &StageDef,
    ids: &[(String, TaskId, TaskKind)],
    at: &Origin,
) -> Result<Condition, ScriptError> {
    let find = |want: fn(&TaskKind) -> bool, what: &str| -> Result<TaskId, ScriptError> {
        stage
            .tasks
            .iter()
            .find(|t| want(&t.kind))
            .and_then(|t| {
                ids.iter()
                    .find(|(n, _, _)| *n == t.name)
                    .map(|(_, id, _)| *id)
            })
            .ok_or_else(|| {
                validation(
                    at.clone(),
                    format!(
                        "{what} needs stage '{}' to have a matching task",
                        stage.name
                    ),
                )
            })
    };
    Ok(match c {
        CondDef::EeError {
            position_m,
            rotation_rad,
            moving,
        } => Condition::EeError {
            position_m: *position_m,
            rotation_rad: *rotation_rad,
            moving: *moving,
            task: find(
                |k| matches!(k, TaskKind::EePose { .. } | TaskKind::EePosition),
                if *moving {
                    "tracking_error_below (an ee_pose or ee_position task)"
                } else {
                    "ee_error_below (an ee_pose or ee_position task)"
                },
            )?,
        },
        CondDef::BaseError { m } => Condition::BaseError {
            m: *m,
            task: find(
                |k| matches!(k, TaskKind::BasePosition),
                "base_error_below (a base_position task)",
            )?,
        },
        CondDef::Plain(c) => c.clone(),
        CondDef::All(cs) => Condition::All(
            cs.iter()
                .map(|c| resolve_condition(c, stage, ids, at))
                .collect::<Result<_, _>>()?,
        ),
        CondDef::Any(cs) => Condition::Any(
            cs.iter()
                .map(|c| resolve_condition(c, stage, ids, at))
                .collect::<Result<_, _>>()?,
        ),
        CondDef::Not(c) => Condition::Not(Box::new(resolve_condition(c, stage, ids, at)?)),
    })
}

const TIME_EPS: f64 = 1e-9;

/// Validate a behaviour and turn it into a plan (version and files are filled by the caller).
pub(crate) fn build_plan(def: BehaviourDef, ctx: &ScriptContext) -> Result<Plan, ScriptError> {
    let robot = &ctx.robot;
    let (n_arm, n_base_u) = (robot.n_arm(), robot.n_base_u);
    if def.stages.is_empty() {
        return Err(validation(
            def.origin.clone(),
            format!("behaviour '{}' has no stages: add one with b.stage(\"name\", #{{ duration: 5.0, tasks: [...] }})", def.name),
        ));
    }
    // the union of tasks, by name
    let mut tasks: Vec<TaskSpec> = Vec::new();
    let mut first_seen: Vec<String> = Vec::new();
    let mut ids: Vec<(String, TaskId, TaskKind)> = Vec::new();
    for st in &def.stages {
        for t in &st.tasks {
            let dim = t.kind.residual_dim(n_arm, n_base_u);
            let q = match &t.q {
                None => vec![DEFAULT_Q; dim],
                Some(v) if v.len() == 1 => vec![v[0]; dim],
                Some(v) if v.len() == dim => v.clone(),
                Some(v) => {
                    return Err(validation(
                        t.origin.clone(),
                        format!(
                            "task '{}' has {} Q entries; it has {dim} components",
                            t.name,
                            v.len()
                        ),
                    ));
                }
            };
            if let Some(i) = tasks.iter().position(|s| s.name == t.name) {
                if tasks[i].kind != t.kind {
                    return Err(validation(
                        t.origin.clone(),
                        format!(
                            "task '{}' is a {} task here but a {} task in stage '{}' (name one of them with .named(\"...\"))",
                            t.name,
                            kind_name(&t.kind),
                            kind_name(&tasks[i].kind),
                            first_seen[i]
                        ),
                    ));
                }
                if tasks[i].q_diag != q {
                    return Err(validation(
                        t.origin.clone(),
                        format!(
                            "task '{}' has Q {:?} here but {:?} in stage '{}': Q is fixed for a run (change the weight instead)",
                            t.name, q, tasks[i].q_diag, first_seen[i]
                        ),
                    ));
                }
            } else {
                ids.push((t.name.clone(), TaskId(tasks.len()), t.kind));
                tasks.push(TaskSpec {
                    name: t.name.clone(),
                    kind: t.kind,
                    q_diag: q,
                });
                first_seen.push(st.name.clone());
            }
        }
    }
    let id_of = |name: &str| {
        ids.iter()
            .find(|(n, _, _)| n == name)
            .map(|(_, id, _)| *id)
            .expect("task registered above")
    };

    let n = def.stages.len();
    let mut stages: Vec<Stage> = Vec::with_capacity(n);
    let mut start_time: Option<f64> = Some(0.0);
    for i in 0..n {
        let st = &def.stages[i];
        let next = def.stages.get(i + 1);
        if i == 0 {
            match &st.start {
                Some(StartDef::Time(t)) if t.abs() > TIME_EPS => {
                    return Err(validation(
                        st.key_origin("start"),
                        format!(
                            "the first stage '{}' starts with the behaviour: remove start: {t}",
                            st.name
                        ),
                    ));
                }
                Some(StartDef::When(_)) => {
                    return Err(validation(st.key_origin("start"), format!("the first stage '{}' cannot wait for a condition: nothing runs before it", st.name)));
                }
                _ => {}
            }
        }
        if st.duration.is_some() && st.until.is_some() {
            return Err(validation(
                st.key_origin("end_when"),
                format!(
                    "stage '{}' has both duration and end_when: give one (end_when with a timeout)",
                    st.name
                ),
            ));
        }
        if st.until.is_some() && st.timeout.is_none() {
            return Err(validation(
                st.key_origin("end_when"),
                format!(
                    "stage '{}' ends on a condition: add timeout: <seconds>",
                    st.name
                ),
            ));
        }
        if st.timeout.is_some() && st.until.is_none() {
            return Err(validation(
                st.key_origin("timeout"),
                format!(
                    "stage '{}' has a timeout but no end_when condition",
                    st.name
                ),
            ));
        }
        let cond = |c: &CondDef, at: Origin| resolve_condition(c, st, &ids, &at);
        let end = match (st.duration, &st.until, next.map(|n| &n.start)) {
            (_, Some(_), Some(Some(StartDef::Time(t)))) => {
                let nx = next.expect("matched Some");
                return Err(validation(
                    nx.key_origin("start"),
                    format!("stage '{}' starts at {t} s, but stage '{}' ends on a condition: remove start or end '{}' with a duration", nx.name, st.name, st.name),
                ));
            }
            (_, Some(_), Some(Some(StartDef::When(_)))) => {
                let nx = next.expect("matched Some");
                return Err(validation(
                    nx.key_origin("start"),
                    format!("stage '{}' waits for a condition, but stage '{}' already ends on its end_when: keep one", nx.name, st.name),
                ));
            }
            (d, None, Some(Some(StartDef::Time(t)))) => {
                let nx = next.expect("matched Some");
                let Some(s) = start_time else {
                    return Err(validation(
                        nx.key_origin("start"),
                        format!("stage '{}' starts at {t} s, but stage '{}' starts after a condition, so its time is not known: use duration", nx.name, st.name),
                    ));
                };
                if *t <= s + TIME_EPS {
                    return Err(validation(
                        nx.key_origin("start"),
                        format!("stage '{}' starts at {t} s, not after stage '{}' which starts at {s} s: stage times must increase", nx.name, st.name),
                    ));
                }
                if let Some(d) = d {
                    let e = s + d;
                    if e > t + TIME_EPS {
                        return Err(validation(
                            nx.key_origin("start"),
                            format!("stage '{}' starts at {t} s, but stage '{}' runs until {e} s (overlap): shorten '{}' or start '{}' later", nx.name, st.name, st.name, nx.name),
                        ));
                    }
                    if e < t - TIME_EPS {
                        return Err(validation(
                            nx.key_origin("start"),
                            format!("stage '{}' starts at {t} s, but stage '{}' ends at {e} s: nothing runs in between; lengthen '{}' or start '{}' at {e}", nx.name, st.name, st.name, nx.name),
                        ));
                    }
                }
                EndRule::After(t - s)
            }
            (d, None, Some(Some(StartDef::When(w)))) => {
                let nx = next.expect("matched Some");
                let earliest = d.unwrap_or(0.0);
                EndRule::When {
                    condition: cond(&w.condition, nx.key_origin("start"))?,
                    earliest,
                    timeout: earliest + w.timeout,
                    on_timeout: nx.on_timeout,
                }
            }
            (Some(d), None, _) => EndRule::After(d),
            (_, Some(c), _) => EndRule::When {
                condition: cond(c, st.key_origin("end_when"))?,
                earliest: 0.0,
                timeout: st.timeout.expect("checked above"),
                on_timeout: st.on_timeout,
            },
            (None, None, Some(None)) => {
                let nx = next.expect("matched Some");
                return Err(validation(
                    st.origin.clone(),
                    format!("stage '{}' never ends, but stage '{}' follows: give '{}' a duration or an end_when, or a start time to '{}'", st.name, nx.name, st.name, nx.name),
                ));
            }
            (None, None, None) => EndRule::Never,
        };
        start_time = match (&end, start_time) {
            (EndRule::After(d), Some(s)) => Some(s + d),
            _ => None,
        };
        let mut stage_tasks = Vec::with_capacity(st.tasks.len());
        let mut slot = vec![None; tasks.len()];
        for t in &st.tasks {
            let id = id_of(&t.name);
            let (reference, anchor) = match &t.reference {
                RefDef::Ref(r) => (r.clone(), i),
                RefDef::Previous => {
                    let prev: Option<&Stage> = if i > 0 { stages.get(i - 1) } else { None };
                    let Some(prev) = prev else {
                        return Err(validation(
                            t.origin.clone(),
                            format!(
                                "task '{}' uses previous(), but '{}' is the first stage",
                                t.name, st.name
                            ),
                        ));
                    };
                    let Some(pt) = prev.task(id) else {
                        return Err(validation(
                            t.origin.clone(),
                            format!("task '{}' uses previous(), but stage '{}' before it has no task '{}'", t.name, prev.name, t.name),
                        ));
                    };
                    (pt.reference.clone(), pt.anchor)
                }
            };
            slot[id.0] = Some(stage_tasks.len());
            stage_tasks.push(StageTask {
                task: id,
                weight: t.weight,
                reference,
                anchor,
                origin: t.origin.clone(),
            });
        }
        check_reach(st, &stage_tasks, ctx)?;
        let abort_when = st
            .abort_when
            .as_ref()
            .map(|c| cond(c, st.key_origin("abort_when")))
            .transpose()?;
        stages.push(Stage {
            name: st.name.clone(),
            end,
            abort_when,
            tasks: stage_tasks,
            slot,
            on_start: st.on_start.clone(),
            on_end: st.on_end.clone(),
            manipulability_weight: st.manipulability.unwrap_or(def.manipulability),
            allow_contact: st.allow_contact.clone(),
            reject_disturbances: st.reject_disturbances,
            origin: st.origin.clone(),
        });
    }
    Ok(Plan {
        name: def.name,
        tasks,
        stages,
        version: 0,
        files: Vec::new(),
        n_arm,
        n_base_u,
        warnings: Vec::new(),
    })
}

/// The reach-sphere check: every fixed EE keypoint must be within the arm's reach of the shoulder,
/// vertically always, and horizontally when the stage also fixes the base position at that time.
fn check_reach(st: &StageDef, tasks: &[StageTask], ctx: &ScriptContext) -> Result<(), ScriptError> {
    let robot = &ctx.robot;
    if robot.reach_m <= 0.0 {
        return Ok(());
    }
    let shoulder = robot.base_from_shoulder;
    let base_track = tasks.iter().find_map(|t| match &t.reference {
        Reference::Position2(tr) if tr.start.is_some() => Some((t.anchor, tr)),
        _ => None,
    });
    for t in tasks {
        if let Reference::PoseInBase(track) = &t.reference {
            check_reach_in_base(st, t, track, ctx)?;
            continue;
        }
        let Reference::Pose(track) = &t.reference else {
            continue;
        };
        let at = t.origin.clone();
        for (time, pose) in track.keypoints() {
            let p = pose.translation.vector;
            if p.z < -FLOOR_TOLERANCE_M {
                return Err(validation(
                    at.clone(),
                    format!(
                        "keypoint ({:.3}, {:.3}, {:.3}) at {} s in stage '{}' is below the floor (z = 0): the EE cannot go there",
                        p.x, p.y, p.z, short(time), st.name
                    ),
                ));
            }
            let dz = p.z - shoulder.z;
            if dz.abs() > robot.reach_m {
                return Err(validation(
                    at.clone(),
                    format!(
                        "keypoint ({:.3}, {:.3}, {:.3}) at {} s in stage '{}' is out of reach: {:.3} m {} the shoulder (at {:.3} m); the arm reaches {:.3} m",
                        p.x,
                        p.y,
                        p.z,
                        short(time),
                        st.name,
                        dz.abs(),
                        if dz > 0.0 { "above" } else { "below" },
                        shoulder.z,
                        robot.reach_m
                    ),
                ));
            }
            if let Some((anchor, base)) = base_track {
                if anchor == t.anchor {
                    let b = base.at(time, &nalgebra::Vector2::zeros());
                    let horizontal = (p.xy() - b).norm() - shoulder.xy().norm();
                    let allowed = (robot.reach_m * robot.reach_m - dz * dz).max(0.0).sqrt();
                    if horizontal > allowed + 1e-9 {
                        return Err(validation(
                            at,
                            format!(
                                "keypoint ({:.3}, {:.3}, {:.3}) at {} s in stage '{}' is out of reach: {:.3} m from the base reference ({:.3}, {:.3}); the arm reaches {:.3} m there",
                                p.x, p.y, p.z, short(time), st.name, horizontal + shoulder.xy().norm(), b.x, b.y, allowed + shoulder.xy().norm()
                            ),
                        ));
                    }
                }
            }
        }
    }
    Ok(())
}

/// How far below the floor an EE keypoint may lie (rounding), m.
const FLOOR_TOLERANCE_M: f64 = 1e-3;

/// Base-relative EE keypoints are checked against the reach sphere itself: the base moves with them.
fn check_reach_in_base(
    st: &StageDef,
    t: &StageTask,
    track: &Track<nalgebra::Isometry3<f64>>,
    ctx: &ScriptContext,
) -> Result<(), ScriptError> {
    let robot = &ctx.robot;
    for (time, pose) in track.keypoints() {
        let p = pose.translation.vector;
        let d = (p - robot.base_from_shoulder).norm();
        if d > robot.reach_m + 1e-9 {
            return Err(validation(
                t.origin.clone(),
                format!(
                    "keypoint ({:.3}, {:.3}, {:.3}) in the base frame at {} s in stage '{}' is out of reach: {:.3} m from the shoulder; the arm reaches {:.3} m",
                    p.x, p.y, p.z, short(time), st.name, d, robot.reach_m
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_content_hash_is_fnv1a() {
        // published FNV-1a 64 test vectors
        assert_eq!(fnv1a(FNV_OFFSET, b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(FNV_OFFSET, b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a(FNV_OFFSET, b"foobar"), 0x8594_4171_f739_67e8);
    }
}
