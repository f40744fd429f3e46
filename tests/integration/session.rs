//! The runtime's `Session` driven in-process, as an embedding program would: `allow_contact` applied by
//! the session itself, the RTI split giving the numbers of the unsplit tick, plan swaps from code,
//! settings and measurements refused by name, and the `embed` example agreeing with `wbmpc run`.
use crate::common::{root, wbmpc};
use std::path::PathBuf;
use wbmpc_behaviour::SwapMode;
use wbmpc_runtime::{
    run_to_end, Measurement, Project, RunOptions, Session, SessionError, SessionSettings,
};
use wbmpc_sim::{KinematicSim, SimBackend};

fn project() -> Project {
    Project::at(root()).unwrap()
}

fn behaviour(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("wbmpc-session-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("{name}.rhai"));
    std::fs::write(&p, text).unwrap();
    p
}

/// The base driven at the crate of the `obstacles` world (footprint 0.8 x 0.5 m at (2.0, 1.1), 0.6 m
/// tall, or `height_m`), with and without `allow_contact: ["crate"]`; returns the base's closest
/// approach to the crate's centre.
fn drive_into_the_crate(allow: bool, height_m: f64) -> f64 {
    let p = project();
    let robot = p.robot("panda-diffdrive").unwrap();
    let text = std::fs::read_to_string(root().join("sim/worlds/obstacles.toml")).unwrap();
    let resized = "size_m = [0.8, 0.5, 0.6]";
    assert!(
        text.contains(resized),
        "the crate of sim/worlds/obstacles.toml"
    );
    let world_file = std::env::temp_dir().join(format!(
        "wbmpc-session-{}-crate-{height_m}.toml",
        std::process::id()
    ));
    std::fs::write(
        &world_file,
        text.replace(resized, &format!("size_m = [0.8, 0.5, {height_m}]")),
    )
    .unwrap();
    let world = p.world(world_file.to_str().unwrap()).unwrap();
    let allow_key = if allow {
        r#"allow_contact: ["crate"],"#
    } else {
        ""
    };
    let file = behaviour(
        &format!("into-{allow}-{height_m}"),
        &format!(
            r#"// drive the base onto the crate's centre
let b = behaviour("into_the_crate");
b.stage("drive", #{{ duration: 12.0, {allow_key}
    tasks: [base_position(line_to(vec2(2.0, 1.1), 8.0)).weight(50.0), posture("ready").weight(1.0)] }});
b"#
        ),
    );
    let plan = p.compile(&file, &robot, &world).unwrap();
    let mut session =
        Session::new(robot.clone(), &world, plan, SessionSettings::default()).unwrap();
    let mut sim = KinematicSim::new(robot, 10);
    let mut closest = f64::INFINITY;
    let out = run_to_end(
        &mut session,
        &mut sim,
        RunOptions {
            max_duration_s: 13.0,
            ..RunOptions::default()
        },
        &mut |r| {
            closest = closest.min(((r.x[0] - 2.0).powi(2) + (r.x[1] - 1.1).powi(2)).sqrt());
            assert_eq!(
                r.allowed_contacts,
                if allow {
                    vec!["crate".to_string()]
                } else {
                    vec![]
                }
            );
        },
    )
    .unwrap();
    assert_eq!(
        out.metrics.end_reason, "finished",
        "{:?}",
        out.metrics.diagnostics
    );
    closest
}

#[test]
fn the_session_applies_allow_contact_to_its_collision_constraints() {
    // a low crate (0.3 m, below the arm's shapes): only the base meets it
    let refused = drive_into_the_crate(false, 0.3);
    let allowed = drive_into_the_crate(true, 0.3);
    // the crate's half-width is 0.25 m and the base's spheres have a radius: kept well outside
    assert!(
        refused > 0.4,
        "the crate is a constraint: closest {refused} m"
    );
    assert!(allowed < 0.05, "the crate is allowed: closest {allowed} m");
    // a crate as tall as the arm's first links: allow_contact lets the base touch it, not the arm,
    // which stops the base short (0.47 m measured)
    let tall = drive_into_the_crate(true, 0.6);
    assert!(
        tall > 0.3,
        "the arm keeps away from an allowed crate: closest {tall} m"
    );
}

/// One run of reach.rhai on the kinematic simulator, with the preparation before each measurement
/// from the predicted state (`split`), or without `prepare` at all (every tick prepared inside
/// `feedback` from the measurement): every record's state, command and status.
fn reach_records(split: bool) -> Vec<(Vec<f64>, Vec<f64>, &'static str)> {
    let p = project();
    let robot = p.robot("panda-diffdrive").unwrap();
    let world = p.world("empty").unwrap();
    let plan = p.compile("behaviours/reach.rhai", &robot, &world).unwrap();
    let mut session =
        Session::new(robot.clone(), &world, plan, SessionSettings::default()).unwrap();
    let mut sim = KinematicSim::new(robot, 10);
    let mut m = sim.reset(session.start_state()).unwrap();
    let mut out = Vec::new();
    let tick_s = session.tick_s();
    for _ in 0..300 {
        let o = session.feedback(&m).unwrap();
        out.push((
            o.record.x.clone(),
            o.record.u.clone(),
            o.record.status_name(),
        ));
        let cmd = o.command.clone();
        if split {
            session.prepare(m.t + tick_s);
        }
        m = sim.step(&cmd, tick_s).unwrap();
    }
    out
}

