//! `wbmpc run` under faults: SIGINT / SIGTERM brake the robot and end the run cleanly (metrics.json,
//! an MCAP with its footer read back by the Python `mcap` package, no simulator left); a second
//! SIGINT exits at once and the MCAP keeps all but its last second; a recorder that fails mid-run
//! keeps metrics.json; a signal during `wbmpc experiment` ends it after the run in progress braked and
//! wrote its metrics.json; every bad value exits 2 naming its flag; a failed door check exits 1; a
//! simulator that cannot start exits 3.
use crate::common::{venv_python, wbmpc};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wbmpc-faults-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn metrics(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("metrics.json")).expect("metrics.json");
    serde_json::from_str(&text).unwrap()
}

/// A started `wbmpc run` and the wall time of each stderr line it prints.
struct Running {
    child: Child,
    lines: mpsc::Receiver<(Instant, String)>,
    seen: Vec<String>,
}

fn start(args: &[&str], out: &Path) -> Running {
    start_command("run", args, out)
}

/// `wbmpc COMMAND ARGS --out OUT`, started.
fn start_command(command: &str, args: &[&str], out: &Path) -> Running {
    let mut child = wbmpc()
        .arg(command)
        .args(args)
        .arg("--out")
        .arg(out)
        .env("WBMPC_VENV_PYTHON", venv_python())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, lines) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { return };
            if tx.send((Instant::now(), line)).is_err() {
                return;
            }
        }
    });
    Running {
        child,
        lines,
        seen: Vec::new(),
    }
}

impl Running {
    /// Wait for the first tick (the progress line of its first stage); when it was printed.
    fn first_tick(&mut self) -> Instant {
        let deadline = Instant::now() + Duration::from_secs(60);
        while Instant::now() < deadline {
            if let Ok((at, line)) = self.lines.recv_timeout(Duration::from_millis(100)) {
                let first = line.contains("[run] t =");
                self.seen.push(line);
                if first {
                    return at;
                }
            }
        }
        let _ = self.child.kill();
        panic!("no tick within 60 s: {:#?}", self.seen);
    }

    fn signal(&self, name: &str) {
        let ok = std::process::Command::new("kill")
            .arg(format!("-{name}"))
            .arg(self.child.id().to_string())
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill -{name}");
    }

