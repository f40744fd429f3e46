//! The pybullet backend against the real simulator (sim/wbmpc_sim). The venv is created by sim/setup_venv.sh when
//! missing (PybulletSim::start runs it), so nothing here is skipped.
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::{DVector, Vector3};
use wbmpc_core::model::RobotModel;
use wbmpc_core::world::{World, WorldJoints, DOOR_HINGE};
use wbmpc_sim::{Command, GripperCommand, PybulletConfig, PybulletSim, SimBackend, SimError};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

fn sim_dir() -> PathBuf {
    repo().join("sim")
}

fn world(name: &str) -> PathBuf {
    sim_dir().join("worlds").join(format!("{name}.toml"))
}

fn model() -> Arc<RobotModel> {
    Arc::new(RobotModel::load(&sim_dir().join("robots/panda-diffdrive.toml")).expect("robot loads"))
}

fn start(world_name: &str) -> PybulletSim {
    PybulletSim::start(model(), &PybulletConfig::new(sim_dir(), world(world_name)))
        .expect("simulator starts")
}

fn alive(pid: u32) -> bool {
    // a reaped child has no /proc entry; a zombie would still show "Z"
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat.split_whitespace().nth(2) != Some("Z"),
        Err(_) => false,
    }
}

fn hold(model: &RobotModel, x: &DVector<f64>, wheels: [f64; 2]) -> Command {
    let mut u = DVector::zeros(model.nu());
    u[0] = wheels[0];
    u[1] = wheels[1];
    Command {
        u,
        x_ref: x.clone(),
        gripper: GripperCommand::Hold,
    }
}

#[test]
fn open_loop_wheel_commands_move_the_base_as_the_model_says() {
    let m = model();
    let mut sim = start("empty");
    assert_eq!(sim.hello().pybullet_version, "3.2.7");
    let x0 = m.default_state();
    let s0 = sim.reset(&x0).unwrap();
    assert!((s0.x.clone() - &x0).norm() < 1e-9);
    // 2 rad/s on both wheels for 1 s: v = R w = 0.2 m/s straight ahead
    let mut s = s0;
    for _ in 0..100 {
        s = sim.step(&hold(&m, &x0, [2.0, 2.0]), 0.01).unwrap();
    }
    assert!((s.t - 1.0).abs() < 1e-9);
    assert!((s.x[0] - 0.2).abs() < 0.01, "x = {}", s.x[0]);
    assert!(
        s.x[1].abs() < 0.005 && s.x[2].abs() < 0.01,
        "drifted: {:?}",
        &s.x.as_slice()[..3]
    );
    // turn on the spot: omega = R / L (wr - wl) = 0.1 / 0.5 * 2 = 0.4 rad/s for 1 s
    let x_turn = s.x.clone();
    for _ in 0..100 {
        s = sim.step(&hold(&m, &x_turn, [-1.0, 1.0]), 0.01).unwrap();
    }
    assert!((s.x[2] - 0.4).abs() < 0.04, "theta = {}", s.x[2]);
    assert!(
        (s.x[0] - 0.2).abs() < 0.02 && s.x[1].abs() < 0.02,
        "the base moved while turning: {:?}",
        &s.x.as_slice()[..3]
    );
    // the arm held its reference all along
    for j in 0..m.n_arm() {
        assert!(
            (s.x[3 + j] - x0[3 + j]).abs() < 0.01,
            "joint {j} at {}",
            s.x[3 + j]
        );
    }
    // the wheels touching the floor are not reported as contacts
    assert!(s.contacts.is_empty(), "{:?}", s.contacts);
    let rtt = (0..50).map(|_| sim.ping().unwrap()).min().unwrap();
    assert!(
        rtt < Duration::from_millis(1),
        "protocol round trip {rtt:?}"
    );
}

