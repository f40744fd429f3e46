//! 3-D collision closed loop: the arm reaches over a table in pybullet without touching it, and an arm
//! commanded into its own base stops short of it (self-collision), with the metrics that judge both.
use crate::common::{fresh_dir, metrics_of};

/// Regression (issue 16): with floor circles the arm could not enter the table's footprint and missed a
/// target 0.2 m above the top by 7 cm.
#[test]
fn reach_over_a_table_in_pybullet_within_a_centimetre_without_touching_it() {
    let dir = fresh_dir("collision", "table");
    let (m, text) = metrics_of(
        &[
            "run",
            "behaviours/reach_over_table.rhai",
            "--sim",
            "pybullet",
            "--world",
            "table",
        ],
        &dir,
    );
    assert_eq!(m["end_reason"], "finished", "{text}");
    let err = m["ee_position_error_m"]["final"].as_f64().unwrap();
    assert!(err <= 0.01, "final EE error {err} m\n{text}");
    assert_eq!(
        m["unintended_contacts"], 0,
        "{}",
        m["unintended_contact_spans"]
    );
    let clearance = m["collision_clearance_min_m"].as_f64().unwrap();
    assert!(
        (-0.005..0.15).contains(&clearance),
        "the arm went over the table at {clearance} m"
    );
}

/// The EE commanded into the chassis: the arm stops above the base, no shape pair closer than 5 mm
/// past touching, and the EE kept far from the target inside the base.
#[test]
fn an_arm_commanded_into_its_own_base_stops_short() {
    let dir = fresh_dir("collision", "self");
    let (m, text) = metrics_of(
        &[
            "run",
            "behaviours/reach_into_base.rhai",
            "--sim",
            "kinematic",
            "--world",
            "empty",
        ],
        &dir,
    );
    assert_eq!(m["end_reason"], "finished", "{text}");
    assert_eq!(m["solver_failures"], 0, "{text}");
    let clearance = m["collision_clearance_min_m"].as_f64().unwrap();
    assert!(
        clearance > -0.005,
        "self-collision: two shapes {clearance} m into each other"
    );
    // the closest pair is the robot's own, named with its margin
    let pair = m["collision_clearance_min_pair"].as_str().unwrap();
    assert!(
        pair.contains(" and the robot's own ") && pair.contains(", margin "),
        "{pair}"
    );
    assert!(
        clearance < 0.05,
        "the arm never came near the base ({clearance} m)"
    );
    let err = m["ee_position_error_m"]["final"].as_f64().unwrap();
    assert!(
        err > 0.05,
        "the EE reached into the base: {err} m from the target"
    );
}
