//! `wbmpc ros2` end to end over loopback DDS, no ROS install: the node and `wbmpc ros2-robot` as two
//! processes (the reach ends where the same run without ROS ends), and the node against a robot played by
//! the test itself (its state stops: the watchdog sends zero velocities within its time and says why;
//! wrong joint names and NaN are refused with a diagnostic). Each test has its own ROS_DOMAIN_ID, so they
//! run in parallel without hearing each other; every wait tolerates the first messages lost to discovery.
use crate::common::{output_text, panda, root, wbmpc};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use wbmpc_ros2::msgs::{Float64MultiArray, JointState, Odometry, TwistStamped};
use wbmpc_ros2::state::StateMessages;
use wbmpc_ros2::{Ros2Config, Ros2Node};
use wbmpc_runtime::{run_to_end, Project, RunOptions, Session, SessionSettings};
use wbmpc_sim::{KinematicSim, SimBackend};

fn out_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wbmpc-ros2-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn metrics(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap()
}

/// `wbmpc ros2 ARGS --out DIR` on `domain`: its exit code and output.
fn node(domain: u16, args: &[&str], out: &Path) -> (Option<i32>, String) {
    let o = wbmpc()
        .arg("ros2")
        .args(args)
        .arg("--out")
        .arg(out)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .output()
        .unwrap();
    (o.status.code(), output_text(&o))
}

/// The end effector's position at whole-body state `x`.
fn ee(x: &[f64]) -> nalgebra::Vector3<f64> {
    panda().world_from_ee(x).translation.vector
}

struct Robot(Child);

impl Robot {
    fn start(domain: u16, args: &[&str]) -> Robot {
        let child = wbmpc()
            .arg("ros2-robot")
            .args(args)
            .env("ROS_DOMAIN_ID", domain.to_string())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        Robot(child)
    }
    /// SIGTERM, then its statistics (the JSON line on stdout).
    fn finish(mut self) -> serde_json::Value {
        let ok = std::process::Command::new("kill")
            .arg("-TERM")
            .arg(self.0.id().to_string())
            .status()
            .unwrap()
            .success();
        assert!(ok);
        let status = self.0.wait().unwrap();
        let (mut out, mut err) = (String::new(), String::new());
        self.0
            .stdout
            .take()
            .unwrap()
            .read_to_string(&mut out)
            .unwrap();
        self.0
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        assert!(status.success(), "ros2-robot: {status}\n{out}{err}");
        serde_json::from_str(out.trim().lines().last().unwrap_or(""))
            .unwrap_or_else(|e| panic!("{e}: {out}{err}"))
    }
}

impl Drop for Robot {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn reach_through_ros2_ends_within_1mm_of_the_same_run_without_ros() {
    let domain = 71;
    let robot = Robot::start(domain, &["--sim", "kinematic"]);
    let dir = out_dir("reach");
    // the subject here is the equivalence, not the watchdog: a CI machine running the whole suite on 2
    // cores has left both processes unscheduled for more than the default 0.2 s
    let config = write_config("reach", "[watchdog]\nstate_timeout_s = 2.0\n");
    let t0 = Instant::now();
    let (code, text) = node(
        domain,
        &[
            "behaviours/reach.rhai",
            "--config",
            config.to_str().unwrap(),
        ],
        &dir,
    );
    let wall_s = t0.elapsed().as_secs_f64();
    let served = robot.finish();
    assert_eq!(code, Some(0), "{text}");
    let m = metrics(&dir);
    assert_eq!(m["sim"], "ros2", "{m}");
    assert!(dir.join("run.mcap").exists());
    let ros2 = &m["ros2"];
    let last: Vec<f64> = serde_json::from_value(ros2["last_state"].clone()).unwrap();