#[test]
fn mismatched_robot_gives_a_clear_error() {
    let dir = std::env::temp_dir().join(format!("wbmpc-mismatch-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let urdf = std::fs::read_to_string(sim_dir().join("robots/panda_diffdrive.urdf")).unwrap();
    let changed = urdf.replacen(
        r#"lower="-3.1416" upper="0.0""#,
        r#"lower="-3.0" upper="0.0""#,
        1,
    );
    assert_ne!(urdf, changed);
    std::fs::write(dir.join("panda_diffdrive.urdf"), changed).unwrap();
    std::fs::copy(
        sim_dir().join("robots/panda-diffdrive.toml"),
        dir.join("panda-diffdrive.toml"),
    )
    .unwrap();
    let config =
        PybulletConfig::new(sim_dir(), world("empty")).sim_robot(dir.join("panda-diffdrive.toml"));
    let err = PybulletSim::start(model(), &config)
        .err()
        .expect("a mismatch");
    let text = err.to_string();
    eprintln!("mismatch: {text}");
    assert!(matches!(err, SimError::Mismatch(_)), "{text}");
    assert!(
        text.contains("panda_joint4") && text.contains("-3.1416") && text.contains("-3"),
        "{text}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_hung_simulator_is_killed_within_its_deadline() {
    let config = PybulletConfig::new(sim_dir(), world("empty"))
        .env("WBMPC_SIM_FAULT", "hang-on-step")
        .reply_timeout(Duration::from_millis(400));
    let m = model();
    let mut sim = PybulletSim::start(m.clone(), &config).unwrap();
    let pid = sim.pid();
    let x0 = m.default_state();
    sim.reset(&x0).unwrap();
    let t0 = Instant::now();
    let err = sim.step(&hold(&m, &x0, [0.0, 0.0]), 0.01).unwrap_err();
    let took = t0.elapsed();
    eprintln!("hung: {err} (after {took:?})");
    assert!(
        matches!(err, SimError::Timeout { deadline_ms: 400, pid: p } if p == pid),
        "{err}"
    );
    assert!(took < Duration::from_millis(1500), "took {took:?}");
    assert!(!alive(pid), "pid {pid} still running");
    assert!(err.to_string().contains("400 ms"), "{err}");
    // later calls fail fast with the reason instead of hanging again
    let again = sim.step(&hold(&m, &x0, [0.0, 0.0]), 0.01).unwrap_err();
    assert!(again.to_string().contains("no longer usable"), "{again}");
}

#[test]
fn a_hung_start_is_killed_within_its_deadline() {
    let config = PybulletConfig::new(sim_dir(), world("empty"))
        .env("WBMPC_SIM_FAULT", "hang-on-start")
        .start_timeout(Duration::from_millis(800));
    let t0 = Instant::now();
    let err = PybulletSim::start(model(), &config)
        .err()
        .expect("a timeout");
    assert!(
        t0.elapsed() < Duration::from_secs(4),
        "took {:?}",
        t0.elapsed()
    );
    let SimError::Timeout { pid, .. } = err else {
        panic!("{err}")
    };
    assert!(!alive(pid));
}

#[test]
fn a_dead_simulator_is_reported_with_its_stderr() {
    let config =
        PybulletConfig::new(sim_dir(), world("empty")).env("WBMPC_SIM_FAULT", "die-on-step");
    let m = model();
    let mut sim = PybulletSim::start(m.clone(), &config).unwrap();
    let pid = sim.pid();
    let x0 = m.default_state();
    sim.reset(&x0).unwrap();
    let t0 = Instant::now();
    let err = sim.step(&hold(&m, &x0, [0.0, 0.0]), 0.01).unwrap_err();
    eprintln!("dead: {err} (after {:?})", t0.elapsed());
    assert!(t0.elapsed() < Duration::from_secs(3));
    match &err {
        SimError::Crashed {
            status,
            stderr_tail,
        } => {
            assert!(status.contains('3'), "{status}");
            assert!(
                stderr_tail.contains("injected fault die-on-step"),
                "{stderr_tail}"
            );
        }
        other => panic!("{other}"),
    }
    assert!(!alive(pid));
}

#[test]
fn drop_leaves_nothing_running() {
    let sim = start("empty");
    let pid = sim.pid();
    assert!(alive(pid));
    drop(sim);
    assert!(!alive(pid), "pid {pid} survived the drop");
}

#[test]
fn bad_world_file_gives_one_line_reason_and_fix() {
    let path = std::env::temp_dir().join(format!("wbmpc-bad-world-{}.toml", std::process::id()));
    std::fs::write(
        &path,
        "format = 1\nname = \"x\"\n[floor]\nfriction = -1.0\n",
    )
    .unwrap();
    let err = PybulletSim::start(model(), &PybulletConfig::new(sim_dir(), &path))
        .err()
        .unwrap();
    let text = err.to_string();
    eprintln!("bad world: {text}");
    assert!(
        text.contains("floor.friction") && text.contains("fix:"),
        "{text}"
    );
    assert!(!text.contains('\n'), "{text}");
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn missing_python_gives_reason_and_fix() {
    let config = PybulletConfig::new(sim_dir(), world("empty")).python("/nonexistent/python3.11");
    let text = PybulletSim::start(model(), &config)
        .err()
        .unwrap()
        .to_string();
    eprintln!("missing python: {text}");
    assert!(
        text.contains("/nonexistent/python3.11") && text.contains("fix:"),
        "{text}"
    );
    assert!(!text.contains('\n'), "{text}");
}

#[test]
fn missing_pybullet_gives_reason_and_fix() {
    // a bare venv: Python without pybullet
    let dir = std::env::temp_dir().join(format!("wbmpc-bare-venv-{}", std::process::id()));
    let venv_python = wbmpc_sim::pybullet::venv_python(&sim_dir()).unwrap();
    let ok = std::process::Command::new(&venv_python)
        .args(["-m", "venv", "--without-pip"])
        .arg(&dir)
        .status()
        .unwrap()
        .success();
    assert!(ok);
    let bare = dir.join("bin/python");
    let config = PybulletConfig::new(sim_dir(), world("empty")).python(&bare);
    let text = PybulletSim::start(model(), &config)
        .err()
        .unwrap()
        .to_string();
    eprintln!("missing pybullet: {text}");
    assert!(
        text.contains("pybullet is not installed") && text.contains("setup_venv.sh"),
        "{text}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_commands_are_refused_and_the_sim_stays_usable() {
    let m = model();
    let mut sim = start("empty");
    let x0 = m.default_state();
    sim.reset(&x0).unwrap();
    let mut cmd = hold(&m, &x0, [0.0, 0.0]);
    cmd.u[4] = f64::NAN;
    assert!(matches!(
        sim.step(&cmd, 0.01),
        Err(SimError::InvalidCommand(_))
    ));
    // out of limits: refused by the simulator itself, with the joint's name
    let mut cmd = hold(&m, &x0, [0.0, 0.0]);
    cmd.x_ref[3 + 3] = 0.5; // panda_joint4 upper limit is 0
    let err = sim.step(&cmd, 0.01).unwrap_err();
    assert!(
        matches!(err, SimError::InvalidCommand(_)) && err.to_string().contains("panda_joint4"),
        "{err}"
    );
    let mut cmd = hold(&m, &x0, [50.0, 0.0]);
    cmd.gripper = GripperCommand::Close;
    assert!(sim
        .step(&cmd, 0.01)
        .unwrap_err()
        .to_string()
        .contains("wheel speed"));
    assert!(sim.step(&hold(&m, &x0, [0.0, 0.0]), 0.0105).is_err());
    assert!(sim
        .apply_force("no_such_link", [1.0, 0.0, 0.0], 0.1)
        .is_err());
    let s = sim.step(&hold(&m, &x0, [0.0, 0.0]), 0.01).unwrap();
    assert!(
        (s.t - 0.01).abs() < 1e-12,
        "refused commands advanced time to {}",
        s.t
    );
    assert!(sim
        .apply_force("panda_hand", [0.0, 0.0, -20.0], 0.1)
        .unwrap());
}

#[test]
fn door_frames_from_physics_match_the_engine_world() {
    let m = model();
    let mut sim = start("door");
    let world = World::load(world("door")).unwrap();
    let mut x0 = m.default_state();
    x0[0] = -1.0;
    for angle in [0.0, 0.8] {
        let s = sim.reset_with(&x0, &[(DOOR_HINGE, angle)]).unwrap();
        let joints = WorldJoints::from_pairs(&s.world_joints);
        assert!((joints.get(DOOR_HINGE).unwrap() - angle).abs() < 1e-9);
        let frames = sim.frames().unwrap();
        for name in ["door/hinge", "door/handle"] {
            let physics = frames.iter().find(|(n, _)| n == name).unwrap().1;
            let engine = world.frame(name, &joints).unwrap();
            let dp = (physics.translation.vector - engine.translation.vector).norm();
            assert!(dp < 1e-6, "{name} at {angle} rad: {dp} m apart");
            assert!(
                physics.rotation.angle_to(&engine.rotation) < 1e-6,
                "{name} at {angle} rad"
            );
        }
        // the door shape the distance field sees contains the handle's grasp point's neighbourhood correctly
        let handle = world.frame("door/handle", &joints).unwrap();
        let approach = handle.translation.vector - handle.rotation * Vector3::z() * 0.10;
        let d = world.distance_2d(&nalgebra::Point2::new(approach.x, approach.y), &joints);
        assert!(
            d > 0.05 && d < 0.12,
            "pre-grasp point is {d} m from the door"
        );
    }
    // the closer runs in physics: released at 0.8 rad the door swings shut
    let mut s = sim.reset_with(&x0, &[(DOOR_HINGE, 0.8)]).unwrap();
    for _ in 0..300 {
        s = sim.step(&hold(&m, &x0, [0.0, 0.0]), 0.01).unwrap();
    }
    let angle = s
        .world_joints
        .iter()
        .find(|(n, _)| n == DOOR_HINGE)
        .unwrap()
        .1;
    assert!(
        angle < 0.1 && angle > -0.002,
        "door at {angle} rad after 3 s"
    );
    let frame = sim.camera(64, 48).unwrap();
    assert_eq!(frame.rgb.len(), 64 * 48 * 3);
}

/// 2D bounding box of a footprint shape.
fn shape_aabb(s: &wbmpc_core::world::Shape2) -> ([f64; 2], [f64; 2]) {
    use wbmpc_core::world::Shape2;
    match s {
        Shape2::Circle { center, radius } => (
            [center.x - radius, center.y - radius],
            [center.x + radius, center.y + radius],
        ),
        Shape2::Box {
            center,
            half_extents,
            yaw,
        } => {
            let (sn, cs) = yaw.sin_cos();
            let hx = half_extents.x * cs.abs() + half_extents.y * sn.abs();
            let hy = half_extents.x * sn.abs() + half_extents.y * cs.abs();
            (
                [center.x - hx, center.y - hy],
                [center.x + hx, center.y + hy],
            )
        }
        Shape2::Segment { a, b, radius } => (
            [a.x.min(b.x) - radius, a.y.min(b.y) - radius],
            [a.x.max(b.x) + radius, a.y.max(b.y) + radius],
        ),
    }
}

#[test]
fn footprints_match_the_physics_bodies() {
    // Bullet pads AABBs by its collision margin (~4 mm for boxes, more for cylinders): allow 3 cm outside, none in
    const PAD: f64 = 0.03;
    let m = model();
    for (name, angles) in [("obstacles", vec![0.0]), ("door", vec![0.0, 0.6, 1.5])] {
        let mut sim =
            PybulletSim::start(m.clone(), &PybulletConfig::new(sim_dir(), world(name))).unwrap();
        let w = World::load(world(name)).unwrap();
        let mut x0 = m.default_state();
        x0[0] = -2.0;
        for angle in angles {
            let joints: Vec<(&str, f64)> = if w.door.is_some() {
                vec![(DOOR_HINGE, angle)]
            } else {
                vec![]
            };
            let s = sim.reset_with(&x0, &joints).unwrap();
            let shapes = w.shapes_2d(&WorldJoints::from_pairs(&s.world_joints));
            let mut boxes: Vec<([f64; 2], [f64; 2])> = shapes.iter().map(shape_aabb).collect();
            if w.door.is_some() {
                // the handle link is the bar and its standoffs: one body in physics, two footprints here
                let standoff = boxes.pop().unwrap();
                let bar = boxes.pop().unwrap();
                boxes.push((
                    [bar.0[0].min(standoff.0[0]), bar.0[1].min(standoff.0[1])],
                    [bar.1[0].max(standoff.1[0]), bar.1[1].max(standoff.1[1])],
                ));
            }
            let physics = sim.aabbs().unwrap();
            assert_eq!(physics.len(), boxes.len(), "{name}: {physics:?}");
            for (p, (lo, hi)) in physics.iter().zip(&boxes) {
                for i in 0..2 {
                    assert!(
                        p.lo[i] <= lo[i] + 1e-6 && p.lo[i] >= lo[i] - PAD && p.hi[i] >= hi[i] - 1e-6 && p.hi[i] <= hi[i] + PAD,
                        "{name} at {angle} rad: '{}' is {:?}..{:?} in physics but {lo:?}..{hi:?} here",
                        p.name,
                        p.lo,
                        p.hi
                    );
                }
            }
        }
    }
}

/// Resolved-rate control of the EE position with the engine's kinematics, closing the loop on pybullet's measured
/// state: the engine's model and the physics agree, and the arm's joint controller tracks the commands.
#[test]
fn reach_a_target_and_back_with_the_engine_kinematics() {
    use nalgebra::{DMatrix, Matrix3, Vector3 as V3};
    use wbmpc_core::model::KinematicsData;
    let m = model();
    let mut sim = start("empty");
    // drive somewhere first so base pose conversions matter: forward and turning
    let mut s = sim.reset(&m.default_state()).unwrap();
    for _ in 0..150 {
        let x = s.x.clone();
        s = sim.step(&hold(&m, &x, [2.0, 3.0]), 0.01).unwrap();
    }
    let braking = s.x.clone();
    for _ in 0..50 {
        s = sim.step(&hold(&m, &braking, [0.0, 0.0]), 0.01).unwrap();
    }
    let settle = s.x.clone();
    // the physics' EE frame equals the engine's FK of the measured state
    let physics_ee = |sim: &mut PybulletSim| {
        sim.frames()
            .unwrap()
            .into_iter()
            .find(|(n, _)| n == m.ee_link())
            .unwrap()
            .1
    };
    let ee = physics_ee(&mut sim);
    let engine_ee = m.world_from_ee(s.x.as_slice());
    let d = (ee.translation.vector - engine_ee.translation.vector).norm();
    eprintln!(
        "engine FK vs physics EE: {d:.2e} m, {:.2e} rad",
        ee.rotation.angle_to(&engine_ee.rotation)
    );
    // what remains is the floor contact's penetration (~10 um)
    assert!(
        d < 1e-4,
        "engine FK and physics disagree by {d} m at {:?}",
        s.x.as_slice()
    );
    assert!(ee.rotation.angle_to(&engine_ee.rotation) < 1e-4);

    let base = world_from_base_of(&s.x);
    let start_p = engine_ee.translation.vector;
    let target = base * nalgebra::Point3::new(0.55, -0.25, 1.05);
    let mut data = KinematicsData::new(&m);
    let mut jac = DMatrix::zeros(6, m.nx());
    let n = m.n_arm();
    for (goal, label) in [(target.coords, "target"), (start_p, "back")] {
        for _ in 0..400 {
            let x = s.x.clone();
            let ee = m.ee_jacobian(x.as_slice(), &mut data, &mut jac);
            let err: V3<f64> = goal - ee.translation.vector;
            let jp = jac.view((0, 3), (3, n)).into_owned();
            let jjt: Matrix3<f64> = &jp * jp.transpose() + Matrix3::identity() * 1e-4;
            let v = err * 2.0;
            let v = if v.norm() > 0.3 {
                v * (0.3 / v.norm())
            } else {
                v
            };
            let qd = jp.transpose() * jjt.try_inverse().unwrap() * v;
            let mut u = DVector::zeros(m.nu());
            let mut x_ref = x.clone();
            for j in 0..n {
                let lim = 0.5 * m.arm_joints()[j].velocity;
                let w = qd[j].clamp(-lim, lim);
                u[2 + j] = w;
                x_ref[3 + j] = x[3 + j] + w * 0.01;
            }
            s = sim
                .step(
                    &Command {
                        u,
                        x_ref,
                        gripper: GripperCommand::Hold,
                    },
                    0.01,
                )
                .unwrap();
        }
        let reached = physics_ee(&mut sim).translation.vector;
        let e = (reached - goal).norm();
        eprintln!("reach {label}: EE error {e:.4} m (physics)");
        assert!(e < 0.02, "{label}: EE error {e} m");
        // the base held still while the arm moved
        eprintln!("base moved by {:?}", (&s.x - &settle).rows(0, 3).as_slice());
        assert!((s.x[0] - settle[0]).abs() < 0.01 && (s.x[2] - settle[2]).abs() < 0.01);
    }
}

fn world_from_base_of(x: &DVector<f64>) -> nalgebra::Isometry3<f64> {
    wbmpc_core::model::world_from_base(x[0], x[1], x[2])
}

#[test]
fn gui_without_a_display_gives_reason_and_fix() {
    let config = PybulletConfig::new(sim_dir(), world("empty"))
        .gui(true)
        .env("DISPLAY", "");
    let text = PybulletSim::start(model(), &config)
        .err()
        .unwrap()
        .to_string();
    assert!(text.contains("DISPLAY") && text.contains("fix:"), "{text}");
}

/// The omni robot file written as its comment says (no wheel keys) through the real server: it used to crash at the
/// start (an infinite wheel speed in the hello); the base follows a sideways twist.
#[test]
fn omni_base_strafes_through_the_real_server() {
    let m = Arc::new(
        RobotModel::load(&sim_dir().join("robots/panda-omni.toml")).expect("omni robot loads"),
    );
    let mut sim = PybulletSim::start(m.clone(), &PybulletConfig::new(sim_dir(), world("empty")))
        .expect("the omni simulator starts");
    assert_eq!(sim.hello().base.kind, "omni");
    let x0 = m.default_state();
    sim.reset(&x0).unwrap();
    let mut u = DVector::zeros(m.nu());
    u[1] = 0.5; // vy, base frame
    let cmd = Command {
        u,
        x_ref: x0.clone(),
        gripper: GripperCommand::Hold,
    };
    let mut s = None;
    for _ in 0..100 {
        s = Some(sim.step(&cmd, 0.01).unwrap());
    }
    let x = s.unwrap().x;
    assert!(
        (x[1] - 0.5).abs() < 0.01 && x[0].abs() < 0.005 && x[2].abs() < 0.005,
        "after 1 s at vy = 0.5 m/s the base is at ({:.4}, {:.4}, {:.4})",
        x[0],
        x[1],
        x[2]
    );
}

/// Regression: the simulator refused references 1e-3 rad past a limit while the engine accepted
/// measured states 0.05 rad past it, so the controller's own command (its plan starts at the
/// measured state) was refused. Both sides now use JOINT_LIMIT_TOLERANCE_RAD.
#[test]
fn a_reference_within_the_shared_limit_tolerance_is_accepted_and_one_past_it_refused() {
    let tol = wbmpc_core::model::JOINT_LIMIT_TOLERANCE_RAD;
    let m = model();
    let mut sim = start("empty");
    let x0 = m.default_state();
    sim.reset(&x0).unwrap();
    let j = 3; // panda_joint4
    let upper = m.arm_joints()[j].upper;
    let mut cmd = Command::hold_at(&x0, m.nu());
    cmd.x_ref[3 + j] = upper + 0.8 * tol;
    sim.step(&cmd, 0.01)
        .expect("a reference within the tolerance is accepted");
    cmd.x_ref[3 + j] = upper + 1.2 * tol;
    let err = sim.step(&cmd, 0.01).expect_err("refused");
    assert!(matches!(err, SimError::InvalidCommand(_)), "{err}");
    assert!(err.to_string().contains("panda_joint4"), "{err}");
    // a refused command leaves the simulator answering (what the loop's safe stop relies on)
    cmd.x_ref[3 + j] = upper;
    sim.step(&cmd, 0.01).expect("still answering");
}
