//! The paper's experiments in their shortened CI form, asserting the direction of each effect.
use crate::common::wbmpc;

fn experiment(name: &str, sim: &str) -> serde_json::Value {
    let dir = std::env::temp_dir().join(format!("wbmpc-exp-{name}-{}", std::process::id()));
    let out = wbmpc()
        .args(["experiment", name, "--quick", "--sim", sim, "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        dir.join(name).join("report.md").exists(),
        "{name}: no report.md\n{text}"
    );
    let m: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join(name).join("metrics.json")).unwrap(),
    )
    .unwrap();
    eprintln!("{text}");
    m
}

fn manipulability_at(
    m: &serde_json::Value,
    start: [f64; 2],
) -> (serde_json::Value, serde_json::Value) {
    let s = m["starts"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["start"] == serde_json::json!(start))
        .expect("start point run");
    (s["wbmpc"].clone(), s["ik_wbc"].clone())
}

fn assert_at_least(w: &serde_json::Value, b: &serde_json::Value, start: [f64; 2]) {
    for k in ["min", "mean", "final"] {
        let (a, c) = (w[k].as_f64().unwrap(), b[k].as_f64().unwrap());
        assert!(a >= c - 1e-9, "start {start:?} {k}: wbmpc {a} < ik-wbc {c}");
    }
}

/// Table I: the experiment runs both controllers from the three starts, both reach the target, and the
/// metrics carry the documented keys. (The direction of the effect is the next test.)
#[test]
fn manipulability_experiment_runs_both_controllers_from_every_start() {
    let m = experiment("manipulability", "kinematic");
    for start in [[-2.0, 0.0], [1.0, -2.0], [4.0, 0.0]] {
        let (w, b) = manipulability_at(&m, start);
        for (name, c) in [("wbmpc", &w), ("ik-wbc", &b)] {
            for k in ["min", "mean", "final"] {
                assert!(c[k].as_f64().unwrap() > 0.0, "{name} {start:?} {k}");
            }
            assert!(
                c["final_ee_error_m"].as_f64().unwrap() < 0.01,
                "{name} reaches the target from {start:?}"
            );
        }
    }
}

/// Table I direction, kinematic sim, the three starts, 20 s each (`--quick` does not shorten this
/// experiment; ~5 s): WBMPC's min, mean and final manipulability at least the baseline's, with the EE
/// reference moving to the target at 0.3 m/s. Measured 2026-12-12: min ties at the start value 0.0805,
/// mean +0.8 / +0.8 / +11.7 %, final +0.3 / +0.3 / +0.2 % (pybullet: mean +11.4 %, final +43-44 % at
/// (4, 0)). With a step reference (`--reach-speed 0`) it fails at (1, -2) and (4, 0) (see report.md).
#[test]
fn manipulability_wbmpc_at_least_the_baseline() {
    let m = experiment("manipulability", "kinematic");
    for start in [[-2.0, 0.0], [1.0, -2.0], [4.0, 0.0]] {
        let (w, b) = manipulability_at(&m, start);
        assert_at_least(&w, &b, start);
    }
    assert_eq!(m["reach_speed_mps"].as_f64(), Some(0.3));
    assert_eq!(m["wbmpc_at_least_as_good"].as_bool(), Some(true));
}

/// Fig. 5: the EE holds within 0.05 m under all four pushes in pybullet (measured 0.027 m; without
/// the disturbance estimate 0.053 m, which fails).
#[test]
fn disturbance_ee_error_within_five_centimetres() {
    let m = experiment("disturbance", "pybullet");
    let e = m["ee_position_error_max_m"].as_f64().unwrap();
    assert!(e <= 0.05, "max EE error {e} m");
    let pushes = m["pushes"].as_array().unwrap();
    assert!(
        pushes.iter().any(|p| p["link"] == "panda_hand"),
        "the push on the hand (the one that sets the max) is applied"
    );
    assert!(
        m["base_displacement_max_m"].as_f64().unwrap() > 0.005,
        "the pushes must move the robot"
    );
}

/// Fig. 6 direction: the predictive transition lowers the max base speed (kinematic, the full 15 s
/// behaviour: ~3 s). Measured: 0.233 vs 0.471 m/s kinematic (-51 %), 0.237 vs 0.436 m/s pybullet
/// (-46 %); the paper's -53 % target is reported in report.md, here the direction with a margin that
/// the earlier behaviour (1.0 vs 0.28 m/s) failed. And the MPC's arm commands do not chatter.
#[test]
fn transition_lowers_the_base_speed() {
    let m = experiment("transition", "kinematic");
    let (w, b) = (
        m["base_speed_max_mps"]["wbmpc"].as_f64().unwrap(),
        m["base_speed_max_mps"]["ik_wbc"].as_f64().unwrap(),
    );
    assert!(w <= 0.7 * b, "wbmpc {w} m/s vs ik-wbc {b} m/s");
    // the arm stretched toward an EE target out of reach: with a fixed Levenberg-Marquardt term the plan
    // flipped between two branches every tick from 5 s on (986 of 1501 ticks); adapted, 6
    let chatter = m["arm_command_chatter_ticks"]["wbmpc"].as_u64().unwrap();
    assert!(chatter <= 30, "{chatter} ticks of arm command chatter");
}