#[test]
fn preparing_from_the_prediction_gives_the_commands_of_preparing_from_the_measurement() {
    let (split, late) = (reach_records(true), reach_records(false));
    assert_eq!(split.len(), late.len());
    let mut worst = 0.0f64;
    for (k, (a, b)) in split.iter().zip(&late).enumerate() {
        assert_eq!(a.2, b.2, "tick {k}");
        for (x, y) in a.1.iter().zip(&b.1) {
            worst = worst.max((x - y).abs());
        }
    }
    // the plan sampled at the predicted state differs from the one sampled at the measurement only in
    // what the upcoming stages take from the state now: here nothing, so the commands agree
    assert!(worst < 1e-9, "largest command difference {worst}");
    assert!(split.iter().all(|r| r.2 == "solved"));
}

#[test]
fn a_swapped_plan_takes_over_and_one_that_does_not_fit_is_refused() {
    let p = project();
    let robot = p.robot("panda-diffdrive").unwrap();
    let world = p.world("empty").unwrap();
    let plan = p.compile("behaviours/reach.rhai", &robot, &world).unwrap();
    let first = plan.version_hex();
    let mut session =
        Session::new(robot.clone(), &world, plan, SessionSettings::default()).unwrap();
    let mut sim = KinematicSim::new(robot.clone(), 10);
    let mut m = sim.reset(session.start_state()).unwrap();
    let other = behaviour(
        "other_tasks",
        "let b = behaviour(\"drive\");\nb.stage(\"go\", #{ duration: 2.0, tasks: [base_position(hold()).weight(1.0)] });\nb",
    );
    let other = p.compile(&other, &robot, &world).unwrap();
    let higher = {
        let text = std::fs::read_to_string(root().join("behaviours/reach.rhai")).unwrap();
        let edited = text.replace("vec3(1.3, 0.2, 0.7)", "vec3(1.3, 0.2, 0.8)");
        assert_ne!(edited, text);
        p.compile(behaviour("reach_higher", &edited), &robot, &world)
            .unwrap()
    };
    for tick in 0..50 {
        if tick == 10 {
            let e = session
                .swap_plan(other.clone(), SwapMode::Immediately)
                .unwrap_err();
            assert!(matches!(e, SessionError::Swap(_)), "{e}");
        }
        if tick == 20 {
            session
                .swap_plan(higher.clone(), SwapMode::Immediately)
                .unwrap();
        }
        let o = session.feedback(&m).unwrap();
        if tick == 10 {
            let d = &o.record.diagnostics;
            assert!(d.iter().any(|d| d.message.contains("rejected")), "{d:?}");
        }
        let cmd = o.command.clone();
        session.prepare(m.t + 0.01);
        m = sim.step(&cmd, 0.01).unwrap();
    }
    // the refused plan never ran; the edited one took over in the running stage
    let versions: Vec<&str> = session
        .plan_versions()
        .iter()
        .map(|(v, _)| v.as_str())
        .collect();
    assert_eq!(versions, [first.as_str(), higher.version_hex().as_str()]);
    assert_eq!(session.stage(), "reach");
}

#[test]
fn bad_settings_and_measurements_are_refused_by_name() {
    let p = project();
    let robot = p.robot("panda-diffdrive").unwrap();
    let world = p.world("empty").unwrap();
    let plan = p.compile("behaviours/reach.rhai", &robot, &world).unwrap();
    let bad = SessionSettings {
        horizon: 100_000,
        ..SessionSettings::default()
    };
    let e = Session::new(robot.clone(), &world, plan.clone(), bad)
        .err()
        .unwrap();
    assert!(e.to_string().contains("'horizon'"), "{e}");
    let mut session =
        Session::new(robot.clone(), &world, plan, SessionSettings::default()).unwrap();
    let short = Measurement::new(0.0, nalgebra::DVector::zeros(3));
    let e = session.feedback(&short).unwrap_err();
    assert!(e.to_string().contains("has 10"), "{e}");
    // a NaN state is the controller's to handle: it holds, then stops safely; no panic
    let mut nan = Measurement::new(0.0, session.start_state().clone());
    nan.x[4] = f64::NAN;
    let r = session.feedback(&nan).unwrap().record.clone();
    assert_ne!(r.mode, wbmpc_core::solver::ControlMode::Tracking);
}

