//! Run records: the MCAP file of a short kinematic run read back by an independent reader (the Python
//! `mcap` package), `wbmpc plot` / `wbmpc replay` on it, a consumer held back so the recorder must drop
//! ticks (counted, never waited for), the --record / --no-record / --video options, and a pybullet GIF.
use crate::common::{panda, root, venv_python, wbmpc, wbmpc_ok};
use serde_json::Value;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const PER_TICK: [&str; 9] = wbmpc_record::schema::PER_TICK;
/// The channels in Foxglove's schemas, protobuf-encoded (decoded in Python by foxglove-schemas-protobuf).
const FOXGLOVE: [(&str, &str); 7] = [
    ("/tf", "foxglove.FrameTransforms"),
    ("/tf_static", "foxglove.FrameTransforms"),
    ("/joint_states", "foxglove.JointStates"),
    ("/world/scene", "foxglove.SceneUpdate"),
    ("/mpc/plan", "foxglove.SceneUpdate"),
    ("/diagnostics", "foxglove.Log"),
    ("/camera/chase", "foxglove.CompressedImage"),
];

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wbmpc-record-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn metrics(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap()
}

/// One short kinematic run (reach for 0.5 s, 50 ticks), recorded by default, shared by the tests below.
fn recorded_run() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tmp("short");
        let out = wbmpc()
            .args(["run", "reach", "--reach-s", "0.5", "--out"])
            .arg(&dir)
            .output()
            .unwrap();
        assert!(
            out.status.code() == Some(0) || out.status.code() == Some(1),
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        dir
    })
}

