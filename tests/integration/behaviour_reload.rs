//! Hot reload in a running closed loop (kinematic backend): `wbmpc run --watch` keeps the robot
//! running while the behaviour file is edited; the edited stage takes over at the stage boundary,
//! a broken edit is rejected with its file:line:col and the run goes on to finish.
use crate::common::{panda, wbmpc};
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::mpsc;
use std::sync::Arc;
use std::time::Duration;
use wbmpc_behaviour::{BehaviourEngine, RobotInfo, ScriptContext, StaticFrames};

fn behaviour(version: &str, second: &str) -> String {
    format!(
        "print(\"{version} loaded\");\nlet b = behaviour(\"reload\");\nb.stage(\"hold\", #{{ duration: 3.5, tasks: [ee_pose(hold()).weight(1)] }});\nb.stage(\"{second}\", #{{ duration: 2, tasks: [ee_pose(hold()).weight(1)] }});\nb\n"
    )
}

/// Save like an editor: a temp file renamed over the original.
fn save(path: &Path, text: &str) {
    let tmp = path.with_extension("rhai~");
    std::fs::write(&tmp, text).unwrap();
    std::fs::rename(&tmp, path).unwrap();
}

fn version_of(path: &Path) -> String {
    let ctx = ScriptContext::new(
        RobotInfo::from_model(&panda()),
        Arc::new(StaticFrames::new()),
        vec![],
    );
    BehaviourEngine::new(ctx)
        .compile_file(path)
        .unwrap()
        .version_hex()
}

fn wait_for(lines: &mpsc::Receiver<String>, what: &str, log: &mut Vec<String>) {
    loop {
        match lines.recv_timeout(Duration::from_secs(120)) {
            Ok(l) => {
                let hit = l.contains(what);
                log.push(l);
                if hit {
                    return;
                }
            }
            Err(_) => panic!("no '{what}' from the run; it printed:\n{}", log.join("\n")),
        }
    }
}

#[test]
fn an_edit_takes_over_at_the_stage_boundary_and_a_broken_edit_is_rejected() {
    let dir: PathBuf = std::env::temp_dir().join(format!("wbmpc-reload-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let dir = dir.canonicalize().unwrap();
    let file = dir.join("reload.rhai");
    std::fs::write(&file, behaviour("v1", "second")).unwrap();
    let v1 = version_of(&file);
    let out = dir.join("run");
    let mut child = wbmpc()
        .args([
            "run",
            file.to_str().unwrap(),
            // paced in real time by default: there is time to edit
            "--watch",
            "--max-duration-s",
            "20",
            "--out",
            out.to_str().unwrap(),
        ])
        // script `print` is logged with target "script": the test follows the compiles through it;
        // the run's notes (hot reloads) are on by default, as here
        .env("RUST_LOG", "warn,script=info,run=info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, lines) = mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for l in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    let mut stdout = child.stdout.take().unwrap();
    let stdout_thread = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stdout.read_to_string(&mut s);
        s
    });
    let mut log = Vec::new();
    wait_for(&lines, "v1 loaded", &mut log);
    std::thread::sleep(Duration::from_millis(500)); // the watcher starts right after the compile
                                                    // the edit renames the second stage: it is what runs after the boundary at 3.5 s
    save(&file, &behaviour("v2", "second_v2"));
    let v2 = version_of(&file);
    wait_for(&lines, "v2 loaded", &mut log);
    std::thread::sleep(Duration::from_millis(300));
    // a broken edit: rejected, the run goes on with the plan it has
    save(&file, "let b = behaviour(\"reload\");\nb.stage(\"hold\", #{ duraton: 3, tasks: [ee_pose(hold())] });\nb\n");
    wait_for(&lines, "hot reload rejected", &mut log);
    // undoing the broken edit restores the running plan: said so, nothing swapped
    save(&file, &behaviour("v2", "second_v2"));
    wait_for(&lines, "fixed, running plan unchanged", &mut log);
    wait_for(
        &lines,
        "takes over at t = 3.50 s in stage 'second_v2'",
        &mut log,
    );
    let status = child.wait().unwrap();
    log.extend(lines.try_iter());
    let text = log.join("\n");
    assert!(text.contains("[watch] watching"), "{text}");
    assert!(text.contains("running in real time"), "{text}");
    assert!(
        text.contains(&format!("hot reload: plan {v2} accepted")),
        "{text}"
    );
    assert!(
        !text.contains('\u{1b}'),
        "ANSI codes in piped output:\n{text}"
    );
    let printed = stdout_thread.join().unwrap();
    assert!(
        status.success(),
        "run failed:\n{printed}\n{}",
        log.join("\n")
    );
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["success"], true, "{m}");
    assert_eq!(m["end_reason"], "finished");
    let pace = m["realtime_factor"].as_f64().unwrap();
    assert!(
        (0.8..1.1).contains(&pace),
        "--watch ran at {pace}x real time"
    );
    let stages: Vec<(String, f64)> = m["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["name"].as_str().unwrap().to_string(),
                s["start_s"].as_f64().unwrap(),
            )
        })
        .collect();
    assert_eq!(stages.len(), 2, "{stages:?}");
    assert_eq!(stages[0], ("hold".to_string(), 0.0));
    assert_eq!(
        stages[1].0, "second_v2",
        "the edited stage runs after the boundary"
    );
    assert!((stages[1].1 - 3.5).abs() < 0.02, "{stages:?}");
    let versions: Vec<&str> = m["plan_versions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(versions, [format!("{v1}@0.00s"), format!("{v2}@3.50s")]);
    let diagnostics: Vec<&str> = m["diagnostics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let rejected = format!("hot reload rejected, the running plan continues: {}:2:20: unknown key 'duraton' in stage 'hold'", file.display());
    assert!(
        diagnostics.iter().any(|d| d.contains(&rejected)),
        "{diagnostics:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