    // the same behaviour without ROS, in process
    let project = Project::at(root()).unwrap();
    let model = project.robot("panda-diffdrive").unwrap();
    let world = project.world("empty").unwrap();
    let plan = project
        .compile(root().join("behaviours/reach.rhai"), &model, &world)
        .unwrap();
    let mut session =
        Session::new(model.clone(), &world, plan, SessionSettings::default()).unwrap();
    session.set_start_from(&world);
    let mut sim = KinematicSim::new(model.clone(), 10);
    let plain = run_to_end(
        &mut session,
        &mut sim as &mut dyn SimBackend,
        RunOptions::default(),
        &mut |_| {},
    )
    .unwrap();
    let plain_last = &plain.records.last().unwrap().x;
    let gap_m = (ee(&last) - ee(plain_last)).norm();
    eprintln!(
        "reach over ROS 2: EE {gap_m:.2e} m from the run without ROS; duration {} vs {} s; node latency {}; robot round trip {}; {} late ticks; wall {wall_s:.1} s",
        m["duration_s"], plain.metrics.duration_s, ros2["state_to_command_ms"], served["state_to_command_ms"], served["late"]
    );
    assert!(gap_m < 1e-3, "EE {gap_m} m apart\n{text}");
    assert!(
        (m["duration_s"].as_f64().unwrap() - plain.metrics.duration_s).abs() < 0.05,
        "{m}"
    );
    let median = ros2["state_to_command_ms"]["median"].as_f64().unwrap();
    assert!(median <= 2.0, "state to command median {median} ms: {ros2}");
    assert!(served["on_time"].as_u64().unwrap() > 900, "{served}");
}

/// Messages a thread received, with when.
type Received<T> = Arc<Mutex<Vec<(Instant, T)>>>;

/// A robot played by the test: publishes the start state at 100 Hz (odom, then joint_states) through
/// `edit` (tick, message -> false to stop publishing), and records every command it receives.
struct FakeRobot {
    done: Arc<AtomicBool>,
    /// (when, (twist linear.x, angular.z))
    twists: Received<(f64, f64)>,
    /// (when, arm velocities)
    arms: Received<Vec<f64>>,
    last_state: Arc<Mutex<Option<Instant>>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl FakeRobot {
    fn start(
        domain: u16,
        edit: impl FnMut(u64, &mut JointState) -> bool + Send + 'static,
    ) -> FakeRobot {
        let done = Arc::new(AtomicBool::new(false));
        let twists = Arc::new(Mutex::new(Vec::new()));
        let arms = Arc::new(Mutex::new(Vec::new()));
        let last_state = Arc::new(Mutex::new(None));
        let (d, c, a, l) = (
            done.clone(),
            twists.clone(),
            arms.clone(),
            last_state.clone(),
        );
        let mut edit = edit;
        let thread = std::thread::spawn(move || {
            let config = Ros2Config::default();
            let model = panda();
            let mut node = Ros2Node::new(&config, "_fake_robot", domain).unwrap();
            let q = wbmpc_ros2::config::Qos {
                reliability: wbmpc_ros2::config::Reliability::Reliable,
                depth: 1,
            };
            let js = node
                .publisher_qos::<JointState>(&config.state.joint_states, q)
                .unwrap();
            let odom = node
                .publisher_qos::<Odometry>(&config.state.odom, q)
                .unwrap();
            let cmd = node
                .subscription_qos::<TwistStamped>(&config.command.cmd_vel, q)
                .unwrap();
            let arm = node
                .subscription_qos::<Float64MultiArray>(&config.command.arm_velocity, q)
                .unwrap();
            let mut msgs = StateMessages::new(&model, &config);
            let mut meas = wbmpc_core::Measurement::new(0.0, model.default_state());
            let epoch = wbmpc_ros2::msgs::Time::now().to_nanos();
            let mut publishing = true;
            for k in 0u64.. {
                if d.load(Ordering::SeqCst) {
                    break;
                }
                meas.t = k as f64 * 0.01;
                msgs.update(
                    &meas,
                    wbmpc_ros2::msgs::Time::from_nanos(epoch + k as i64 * 10_000_000),
                );
                if publishing {
                    publishing = edit(k, &mut msgs.joint_state);
                    if publishing {
                        let _ = odom.publish(msgs.odometry.clone());
                        let _ = js.publish(msgs.joint_state.clone());
                        *l.lock().unwrap() = Some(Instant::now());
                    }
                }
                let until = Instant::now() + Duration::from_millis(10);
                while Instant::now() < until {
                    while let Ok(Some((m, _))) = arm.take() {
                        a.lock().unwrap().push((Instant::now(), m.data));
                    }
                    while let Ok(Some((t, _))) = cmd.take() {
                        let twist = (t.twist.linear.x, t.twist.angular.z);
                        c.lock().unwrap().push((Instant::now(), twist));
                    }
                    std::thread::sleep(Duration::from_micros(500));
                }
            }
        });
        FakeRobot {
            done,
            twists,
            arms,
            last_state,
            thread: Some(thread),
        }
    }
}

impl Drop for FakeRobot {
    fn drop(&mut self) {
        self.done.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn write_config(tag: &str, text: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("wbmpc-ros2-{tag}-{}.toml", std::process::id()));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn a_robot_whose_state_stops_is_sent_zero_velocities_within_the_watchdog_time() {
    let domain = 72;
    // 4 s of states, then silence (a robot that stopped publishing); the node starts within ~1 s
    let robot = FakeRobot::start(domain, |k, _| k < 400);
    let dir = out_dir("watchdog");
    // the built-in reach moves the arm fast from the first tick
    let (code, text) = node(domain, &["reach"], &dir);
    assert_eq!(code, Some(1), "{text}");
    let m = metrics(&dir);
    let reason = m["end_reason"].as_str().unwrap();
    assert!(
        reason.contains("watchdog: no valid state on /joint_states within 0.200 s")
            && reason.contains("zero velocities"),
        "{reason}"
    );
    assert_eq!(
        m["ros2"]["watchdog_stop"]
            .as_str()
            .map(|s| s.contains("0.200 s")),
        Some(true),
        "{m}"
    );
    assert!(text.contains("ros2 watchdog: no valid state"), "{text}");
    std::thread::sleep(Duration::from_millis(100));
    let last_state = robot.last_state.lock().unwrap().expect("states published");
    let arms = robot.arms.lock().unwrap().clone();
    let moving = arms
        .iter()
        .filter(|c| c.1.iter().any(|v| v.abs() > 1e-3))
        .count();
    assert!(
        moving > 10,
        "the arm moved before: {moving} of {} commands",
        arms.len()
    );
    let (_, (v, w)) = *robot.twists.lock().unwrap().last().unwrap();
    assert_eq!((v, w), (0.0, 0.0), "the last base command is zero");
    let (at, arm) = arms.last().unwrap().clone();
    assert!(
        arm.iter().all(|q| *q == 0.0),
        "the last arm command is zero: {arm:?}"
    );
    let after = at.duration_since(last_state).as_secs_f64();
    eprintln!(
        "watchdog: zero command {:.0} ms after the last state",
        after * 1e3
    );
    // the watchdog's 0.2 s and the scheduling of a busy 2-core machine
    assert!(after < 0.2 + 0.15, "stopped {after} s after the last state");
}

#[test]
fn wrong_joint_names_and_nan_are_refused_with_a_diagnostic() {
    // another robot's joint names: refused, named; no valid state comes, so the node never starts
    let domain = 73;
    let config = write_config("startup", "[watchdog]\nstartup_timeout_s = 3.0\n");
    let _robot = FakeRobot::start(domain, |_, js| {
        for n in js.name.iter_mut() {
            *n = n.replace("panda_", "fr3_");
        }
        true
    });
    let dir = out_dir("names");
    let (code, text) = node(
        domain,
        &["reach", "--config", config.to_str().unwrap()],
        &dir,
    );
    assert_eq!(code, Some(3), "{text}");
    assert!(
        text.contains("no valid state on /joint_states within 3.000 s")
            && text.contains("no position for arm joint(s) panda_joint1")
            && text.contains("(the message names: fr3_joint1"),
        "{text}"
    );
    drop(_robot);

    // NaN in one joint after 1 s of good states: the robot is stopped at once, the joint named
    let domain = 74;
    let robot = FakeRobot::start(domain, |k, js| {
        if k >= 100 {
            js.position[3] = f64::NAN;
        }
        true
    });
    let dir = out_dir("nan");
    let (code, text) = node(domain, &["reach"], &dir);
    assert_eq!(code, Some(1), "{text}");
    let reason = metrics(&dir)["end_reason"].as_str().unwrap().to_string();
    assert!(
        reason.contains("watchdog: /joint_states: the position of 'panda_joint4' is NaN: the robot was sent zero velocities"),
        "{reason}"
    );
    std::thread::sleep(Duration::from_millis(100));
    let (_, (v, w)) = *robot.twists.lock().unwrap().last().unwrap();
    assert_eq!((v, w), (0.0, 0.0));
    let (_, arm) = robot.arms.lock().unwrap().last().unwrap().clone();
    assert!(arm.iter().all(|q| *q == 0.0), "{arm:?}");
}