fn python_summary(mcap: &Path) -> Value {
    let out = std::process::Command::new(venv_python())
        .arg(root().join("sim/tests/test_mcap_reader.py"))
        .arg(mcap)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python mcap reader failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_short_kinematic_run_is_read_back_by_the_python_mcap_package() {
    let dir = recorded_run();
    let m = metrics(dir);
    let ticks = m["ticks"].as_u64().unwrap();
    assert_eq!(
        ticks, 51,
        "t = 0 .. 0.5 s: the tick that ends the run is recorded too"
    );
    let rec = &m["recording"]["mcap"];
    assert_eq!(rec["ticks_recorded"].as_u64(), Some(ticks), "{rec}");
    assert_eq!(rec["ticks_dropped"].as_u64(), Some(0));

    let s = python_summary(&dir.join("run.mcap"));
    let topics = &s["topics"];
    for topic in PER_TICK {
        let t = &topics[topic];
        assert_eq!(t["count"].as_u64(), Some(ticks), "{topic}: {t}");
        // the summary section (what Foxglove reads first) agrees with the messages
        assert_eq!(
            s["summary_channel_counts"][topic].as_u64(),
            Some(ticks),
            "{topic}"
        );
    }
    for (topic, schema) in FOXGLOVE {
        if topic == "/camera/chase" {
            continue; // only with --video
        }
        let t = &topics[topic];
        assert_eq!(t["schema"], schema, "{topic}");
        assert_eq!(t["schema_encoding"], "protobuf", "{topic}");
        assert_eq!(t["message_encoding"], "protobuf", "{topic}");
    }
    let names: Vec<(&str, &str)> = [
        ("/robot/joint_states", "wbmpc.JointStates"),
        ("/mpc/solution", "wbmpc.MpcSolution"),
        ("/mpc/weights", "wbmpc.Weights"),
        ("/mpc/task_costs", "wbmpc.TaskCosts"),
        ("/behaviour/stage", "wbmpc.Stage"),
        ("/run/info", "wbmpc.RunInfo"),
        ("/run/summary", "wbmpc.RunSummary"),
    ]
    .into();
    for (topic, schema) in names {
        assert_eq!(topics[topic]["schema"], schema, "{topic}");
        assert_eq!(topics[topic]["schema_encoding"], "jsonschema", "{topic}");
        assert_eq!(topics[topic]["message_encoding"], "json", "{topic}");
    }
    let urdf = &topics["/robot_description"];
    assert_eq!(urdf["schema"], "std_msgs/msg/String");
    assert_eq!(urdf["schema_encoding"], "ros2msg");
    assert_eq!(urdf["message_encoding"], "cdr");
    for topic in wbmpc_record::schema::AT_START {
        assert_eq!(topics[topic]["count"], 1, "{topic}");
    }
    assert_eq!(topics["/run/summary"]["count"], 1);
    // "recording started" + "run ended", and one per diagnostic of the run
    let n_diag = m["diagnostics"].as_array().unwrap().len() as u64;
    assert_eq!(topics["/diagnostics"]["count"].as_u64(), Some(2 + n_diag));
    let total: u64 = 9 * ticks + 4 + 1 + 2 + n_diag;
    assert_eq!(s["message_count"].as_u64(), Some(total));
    // every protobuf message decoded by Foxglove's Python classes, to the same bytes
    let protobuf: u64 = FOXGLOVE
        .iter()
        .filter_map(|(t, _)| topics[*t]["count"].as_u64())
        .sum();
    assert_eq!(s["protobuf_decoded"].as_u64(), Some(protobuf));
    assert_eq!(s["library"], format!("wbmpc {}", env!("CARGO_PKG_VERSION")));
    assert_eq!(s["joint_states_monotonic"], true);
    assert_eq!(
        s["urdf_chars"].as_u64(),
        Some(std::fs::read_to_string(panda().urdf_path()).unwrap().len() as u64),
        "a URDF of primitives is published as it is"
    );

    // /tf: world -> base_link, then every movable joint, the EE reference; /tf_static: the fixed
    // joints and the EE frame. Together: every link from its parent.
    let model = panda();
    let tf = s["first"]["/tf"]["transforms"].as_array().unwrap();
    let statics = s["first"]["/tf_static"]["transforms"].as_array().unwrap();
    assert_eq!(tf.len() + statics.len(), model.n_frames() + 2);
    assert_eq!(tf[0]["parent_frame_id"], "world");
    assert_eq!(tf[0]["child_frame_id"], model.tree().links[0].name.as_str());
    let fixed = model
        .tree()
        .joints
        .iter()
        .filter(|j| !j.kind.is_movable())
        .count();
    assert_eq!(statics.len(), fixed + 1);
    for t in tf.iter().chain(statics) {
        let q = &t["rotation"];
        let norm: f64 = ["x", "y", "z", "w"]
            .iter()
            .map(|k| q[k].as_f64().unwrap_or(0.0).powi(2))
            .sum();
        assert!((norm - 1.0).abs() < 1e-9, "{t}");
    }
    let ee = statics
        .iter()
        .find(|t| t["child_frame_id"] == "ee")
        .unwrap();
    assert_eq!(ee["parent_frame_id"], model.ee_link());
    let joints = s["first"]["/joint_states"]["joints"].as_array().unwrap();
    for (j, info) in joints.iter().zip(model.arm_joints()) {
        assert_eq!(j["name"], info.name.as_str());
    }
    // the plan: 21 knots of predicted EE positions, and the reach's EE reference at every knot
    let plan = s["first"]["/mpc/plan"]["entities"].as_array().unwrap();
    let line = |id: &str| {
        plan.iter().find(|e| e["id"] == id).unwrap()["lines"][0]["points"]
            .as_array()
            .map_or(0, Vec::len)
    };
    assert_eq!(line("plan/ee/predicted"), 21);
    assert_eq!(line("plan/ee/reference"), 21);
    assert_eq!(line("plan/base/predicted"), 21);
}

/// A kinematic run in the door world: the scene has the wall, the leaf in the hinge frame and the
/// handle; the hinge is a transform on /tf, the door frame a static one.
#[test]
fn a_door_world_recording_has_the_door_in_its_scene_and_the_hinge_on_tf() {
    let dir = tmp("door-scene");
    let out = wbmpc()
        .args([
            "run",
            "reach",
            "--reach-s",
            "0.2",
            "--world",
            "door",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(matches!(out.status.code(), Some(0) | Some(1)), "{out:?}");
    let s = python_summary(&dir.join("run.mcap"));
    let scene = s["first"]["/world/scene"]["entities"].as_array().unwrap();
    let ids: Vec<&str> = scene.iter().map(|e| e["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["door/wall", "door/leaf", "door/handle"]);
    assert_eq!(scene[1]["frame_id"], "door/hinge");
    assert_eq!(scene[1]["frame_locked"], true);
    assert_eq!(scene[0]["cubes"].as_array().unwrap().len(), 2);
    let pair = |t: &Value| {
        (
            t["parent_frame_id"].as_str().unwrap().to_string(),
            t["child_frame_id"].as_str().unwrap().to_string(),
        )
    };
    let tf: Vec<_> = s["first"]["/tf"]["transforms"]
        .as_array()
        .unwrap()
        .iter()
        .map(pair)
        .collect();
    assert!(
        tf.contains(&("door/frame".into(), "door/hinge".into())),
        "{tf:?}"
    );
    let statics: Vec<_> = s["first"]["/tf_static"]["transforms"]
        .as_array()
        .unwrap()
        .iter()
        .map(pair)
        .collect();
    assert!(statics.contains(&("world".into(), "door/frame".into())));
}

/// A file of the first recording format (all JSON, written by the wbmpc before the Foxglove protobuf
/// channels: `wbmpc run reach --reach-s 0.05` at 603f6b6) still reads, plots and replays (a newer
/// format than this wbmpc knows is refused: the reader's unit tests).
#[test]
fn format_1_recordings_still_read_and_newer_formats_are_refused_clearly() {
    let old = root().join("tests/data/format1-reach.mcap");
    let rec = wbmpc_record::read_mcap(&old).unwrap();
    assert_eq!(rec.format, 1);
    assert_eq!(rec.data.ticks.len(), 6);
    assert_eq!(rec.diagnostics.len(), 2, "{:?}", rec.diagnostics);
    let out = wbmpc_ok([OsStr::new("replay"), old.as_os_str()]);
    assert!(out.contains("6 ticks") && out.contains("format 1"), "{out}");

    // plot too
    let figs = tmp("format1-figs");
    wbmpc_ok([
        OsStr::new("plot"),
        old.as_os_str(),
        "--out".as_ref(),
        figs.as_os_str(),
    ]);
    assert_png(&figs.join("ee_tracking.png"));
}

#[test]
fn the_recording_reads_back_in_rust_with_the_runs_own_numbers() {
    let dir = recorded_run();
    let m = metrics(dir);
    let rec = wbmpc_record::read_mcap(&dir.join("run.mcap")).unwrap();
    let d = &rec.data;
    assert_eq!(d.ticks.len() as u64, m["ticks"].as_u64().unwrap());
    assert_eq!(d.info.task_names, vec!["ee_pose".to_string()]);
    assert_eq!(d.info.state_names, panda().state_names());
    let last = d.ticks.last().unwrap();
    let r = last.ee_reference.unwrap();
    let err = ((last.ee_position[0] - r[0]).powi(2)
        + (last.ee_position[1] - r[1]).powi(2)
        + (last.ee_position[2] - r[2]).powi(2))
    .sqrt();
    assert!((err - m["ee_position_error_m"]["final"].as_f64().unwrap()).abs() < 1e-12);
    assert_eq!(d.stages()[0].name, "reach");
    assert_eq!(d.ticks[0].weights.len(), d.info.n_knots);
    assert_eq!(
        d.ticks[0].predicted_x.len(),
        d.info.n_knots * d.info.state_names.len()
    );
    assert_eq!(d.metrics.as_ref().unwrap()["ticks"], m["ticks"]);
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    // a blank 1000 x 420 canvas compresses to a few kB; axes, labels and lines make tens of kB
    assert!(
        bytes.len() > 12_000,
        "{} is {} bytes",
        path.display(),
        bytes.len()
    );
}

#[test]
fn plot_renders_every_figure_from_a_run_folder_as_png_and_svg() {
    let dir = recorded_run();
    let png_dir = dir.join("figs-png");
    let stdout = wbmpc_ok([
        OsStr::new("plot"),
        dir.as_os_str(),
        "--out".as_ref(),
        png_dir.as_os_str(),
    ]);
    let listed: Vec<&str> = stdout.lines().collect();
    assert_eq!(listed.len(), 8, "7 figures and the 3-D view: {stdout}");
    let scene = std::fs::read(png_dir.join("scene.png")).unwrap();
    assert!(scene.len() > 20_000, "scene.png is {} bytes", scene.len());
    for name in [
        "ee_tracking",
        "base_tracking",
        "paths_xy",
        "weights",
        "base_speed",
        "manipulability",
        "solve_time_hist",
    ] {
        assert_png(&png_dir.join(format!("{name}.png")));
    }
    let svg_dir = dir.join("figs-svg");
    let mcap = dir.join("run.mcap");
    wbmpc_ok([
        OsStr::new("plot"),
        mcap.as_os_str(),
        "--format".as_ref(),
        "svg".as_ref(),
        "--out".as_ref(),
        svg_dir.as_os_str(),
    ]);
    let svg = std::fs::read_to_string(svg_dir.join("ee_tracking.svg")).unwrap();
    // 3 axes x (EE + reference) lines of 50 points each
    assert!(
        svg.matches("<polyline").count() >= 6,
        "{}",
        &svg[..svg.len().min(400)]
    );
    assert!(svg.contains("end effector z"));
    let hist = std::fs::read_to_string(svg_dir.join("solve_time_hist.svg")).unwrap();
    assert!(
        hist.contains("(51 ticks)"),
        "the histogram counts every tick"
    );
}

#[test]
fn replay_prints_the_timeline_statuses_and_metrics_and_rerenders_plots() {
    let dir = recorded_run();
    let plots = dir.join("replay-plots");
    let mcap = dir.join("run.mcap");
    let stdout = wbmpc_ok([
        OsStr::new("replay"),
        mcap.as_os_str(),
        "--plots".as_ref(),
        plots.as_os_str(),
    ]);
    assert!(stdout.contains("51 ticks"), "{stdout}");
    assert!(
        stdout.contains("stage timeline:") && stdout.contains("reach"),
        "{stdout}"
    );
    assert!(stdout.contains("status counts"), "{stdout}");
    assert!(stdout.contains("foxglove.FrameTransforms"), "{stdout}");
    assert!(
        stdout.contains("recorder: 51 ticks offered, 51 recorded, 0 dropped"),
        "{stdout}"
    );
    assert!(stdout.contains("run metrics: success"), "{stdout}");
    assert_png(&plots.join("ee_tracking.png"));
}

/// The logging thread is held before it reads anything: a loop of 500 ticks must still run to its end
/// without waiting, the channel keeps exactly `capacity` ticks, every other tick is counted as dropped,
/// and the file holds exactly the ticks that were accepted.
#[test]
fn a_slow_consumer_drops_ticks_and_counts_them_without_holding_the_loop() {
    let src = wbmpc_record::read_mcap(&recorded_run().join("run.mcap")).unwrap();
    let dir = tmp("slow");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("slow.mcap");
    let (release, hold) = std::sync::mpsc::channel();
    let capacity = 8;
    let world = wbmpc_core::world::World::load(root().join("sim/worlds/empty.toml")).unwrap();
    let mut rec = wbmpc_record::Recorder::create(
        Some(&path),
        panda(),
        &world,
        src.data.info.clone(),
        wbmpc_record::RecorderOptions {
            capacity,
            hold_consumer: Some(hold),
            ..Default::default()
        },
    )
    .unwrap();
    let n = 500;
    let mut accepted = 0;
    let mut returned = 0;
    for i in 0..n {
        let mut t = src.data.ticks[i % src.data.ticks.len()].clone();
        t.t = i as f64 * 0.01;
        if rec.record(t) {
            accepted += 1;
        }
        returned += 1;
    }
    // every call returned while the consumer read nothing: the loop was never held
    assert_eq!(returned, n);
    assert_eq!(accepted, capacity);
    assert_eq!(rec.ticks_dropped(), (n - capacity) as u64);
    release.send(()).unwrap();
    let stats = rec.finish(None).unwrap();
    assert_eq!(stats.ticks_offered, n as u64);
    assert_eq!(stats.ticks_recorded, capacity as u64);
    assert_eq!(stats.ticks_dropped, (n - capacity) as u64);

    let back = wbmpc_record::read_mcap(&path).unwrap();
    assert_eq!(back.data.ticks.len(), capacity);
    // the ticks kept are the first ones offered (the channel filled up, later ones were refused)
    let kept: Vec<f64> = back.data.ticks.iter().map(|t| t.t).collect();
    let want: Vec<f64> = (0..capacity).map(|i| i as f64 * 0.01).collect();
    assert_eq!(kept, want);
    for c in &back.channels {
        if PER_TICK.contains(&c.topic.as_str()) {
            assert_eq!(c.messages, capacity as u64, "{}", c.topic);
        }
    }
    let r = back.recorder.unwrap();
    assert_eq!(r["ticks_dropped"].as_u64(), Some((n - capacity) as u64));
    assert!(back.diagnostics.iter().any(|d| d
        .message
        .contains(&format!("dropped {} ticks", n - capacity))));
}

/// The same through a real `wbmpc run`: a logging thread slowed to 200 ms per tick behind a 4-tick
/// channel. The loop still runs all 101 ticks (t = 0 .. 1 s); what the recorder could not take is counted, reported in
/// metrics.json and its diagnostics, and the file holds exactly the ticks it says it recorded.
#[test]
fn a_slow_logging_thread_in_a_real_run_drops_ticks_but_the_loop_runs_every_tick() {
    let dir = tmp("slow-run");
    let out = wbmpc()
        .env("WBMPC_RECORDER_CAPACITY", "4")
        .env("WBMPC_RECORDER_DELAY_MS", "200")
        .args(["run", "reach", "--reach-s", "1", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.code().is_some_and(|c| c <= 1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m = metrics(&dir);
    assert_eq!(m["ticks"].as_u64(), Some(101), "the loop ran every tick");
    let r = &m["recording"]["mcap"];
    let (offered, recorded, dropped) = (
        r["ticks_offered"].as_u64().unwrap(),
        r["ticks_recorded"].as_u64().unwrap(),
        r["ticks_dropped"].as_u64().unwrap(),
    );
    assert_eq!(offered, 101);
    assert_eq!(recorded + dropped, 101);
    // taking all 101 ticks at 200 ms each would need 20 s; the loop is done in about one
    assert!(dropped > 0, "{r}");
    assert!(
        m["diagnostics"].as_array().unwrap().iter().any(|d| d
            .as_str()
            .unwrap()
            .contains(&format!("recorder dropped {dropped} of 101 ticks"))),
        "{}",
        m["diagnostics"]
    );
    let back = wbmpc_record::read_mcap(&dir.join("run.mcap")).unwrap();
    assert_eq!(back.data.ticks.len() as u64, recorded);
    for c in back
        .channels
        .iter()
        .filter(|c| PER_TICK.contains(&c.topic.as_str()))
    {
        assert_eq!(c.messages, recorded, "{}", c.topic);
    }

    let out = wbmpc()
        .env("WBMPC_RECORDER_CAPACITY", "lots")
        .args(["run", "reach", "--reach-s", "0.1", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("WBMPC_RECORDER_CAPACITY"));
}

#[test]
fn record_options_no_record_custom_path_and_bad_paths() {
    let dir = tmp("opts");
    let out = wbmpc()
        .args(["run", "reach", "--reach-s", "0.1", "--no-record", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.code().is_some_and(|c| c <= 1));
    assert!(!dir.join("run.mcap").exists());
    assert!(metrics(&dir).get("recording").is_none());

    let custom = dir.join("elsewhere/custom.mcap");
    let out = wbmpc()
        .args(["run", "reach", "--reach-s", "0.1", "--out"])
        .arg(&dir)
        .arg("--record")
        .arg(&custom)
        .output()
        .unwrap();
    assert!(out.status.code().is_some_and(|c| c <= 1));
    assert_eq!(
        wbmpc_record::read_mcap(&custom).unwrap().data.ticks.len(),
        11
    );

    // the parent of the recording is a file: a clear error naming the path, exit 3 (I/O)
    let bad = dir.join("metrics.json/run.mcap");
    let out = wbmpc()
        .args(["run", "reach", "--reach-s", "0.1", "--out"])
        .arg(&dir)
        .arg("--record")
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("metrics.json"), "{err}");

    let out = wbmpc()
        .args(["run", "reach", "--video", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--video needs --sim pybullet"));

    for (input, want) in [
        (dir.join("metrics.json"), "is not an .mcap recording"),
        (dir.join("nothing-here.mcap"), "does not exist"),
        (dir.join("elsewhere"), "no recording in run folder"),
    ] {
        let out = wbmpc().arg("replay").arg(&input).output().unwrap();
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{}: {err}", input.display());
    }
    // not an MCAP file at all
    let fake = dir.join("fake.mcap");
    std::fs::write(&fake, b"not an mcap file").unwrap();
    let out = wbmpc().arg("plot").arg(&fake).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("fake.mcap"));
}

/// A 1 s pybullet run with --video: a chase-camera GIF with a frame after reset and one per 0.1 s.
#[test]
fn pybullet_run_with_video_writes_a_gif() {
    let dir = tmp("video");
    let out = wbmpc()
        .env("WBMPC_VENV_PYTHON", venv_python())
        .args([
            "run",
            "reach",
            "--sim",
            "pybullet",
            "--reach-s",
            "1",
            "--video",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.code().is_some_and(|c| c <= 1),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let m = metrics(&dir);
    let v = &m["recording"]["video"];
    assert_eq!(v["frames"].as_u64(), Some(11), "{v}");
    assert_eq!(v["camera_errors"].as_u64(), Some(0));
    let gif = std::fs::read(dir.join("run.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    assert_eq!(u16::from_le_bytes([gif[6], gif[7]]), 320);
    assert_eq!(u16::from_le_bytes([gif[8], gif[9]]), 240);
    assert!(gif.len() > 20_000, "{} bytes", gif.len());
    // the recording of the same run is there too, with the same frames as foxglove.CompressedImage PNGs
    assert_eq!(m["recording"]["mcap"]["ticks_recorded"], m["ticks"]);
    let s = python_summary(&dir.join("run.mcap"));
    assert_eq!(
        s["topics"]["/camera/chase"]["schema"],
        "foxglove.CompressedImage"
    );
    assert_eq!(s["topics"]["/camera/chase"]["count"], 11);
    // replay re-renders the video from the recording alone
    let again = dir.join("again.gif");
    let mcap = dir.join("run.mcap");
    let stdout = wbmpc_ok([
        OsStr::new("replay"),
        mcap.as_os_str(),
        "--gif".as_ref(),
        again.as_os_str(),
    ]);
    assert!(
        stdout.contains("(11 frames from the recording)"),
        "{stdout}"
    );
    let re = std::fs::read(&again).unwrap();
    assert_eq!(&re[..6], b"GIF89a");
    // the frames are stored losslessly: the same pixels give the same GIF
    assert_eq!(re, gif);
}

#[test]
fn replay_gif_of_a_run_without_video_says_how_to_get_one() {
    let out = wbmpc()
        .arg("replay")
        .arg(recorded_run())
        .arg("--gif")
        .arg(recorded_run().join("x.gif"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no camera frames") && err.contains("--video"),
        "{err}"
    );
}

/// The reports' path: figures from a run held in memory (no recording), the same code as `wbmpc plot`.
#[test]
fn figures_from_an_in_memory_run_match_those_from_its_recording() {
    let dir = tmp("memory");
    let args = wbmpc::commands::run::RunArgs {
        reach_s: 0.3,
        out: Some(dir.clone()),
        ..Default::default()
    };
    let (outcome, out_dir) = wbmpc::commands::run::run_with(&args).unwrap();
    let from_file = wbmpc_record::read_mcap(&out_dir.join("run.mcap")).unwrap();
    let files = wbmpc::commands::plot::plot_outcome(
        &outcome,
        from_file.data.info.clone(),
        &dir.join("mem"),
        wbmpc_record::PlotFormat::Svg,
    )
    .unwrap();
    assert_eq!(files.len(), 7);
    // in memory and read back: the same ticks, so the same SVG bytes
    let disk = wbmpc_record::plot_run(
        &from_file.data,
        &dir.join("disk"),
        wbmpc_record::PlotFormat::Svg,
    )
    .unwrap();
    for (a, b) in files.iter().zip(&disk) {
        let (sa, sb) = (
            std::fs::read_to_string(a).unwrap(),
            std::fs::read_to_string(b).unwrap(),
        );
        assert!(sa.len() > 5_000, "{}", a.display());
        if a.ends_with("base_tracking.svg") {
            continue; // its predicted states are rounded to 1e-6 in the file
        }
        assert_eq!(sa, sb, "{}", a.display());
    }
}

/// `wbmpc run --live 0`: a Foxglove WebSocket client (the Python `websockets` package speaking
/// foxglove.websocket.v1, sim/tests/foxglove_live_client.py) connects to 127.0.0.1 while the run goes,
/// subscribes to /tf and /robot_description and decodes what arrives with Foxglove's protobuf classes.
#[test]
fn the_live_view_serves_tf_to_a_foxglove_websocket_client_while_the_run_goes() {
    use std::io::BufRead;
    let dir = tmp("live");
    let mut run = wbmpc()
        .args([
            "run",
            "reach",
            "--reach-s",
            "4",
            "--realtime",
            "--live",
            "0",
            "--no-record",
            "--out",
        ])
        .arg(&dir)
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let stderr = run.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    // read every line (the run must never block on a full pipe), hand over the live view's address
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            if let Some(at) = line.find("ws://127.0.0.1:") {
                let url: String = line[at..].split_whitespace().next().unwrap().into();
                let _ = tx.send(url);
            }
        }
    });
    let url = rx
        .recv_timeout(std::time::Duration::from_secs(60))
        .expect("the run prints its live view address");
    let out = std::process::Command::new(venv_python())
        .arg(root().join("sim/tests/foxglove_live_client.py"))
        .args([url.as_str(), "/tf:20,/robot_description:1"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "live client: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let tf: Value = serde_json::from_slice(&out.stdout).unwrap();
    let urdf = &tf;
    let status = run.wait().unwrap();
    assert!(matches!(status.code(), Some(0) | Some(1)), "{status:?}");
    assert_eq!(
        tf["channels"]["/tf"],
        serde_json::json!({"schemaName": "foxglove.FrameTransforms", "encoding": "protobuf", "schemaEncoding": "protobuf"})
    );
    assert!(tf["received"]["/tf"].as_u64().unwrap() >= 20, "{tf}");
    let first = &tf["first"]["/tf"]["transforms"][0];
    assert_eq!(first["parent_frame_id"], "world");
    assert_eq!(first["child_frame_id"], "base_link");
    assert!(tf["time_ns"].as_u64().is_some(), "the server's clock: {tf}");
    let caps = tf["server_info"]["capabilities"].to_string();
    assert!(caps.contains("time"), "{caps}");
    // sent once at the start and again every second: a client that connects later still gets it
    assert!(
        urdf["first"]["/robot_description"]["data"]
            .as_str()
            .unwrap()
            .contains("<robot name=\"panda_diffdrive\">"),
        "{urdf}"
    );
}

/// The shipped Foxglove layout draws only topics a recording has.
#[test]
fn the_foxglove_layout_names_only_recorded_topics() {
    let layout: Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("docs/foxglove-layout.json")).unwrap(),
    )
    .unwrap();
    let s = python_summary(&recorded_run().join("run.mcap"));
    let mut named = Vec::new();
    for (id, config) in layout["configById"].as_object().unwrap() {
        for (topic, _) in config["topics"].as_object().into_iter().flatten() {
            named.push((id.clone(), topic.clone()));
        }
        for p in config["paths"].as_array().into_iter().flatten() {
            let path = p["value"].as_str().unwrap();
            named.push((id.clone(), path.split('.').next().unwrap().to_string()));
        }
        if let Some(t) = config["topicToRender"].as_str() {
            named.push((id.clone(), t.to_string()));
        }
    }
    assert!(named.len() > 10, "{named:?}");
    for (panel, topic) in named {
        assert!(
            s["topics"][&topic].is_object(),
            "{panel}: {topic} is not in a recording"
        );
    }
}