#[test]
fn the_embed_example_ends_with_the_error_of_wbmpc_run() {
    let exe = std::env::current_exe().unwrap();
    let examples = exe.parent().unwrap().parent().unwrap().join("examples");
    let out = std::process::Command::new(examples.join("embed"))
        .current_dir(root())
        .output()
        .expect("the embed example is built with the tests");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let embedded: f64 = text
        .split("final EE error ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{text}"));
    let dir = std::env::temp_dir().join(format!("wbmpc-session-embed-{}", std::process::id()));
    let run = wbmpc()
        .args([
            "run",
            "behaviours/reach.rhai",
            "--sim",
            "kinematic",
            "--no-record",
            "--out",
        ])
        .arg(&dir)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    let cli = m["ee_position_error_m"]["final"].as_f64().unwrap();
    assert!(
        (embedded - cli).abs() < 1e-9,
        "embed {embedded} m, wbmpc run {cli} m"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A pick-and-place written the obvious way: each stage moves the EE along a line to a point and ends on
/// `ee_error_below` alone. The condition compares with the stage's target (the line's end), not the point
/// moving along it, so every stage runs until the EE is there: the EE passes within 1 cm of every point.
#[test]
fn stages_ending_on_ee_error_below_alone_pass_through_every_point() {
    let p = project();
    let robot = p.robot("panda-diffdrive").unwrap();
    let world = p.world("empty").unwrap();
    let file = behaviour(
        "pick_and_place",
        r#"// pick at A, place at B, back over A: each stage ends when the EE is at its point
let start = ee();
let a = pose(vec3(0.9, 0.3, 0.5), start.rotation);
let b = pose(vec3(0.9, -0.3, 0.7), start.rotation);
let pick = behaviour("pick_and_place");
pick.stage("to_a", #{ tasks: [ee_pose(line_to(a, 2.0)).weight(10.0)], end_when: ee_error_below(0.01), timeout: 15.0 });
pick.stage("to_b", #{ tasks: [ee_pose(line_to(b, 2.0)).weight(10.0)], end_when: ee_error_below(0.01), timeout: 15.0 });
pick.stage("back", #{ tasks: [ee_pose(line_to(a, 2.0)).weight(10.0)], end_when: ee_error_below(0.01), timeout: 15.0 });
pick"#,
    );
    let plan = p.compile(&file, &robot, &world).unwrap();
    let mut session =
        Session::new(robot.clone(), &world, plan, SessionSettings::default()).unwrap();
    let mut sim = KinematicSim::new(robot, 10);
    let points = [[0.9, 0.3, 0.5], [0.9, -0.3, 0.7]];
    let mut closest = [f64::INFINITY; 2];
    let out = run_to_end(
        &mut session,
        &mut sim,
        RunOptions {
            max_duration_s: 50.0,
            ..RunOptions::default()
        },
        &mut |r| {
            for (c, q) in closest.iter_mut().zip(&points) {
                let d = (0..3)
                    .map(|i| (r.ee_position[i] - q[i]).powi(2))
                    .sum::<f64>();
                *c = c.min(d.sqrt());
            }
        },
    )
    .unwrap();
    let m = &out.metrics;
    assert_eq!(m.end_reason, "finished", "{:?}", m.diagnostics);
    assert!(m.success, "{:?}", m.diagnostics);
    let names: Vec<&str> = m.stages.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["to_a", "to_b", "back"]);
    for s in &m.stages {
        // each line takes 2 s: a stage that ended before its line did would not have been there
        assert!(
            s.end_s - s.start_s >= 2.0,
            "{} lasted {:.2} s",
            s.name,
            s.end_s - s.start_s
        );
    }
    assert!(
        closest.iter().all(|c| *c < 0.01),
        "closest approach to A, B: {closest:?} m"
    );
}

/// The stdlib's way to a pose on a diff-drive base: `base::drive_to` in one stage, `base::turn_to` in
/// the next, reaches a goal whose yaw is 90 degrees off the direction of travel (`drive_to_pose`,
/// turning while it drives, does not: a new user's trial).
#[test]
fn a_diff_drive_base_drives_to_a_pose_then_turns_with_the_stdlib() {
    let p = project();
    let robot = p.robot("panda-diffdrive").unwrap();
    let world = p.world("empty").unwrap();
    let file = behaviour(
        "drive-then-turn",
        r#"import "base" as base;
let b = behaviour("drive_then_turn");
b.stage("drive", #{ end_when: base_error_below(0.02), timeout: 12.0, on_timeout: "abort",
    tasks: [posture_hold().weight(1.0), base::drive_to(vec2(1.5, 0.0), 5.0, 50.0)] });
b.stage("turn", #{ duration: 5.0, tasks: [posture_hold().weight(1.0)] + base::turn_to(deg(90), 3.0, 50.0) });
b"#,
    );
    let plan = p.compile(&file, &robot, &world).unwrap();
    let mut session =
        Session::new(robot.clone(), &world, plan, SessionSettings::default()).unwrap();
    let mut sim = KinematicSim::new(robot, 10);
    let mut last = Vec::new();
    let out = run_to_end(&mut session, &mut sim, RunOptions::default(), &mut |r| {
        last = r.x.clone()
    })
    .unwrap();
    assert!(out.metrics.success, "{:?}", out.metrics.diagnostics);
    let (dx, dy) = (last[0] - 1.5, last[1]);
    assert!(dx.hypot(dy) < 0.03, "base at ({}, {})", last[0], last[1]);
    let yaw_err = (last[2] - std::f64::consts::FRAC_PI_2).abs();
    assert!(yaw_err < 0.03, "heading {} rad", last[2]);
}