    /// Wait for the exit (at most `limit`); its code and how long it took.
    fn exit(&mut self, limit: Duration) -> (Option<i32>, Duration) {
        let t0 = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                while let Ok((_, line)) = self.lines.recv_timeout(Duration::from_millis(200)) {
                    self.seen.push(line);
                }
                return (status.code(), t0.elapsed());
            }
            if t0.elapsed() > limit {
                let _ = self.child.kill();
                panic!("no exit within {limit:?}: {:#?}", self.seen);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// The processes whose parent is this run (the pybullet simulator).
    fn children(&self) -> Vec<u32> {
        let me = self.child.id();
        std::fs::read_dir("/proc")
            .unwrap()
            .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
            .filter(|pid| {
                std::fs::read_to_string(format!("/proc/{pid}/stat"))
                    .ok()
                    .and_then(|s| {
                        // pid (comm) state ppid ...: comm may hold spaces, so split after ')'
                        let rest = &s[s.rfind(')')? + 1..];
                        rest.split_whitespace().nth(1)?.parse::<u32>().ok()
                    })
                    == Some(me)
            })
            .collect()
    }
}

/// A process that is gone (or a zombie nobody waits for any more) within 3 s.
fn gone(pid: u32) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) {
        match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
            Err(_) => return true,
            Ok(s)
                if s[s.rfind(')').unwrap_or(0) + 1..]
                    .trim_start()
                    .starts_with('Z') =>
            {
                return true
            }
            Ok(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
    false
}

/// The recording read by the Python `mcap` package: the indexed reader (footer and summary) when
/// `indexed`, else the streaming reader, which reads a file cut short up to its cut.
fn read_mcap(path: &Path, indexed: bool) -> Value {
    const SCRIPT: &str = r#"
import json, sys
path, indexed = sys.argv[1], sys.argv[2] == "1"
out = {"joint_states": 0, "last_t": None, "footer": False, "error": None, "summary_messages": None}
if indexed:
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        r = make_reader(f)
        s = r.get_summary()
        out["summary_messages"] = s.statistics.message_count if s and s.statistics else None
        for _, ch, m in r.iter_messages():
            if ch.topic == "/robot/joint_states":
                out["joint_states"] += 1
                out["last_t"] = m.log_time / 1e9
        out["footer"] = s is not None
else:
    from mcap.stream_reader import StreamReader
    from mcap.records import Channel, Message, Footer
    topics = {}
    try:
        with open(path, "rb") as f:
            for rec in StreamReader(f).records:
                if isinstance(rec, Channel):
                    topics[rec.id] = rec.topic
                elif isinstance(rec, Message) and topics.get(rec.channel_id) == "/robot/joint_states":
                    out["joint_states"] += 1
                    out["last_t"] = rec.log_time / 1e9
                elif isinstance(rec, Footer):
                    out["footer"] = True
    except Exception as e:
        out["error"] = f"{type(e).__name__}: {e}"
print(json.dumps(out))
"#;
    let out = std::process::Command::new(venv_python())
        .arg("-c")
        .arg(SCRIPT)
        .arg(path)
        .arg(if indexed { "1" } else { "0" })
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python mcap reader: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The checks every cleanly interrupted run must pass.
fn assert_interrupted_cleanly(dir: &Path, signal: &str) {
    let m = metrics(dir);
    assert_eq!(m["success"], false, "{m}");
    assert_eq!(m["end_reason"], format!("interrupted: {signal}"));
    let notes = m["diagnostics"].to_string();
    assert!(notes.contains("safe stop: at rest"), "{notes}");
    // the braking after the signal is the run's, not a failed solve
    assert_eq!(m["solver_failures"], 0, "{m}");
    let mcap = read_mcap(&dir.join("run.mcap"), true);
    assert_eq!(mcap["footer"], true, "{mcap}");
    assert_eq!(mcap["joint_states"], m["ticks"], "{mcap} vs {m}");
    assert_eq!(m["recording"]["mcap"]["ticks_recorded"], m["ticks"]);
}

#[test]
fn sigint_and_sigterm_brake_the_robot_and_end_the_run_cleanly() {
    for (signal, code) in [("INT", 130), ("TERM", 143)] {
        let dir = tmp(&format!("kin-{signal}"));
        let mut run = start(&["reach", "--realtime"], &dir);
        run.first_tick();
        std::thread::sleep(Duration::from_millis(800));
        run.signal(signal);
        let (exit, took) = run.exit(Duration::from_secs(20));
        assert_eq!(exit, Some(code), "{:#?}", run.seen);
        eprintln!("SIG{signal} (kinematic): exit {code} {took:?} after the signal");
        assert_interrupted_cleanly(&dir, &format!("SIG{signal}"));
        // the reach was under way: the controls were braked on the ramp, not cut
        let m = metrics(&dir);
        assert!(m["duration_s"].as_f64().unwrap() > 0.5, "{m}");
    }
}

#[test]
fn a_signal_during_an_experiment_ends_it_with_the_runs_metrics_written() {
    let dir = tmp("experiment");
    let mut exp = start_command("experiment", &["transition", "--sim", "kinematic"], &dir);
    exp.first_tick();
    std::thread::sleep(Duration::from_millis(300));
    exp.signal("TERM");
    let (exit, took) = exp.exit(Duration::from_secs(20));
    assert_eq!(exit, Some(143), "{:#?}", exp.seen);
    eprintln!("SIGTERM (experiment): exit 143 {took:?} after the signal");
    let run = dir.join("transition/runs/wbmpc");
    let m = metrics(&run);
    assert_eq!(m["end_reason"], "interrupted: SIGTERM", "{m}");
    assert_eq!(m["success"], false);
    assert!(
        !dir.join("transition/report.md").exists(),
        "no report from a cut experiment"
    );
    let said = exp.seen.join("\n");
    assert!(
        said.contains("interrupted by SIGTERM") && said.contains("runs/wbmpc"),
        "{said}"
    );
}

#[test]
fn sigint_on_a_pybullet_run_brakes_writes_everything_and_reaps_the_simulator() {
    let dir = tmp("pyb-INT");
    let mut run = start(&["reach", "--sim", "pybullet"], &dir);
    run.first_tick();
    std::thread::sleep(Duration::from_millis(1000));
    let sims = run.children();
    assert_eq!(sims.len(), 1, "one simulator child: {sims:?}");
    run.signal("INT");
    let (exit, took) = run.exit(Duration::from_secs(30));
    assert_eq!(exit, Some(130), "{:#?}", run.seen);
    eprintln!("SIGINT (pybullet): exit 130 {took:?} after the signal");
    assert!(gone(sims[0]), "simulator pid {} is still running", sims[0]);
    assert_interrupted_cleanly(&dir, "SIGINT");
}

#[test]
fn a_second_sigint_exits_at_once_and_the_mcap_keeps_all_but_its_last_second() {
    let dir = tmp("twice");
    // a far target: the base is still driving when the first signal comes, so its paced safe stop
    // takes longer than the 50 ms to the second signal (two signals sent back to back can reach the
    // process as one, and a robot nearly at rest stops in one tick: both made this test flaky)
    let mut run = start(
        &[
            "reach",
            "--target",
            "4,0,0.6",
            "--reach-s",
            "20",
            "--realtime",
            "--max-duration-s",
            "30",
        ],
        &dir,
    );
    let first = run.first_tick();
    std::thread::sleep(Duration::from_millis(3000));
    let sent = Instant::now();
    run.signal("INT");
    std::thread::sleep(Duration::from_millis(50));
    run.signal("INT");
    let (exit, took) = run.exit(Duration::from_secs(10));
    assert_eq!(exit, Some(130), "{:#?}", run.seen);
    assert!(took < Duration::from_secs(1), "{took:?}");
    // paced to real time: the run had reached about this far when it was killed
    let reached_s = (sent - first).as_secs_f64();
    let mcap = read_mcap(&dir.join("run.mcap"), false);
    let last_t = mcap["last_t"].as_f64().unwrap_or(0.0);
    eprintln!(
        "second SIGINT: exit after {took:?}; the MCAP holds ticks up to t = {last_t:.2} s of {reached_s:.2} s ({mcap})"
    );
    assert!(
        last_t >= reached_s - 1.0,
        "ticks to {last_t} s of {reached_s} s: {mcap}"
    );
    assert_eq!(mcap["footer"], false, "killed before the footer: {mcap}");
    // wbmpc's own reader shows what was written, and says that the file ends early
    let out = wbmpc()
        .arg("replay")
        .arg(dir.join("run.mcap"))
        .output()
        .unwrap();
    let text = crate::common::output_text(&out);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("the recording is unreadable after")
            || text.contains("the recording ends early (no footer)"),
        "{text}"
    );
}

/// The disk fills up mid-run: files may not grow past 300 kB (`ulimit -f`, with SIGXFSZ ignored so
/// a write past it fails with EFBIG, as on a full disk). The MCAP header fits, the ticks soon do not;
/// metrics.json (a few kB) still is written, complete, and the run's outcome is unchanged.
#[test]
fn a_recorder_that_fails_mid_run_keeps_metrics_json_and_says_what_was_lost() {
    let dir = tmp("full");
    let out = std::process::Command::new("bash")
        .arg("-c")
        .arg(r#"trap "" XFSZ; ulimit -f 300; exec "$@""#)
        .arg("bash")
        .arg(env!("CARGO_BIN_EXE_wbmpc"))
        .args(["run", "reach", "--reach-s", "1", "--out"])
        .arg(&dir)
        .current_dir(crate::common::root())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(
        stderr.contains("incomplete or missing") && stderr.contains("metrics.json is complete"),
        "{stderr}"
    );
    let mcap_bytes = std::fs::metadata(dir.join("run.mcap")).unwrap().len();
    assert!(mcap_bytes <= 300 * 1024, "{mcap_bytes}");
    let m = metrics(&dir);
    assert_eq!(m["success"], true, "{m}");
    assert_eq!(
        m["ticks"], 101,
        "t = 0 .. 1 s, the tick that ends the run included"
    );
    assert!(m["diagnostics"].to_string().contains("incomplete"), "{m}");
    // no temporary file is left beside it
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.contains(".tmp")), "{names:?}");
}

