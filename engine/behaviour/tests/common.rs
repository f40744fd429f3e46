//! Shared fixtures: the real panda-diffdrive model, a door world as a frame table, temp folders.
#![allow(dead_code)]
use nalgebra::{DVector, Isometry3, Translation3, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use wbmpc_behaviour::*;
use wbmpc_core::model::RobotModel;
use wbmpc_core::Measurement;

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

pub fn robot() -> RobotInfo {
    let model =
        RobotModel::load(&root().join("sim/robots/panda-diffdrive.toml")).expect("robot loads");
    RobotInfo::from_model(&model)
}

/// A door 2 m ahead: hinge at (2, -0.45, 0) (z up), handle at (2, 0.35, 0.95), facing the robot.
pub fn door_world() -> Arc<StaticFrames> {
    let hinge = Isometry3::from_parts(
        Translation3::new(2.0, -0.45, 0.0),
        UnitQuaternion::identity(),
    );
    // gripper z axis points into the door (+x), as a grasp approach
    let handle = Isometry3::from_parts(
        Translation3::new(2.0, 0.35, 0.95),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2),
    );
    Arc::new(
        StaticFrames::new()
            .with_frame("door/hinge", hinge)
            .with_frame("door/handle", handle)
            .with_joint("door/hinge")
            .with_obstacle("door/leaf")
            .with_obstacle("wall_left")
            .with_door(shipped_door()),
    )
}

/// The shipped door world's door geometry (what `door_geometry()` reports in the fixture).
pub fn shipped_door() -> wbmpc_core::world::Door {
    wbmpc_core::world::World::load(root().join("sim/worlds/door.toml"))
        .expect("door world loads")
        .door
        .expect("the door world has a door")
}

pub fn ctx_with(search: Vec<PathBuf>) -> ScriptContext {
    ScriptContext::new(robot(), door_world(), search)
}

pub fn ctx() -> ScriptContext {
    ctx_with(vec![root().join("stdlib")])
}

pub fn engine() -> BehaviourEngine {
    BehaviourEngine::new(ctx())
}

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// A fresh, canonical temp folder.
pub fn temp_dir(tag: &str) -> PathBuf {
    let n = COUNTER.fetch_add(1, Ordering::SeqCst);
    let dir =
        std::env::temp_dir().join(format!("wbmpc-behaviour-{}-{tag}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir.canonicalize().unwrap()
}

pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    if let Some(parent) = p.parent() {
        std::fs::create_dir_all(parent).unwrap();
    }
    std::fs::write(&p, text).unwrap();
    p
}

/// Compile `text` saved as `<tmp>/<name>`; returns the error message as displayed, or panics.
pub fn compile_err(name: &str, text: &str) -> (PathBuf, String) {
    let dir = temp_dir("err");
    let p = write(&dir, name, text);
    match engine().compile_file(&p) {
        Ok(_) => panic!("{name} compiled but should not"),
        Err(e) => (p, e.to_string()),
    }
}

pub fn compile_ok(name: &str, text: &str) -> Plan {
    let dir = temp_dir("ok");
    let p = write(&dir, name, text);
    engine().compile_file(&p).unwrap_or_else(|e| panic!("{e}"))
}

/// A measurement and EE pose a test can change field by field (`obs.t = 1.0`, `obs.world_from_ee = ..`);
/// `view()` is what the runner takes.
pub struct Obs {
    pub m: Measurement,
    pub world_from_ee: Isometry3<f64>,
}

impl Obs {
    pub fn view(&self) -> Observation<'_> {
        Observation::new(&self.m, self.world_from_ee)
    }
}

impl std::ops::Deref for Obs {
    type Target = Measurement;
    fn deref(&self) -> &Measurement {
        &self.m
    }
}

impl std::ops::DerefMut for Obs {
    fn deref_mut(&mut self) -> &mut Measurement {
        &mut self.m
    }
}

pub fn observation(t: f64, r: &RobotInfo) -> Obs {
    let mut m = Measurement::new(t, r.start_x.clone());
    m.world_joints = vec![("door/hinge".into(), 0.0)];
    Obs {
        m,
        world_from_ee: r.world_from_ee_start,
    }
}

pub fn dvec(v: &[f64]) -> DVector<f64> {
    DVector::from_column_slice(v)
}
