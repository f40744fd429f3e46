//! `wbmpc sweep` and `wbmpc run --seed / --set` end to end on the kinematic simulator: a 4-seed sweep
//! gives its summary rows, a second start skips the finished runs, and a line of jobs.txt run by hand
//! reproduces its run.
use crate::common::{wbmpc, wbmpc_ok};
use std::path::{Path, PathBuf};

/// A world of the user's own (not shipped) with a `[perturb]` table, and a short reach behaviour with
/// a constant, in a fresh folder.
fn setup(name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("wbmpc-sweep-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let world = dir.join("floor.toml");
    std::fs::write(
        &world,
        "format = 1\nname = \"floor\"\n[perturb]\nrobot_start.xy_m = [[-0.05, 0.05], [-0.05, 0.05]]\nrobot_start.yaw_rad = [-0.1, 0.1]\n",
    )
    .unwrap();
    let behaviour = dir.join("reach_x.rhai");
    std::fs::write(
        &behaviour,
        r#"// reach: the EE to REACH_X ahead, then hold. World: any.
import "arm" as arm;
const REACH_X = 1.3;
let start = ee();
let target = pose(vec3(REACH_X, 0.2, 0.7), start.rotation);
let b = behaviour("reach_x");
b.stage("reach", #{ duration: 2.0, tasks: [arm::reach(target, 1.5, 1.0)] });
b.stage("hold", #{ duration: 0.5, tasks: [arm::hold_at(target, 1.0)] });
b
"#,
    )
    .unwrap();
    (dir.clone(), world, behaviour)
}

fn metrics(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap()
}

fn sweep_args<'a>(behaviour: &'a Path, world: &'a Path, out: &'a Path) -> Vec<String> {
    [
        "sweep",
        behaviour.to_str().unwrap(),
        "--sim",
        "kinematic",
        "--world",
        world.to_str().unwrap(),
        "--seeds",
        "4",
        "--seed",
        "10",
        "--jobs",
        "2",
        "--set",
        "REACH_X=1.2",
        "--out",
        out.to_str().unwrap(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

#[test]
fn a_kinematic_sweep_summarises_resumes_and_its_jobs_reproduce() {
    let (dir, world, behaviour) = setup("ci");
    let out = dir.join("sweep");
    let args = sweep_args(&behaviour, &world, &out);
    wbmpc_ok(&args);
    // one row a run, the drawn offsets and the constant as columns
    let csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 5, "{csv}");
    let header: Vec<&str> = lines[0].split(',').collect();
    for col in [
        "id",
        "seed",
        "set.REACH_X",
        "perturb.robot_start.xy_m[0]",
        "perturb.robot_start.yaw_rad",
        "success",
        "duration_s",
        "failed_solves",
        "solve_median_ms",
        "solve_p95_ms",
        "unintended_contacts",
        "min_clearance_m",
        "end_reason",
    ] {
        assert!(header.contains(&col), "{col} missing in {header:?}");
    }
    let col = |row: &str, name: &str| -> String {
        let i = header.iter().position(|h| *h == name).unwrap();
        row.split(',').nth(i).unwrap().to_string()
    };
    let mut yaws = Vec::new();
    for (k, row) in lines[1..].iter().enumerate() {
        assert_eq!(col(row, "seed"), (10 + k).to_string());
        assert_eq!(col(row, "success"), "true", "{row}");
        assert_eq!(col(row, "set.REACH_X"), "1.2");
        let yaw: f64 = col(row, "perturb.robot_start.yaw_rad").parse().unwrap();
        assert!((-0.1..0.1).contains(&yaw));
        yaws.push(yaw);
        // the run used the drawn start and the constant, and says so
        let m = metrics(&out.join("runs").join(col(row, "id")));
        assert_eq!(m["perturbation"]["seed"], 10 + k as u64);
        assert_eq!(m["constants"]["REACH_X"], "1.2");
    }
    yaws.dedup();
    assert_eq!(yaws.len(), 4, "every seed draws its own start");
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        md.contains("4 of 4 runs succeeded") && md.contains("Wilson"),
        "{md}"
    );
    assert!(out.join("durations.png").is_file());
    assert!(out
        .join("success_vs_perturb.robot_start.yaw_rad.png")
        .is_file());

    // started again: nothing reruns
    let m0 = std::fs::metadata(out.join("runs/s0011/metrics.json"))
        .unwrap()
        .modified()
        .unwrap();
    let again = wbmpc().args(&args).output().unwrap();
    assert!(again.status.success());
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert_eq!(
        stderr.matches("skipped (metrics.json exists)").count(),
        4,
        "{stderr}"
    );
    let m1 = std::fs::metadata(out.join("runs/s0011/metrics.json"))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(m0, m1);

    // a line of jobs.txt, run by hand (into another folder, from another working directory)
    let jobs = std::fs::read_to_string(out.join("jobs.txt")).unwrap();
    let line = jobs.lines().nth(1).unwrap();
    assert!(
        line.contains("--seed 11") && line.contains("--set REACH_X=1.2"),
        "{line}"
    );
    let by_hand = dir.join("by_hand");
    let cmd = line.replace(
        out.join("runs/s0011").to_str().unwrap(),
        by_hand.to_str().unwrap(),
    );
    let st = std::process::Command::new("sh")
        .arg("-c")
        .arg(&cmd)
        .current_dir("/")
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{cmd}: {}",
        String::from_utf8_lossy(&st.stderr)
    );
    let (a, b) = (metrics(&out.join("runs/s0011")), metrics(&by_hand));
    for key in [
        "success",
        "duration_s",
        "ticks",
        "ee_position_error_m",
        "perturbation",
    ] {
        let (x, y) = (&a[key], &b[key]);
        if key == "perturbation" {
            assert_eq!(x["offsets"], y["offsets"]);
            assert_eq!(x["values"], y["values"]);
        } else {
            assert_eq!(x, y, "{key}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn seed_and_set_refuse_what_they_cannot_apply() {
    let (dir, world, behaviour) = setup("errors");
    let run = |extra: &[&str]| {
        let mut a = vec![
            "run",
            behaviour.to_str().unwrap(),
            "--no-record",
            "--max-duration-s",
            "0.5",
        ];
        a.extend_from_slice(extra);
        let out_dir = dir.join("r");
        let o = wbmpc()
            .args(&a)
            .arg("--out")
            .arg(&out_dir)
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    // a world without [perturb]: a seed would change nothing
    let (code, err) = run(&["--seed", "1"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("has no [perturb] table"), "{err}");
    // a constant the behaviour does not have: named, with the ones it has
    let (code, err) = run(&["--set", "REACH_Y=1"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("no top-level constant REACH_Y") && err.contains("REACH_X"),
        "{err}"
    );
    // a value of the wrong type
    let (code, err) = run(&["--set", "REACH_X=far", "--world", world.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("REACH_X is a number"), "{err}");
    // `wbmpc ros2` takes --set as `wbmpc run` does (checked before it looks for the robot)
    let o = wbmpc()
        .args([
            "ros2",
            behaviour.to_str().unwrap(),
            "--set",
            "REACH_Y=1",
            "--out",
        ])
        .arg(dir.join("ros2"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("no top-level constant REACH_Y"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Ctrl-C during a sweep: the runs that finished keep their summary, the command says what is left.
#[test]
fn an_interrupted_sweep_writes_the_summary_of_what_finished() {
    use std::io::BufRead;
    let (dir, world, behaviour) = setup("interrupted");
    let out = dir.join("sweep");
    let mut args = sweep_args(&behaviour, &world, &out);
    let seeds = args.iter().position(|a| a == "--seeds").unwrap();
    args[seeds + 1] = "12".into();
    let jobs = args.iter().position(|a| a == "--jobs").unwrap();
    args[jobs + 1] = "1".into();
    let mut child = wbmpc()
        .args(&args)
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let mut seen = Vec::new();
    for line in std::io::BufReader::new(stderr).lines() {
        let line = line.unwrap();
        let done = line.contains("[sweep]") && line.contains("1 of 12 done");
        seen.push(line);
        if done {
            let ok = std::process::Command::new("kill")
                .args(["-INT", &child.id().to_string()])
                .status()
                .unwrap()
                .success();
            assert!(ok);
        }
    }
    let status = child.wait().unwrap();
    let said = seen.join("\n");
    assert_eq!(status.code(), Some(3), "{said}");
    assert!(
        said.contains("the sweep was interrupted: the summary holds the"),
        "{said}"
    );
    let csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert_eq!(csv.lines().count(), 13, "{csv}");
    assert!(csv.contains("true"), "a finished run: {csv}");
    assert!(csv.contains("not run"), "the runs left: {csv}");
}