#[test]
fn every_bad_value_exits_2_naming_its_flag() {
    let dir = tmp("bad");
    for (args, want) in [
        (&["--max-duration-s", "0"][..], "--max-duration-s 0"),
        (&["--max-duration-s", "-5"], "--max-duration-s -5"),
        (&["--max-duration-s", "nan"], "--max-duration-s NaN"),
        (&["--max-duration-s", "inf"], "--max-duration-s inf"),
        (&["--horizon", "0"], "--horizon 0"),
        (&["--horizon", "100000"], "--horizon 100000"),
        (&["--video-fps", "0"], "--video-fps 0"),
        (&["--reach-s", "-1"], "--reach-s -1"),
        (&["--reach-speed", "nan"], "--reach-speed NaN"),
        (
            &["--manipulability-weight", "-1"],
            "--manipulability-weight -1",
        ),
        (&["--controller", "ik-wbc", "--ik-gain", "0"], "--ik-gain 0"),
        (
            &["--dump-qp", "/tmp/x", "--dump-qp-every", "0"],
            "--dump-qp-every 0",
        ),
        (&["--push", "1,base_lnk,0,60,0,0.5"], "link 'base_lnk'"),
        (
            &["--push", "1,base_link,0,60,0,0"],
            "push '1,base_link,0,60,0,0'",
        ),
        (&["--target", "1,nan,0.5"], "--target: '1,nan,0.5'"),
    ] {
        let out = wbmpc()
            .arg("run")
            .args(args)
            .arg("--out")
            .arg(&dir)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    // nothing ran: no run folder content
    assert!(!dir.join("metrics.json").exists());
    let out = wbmpc()
        .args(["bench", "--horizon", "100000"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--horizon 100000"));
    // a reach and back that never reached its target is not a success
    let out = wbmpc()
        .args(["run", "reach", "--and-back", "--reach-s", "1e-9", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(metrics(&dir)["success"], false);
}

#[test]
fn a_simulator_that_dies_mid_run_exits_3_with_metrics_written() {
    let dir = tmp("pyb-dies");
    let mut run = start(&["reach", "--sim", "pybullet"], &dir);
    run.first_tick();
    std::thread::sleep(Duration::from_millis(500));
    let sims = run.children();
    assert_eq!(sims.len(), 1, "one simulator child: {sims:?}");
    let killed = std::process::Command::new("kill")
        .args(["-KILL", &sims[0].to_string()])
        .status()
        .unwrap()
        .success();
    assert!(killed);
    let (exit, _) = run.exit(Duration::from_secs(30));
    assert_eq!(exit, Some(3), "the environment failed: {:#?}", run.seen);
    let m = metrics(&dir);
    assert!(
        m["end_reason"].as_str().unwrap().starts_with("sim_error"),
        "{}",
        m["end_reason"]
    );
    assert_eq!(m["success"], false);
}

#[test]
fn an_unwritable_run_folder_or_a_simulator_that_cannot_start_exits_3_before_the_run() {
    let dir = tmp("env");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let out = wbmpc()
        .args(["run", "reach", "--out"])
        .arg(file.join("run"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(err.contains("--out"), "{err}");

    let out = wbmpc()
        .args(["run", "reach", "--sim", "pybullet", "--out"])
        .arg(dir.join("run"))
        .env_remove("WBMPC_VENV_PYTHON")
        .env("WBMPC_VENV", dir.join("no-venv"))
        .env("WBMPC_PYTHON", "/bin/false")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(err.contains("simulator failed to start"), "{err}");
}

/// A behaviour that finishes content in the door world without going through the door: the door
/// check fails, so the run does.
#[test]
fn a_door_run_whose_door_check_fails_exits_1() {
    let dir = tmp("door");
    std::fs::create_dir_all(&dir).unwrap();
    let script = dir.join("stay.rhai");
    std::fs::write(
        &script,
        r#"// stay: hold the EE where it starts for 0.3 s, then finish. World: door.
import "arm" as arm;
let start = ee();
let b = behaviour("stay");
b.stage("stay", #{ duration: 0.3, tasks: [arm::hold_at(start, 1.0)] });
b
"#,
    )
    .unwrap();
    let out = wbmpc()
        .arg("run")
        .arg(&script)
        .args(["--world", "door", "--out"])
        .arg(dir.join("run"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    let m = metrics(&dir.join("run"));
    assert_eq!(m["end_reason"], "finished");
    assert_eq!(m["door"]["success"], false);
    assert_eq!(m["success"], false);
    assert!(stdout.contains("FAILED"), "{stdout}");
}
