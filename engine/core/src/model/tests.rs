//! Model tests: every derivative against central finite differences on seeded random states, the
//! Panda's known ready-pose EE position, and one test per bad-URDF case.
use super::*;
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

pub(crate) fn robots_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots")
}

pub(crate) fn panda() -> RobotModel {
    RobotModel::resolve("panda-diffdrive", &robots_dir()).expect("shipped robot loads")
}

fn random_state(model: &RobotModel, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let mut x = vec![
        rng.gen_range(-3.0..3.0),
        rng.gen_range(-3.0..3.0),
        rng.gen_range(-3.2..3.2),
    ];
    for j in model.arm_joints() {
        x.push(rng.gen_range(j.lower..j.upper));
    }
    x
}

fn rel_close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn ready_pose_ee_matches_the_reference_scenario() {
    let m = panda();
    let x = m.default_state();
    let p = m.world_from_ee(x.as_slice()).translation.vector;
    // ../shared/peers/casadi_rti: start EE position ~ (0.3069, 0, 0.8853) (arm base 0.4 m above the base)
    assert!(
        (p - nalgebra::Vector3::new(0.3069, 0.0, 0.8853)).norm() < 1e-3,
        "ee at {p:?}"
    );
    assert_eq!((m.nx(), m.nu()), (10, 9));
}

#[test]
fn ee_jacobian_matches_finite_differences() {
    let m = panda();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut data = KinematicsData::new(&m);
    let mut jac = DMatrix::zeros(6, m.nx());
    let h = 1e-6;
    for _ in 0..50 {
        let x = random_state(&m, &mut rng);
        let pose = m.ee_jacobian(&x, &mut data, &mut jac);
        for c in 0..m.nx() {
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[c] += h;
            xm[c] -= h;
            let (tp, tm) = (m.world_from_ee(&xp), m.world_from_ee(&xm));
            let dp = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            // angular velocity: (R+ R-^T) ~ exp([w] 2h)
            let dr = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
            for r in 0..3 {
                assert!(
                    rel_close(jac[(r, c)], dp[r], 1e-6),
                    "linear J[{r},{c}] = {} vs fd {}",
                    jac[(r, c)],
                    dp[r]
                );
                assert!(
                    rel_close(jac[(3 + r, c)], dr[r], 1e-6),
                    "angular J[{},{c}] = {} vs fd {}",
                    3 + r,
                    jac[(3 + r, c)],
                    dr[r]
                );
            }
        }
        assert!((pose.translation.vector - m.world_from_ee(&x).translation.vector).norm() < 1e-12);
    }
}

#[test]
fn manipulability_gradient_matches_finite_differences() {
    let m = panda();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut data = KinematicsData::new(&m);
    let mut grad = DVector::zeros(m.n_arm());
    let h = 1e-6;
    for &eps in &[0.0, 1e-6] {
        for _ in 0..50 {
            let x = random_state(&m, &mut rng);
            let q = &x[3..];
            let value = m.manipulability_gradient(q, eps, &mut data, &mut grad);
            assert!(rel_close(value, m.manipulability(q, eps, &mut data), 1e-12));
            for k in 0..m.n_arm() {
                let (mut qp, mut qm) = (q.to_vec(), q.to_vec());
                qp[k] += h;
                qm[k] -= h;
                let fd = (m.manipulability(&qp, eps, &mut data)
                    - m.manipulability(&qm, eps, &mut data))
                    / (2.0 * h);
                assert!(
                    (grad[k] - fd).abs() <= 1e-6 * (1.0 + fd.abs()) + 1e-8,
                    "dm/dq{k} = {} vs fd {fd}",
                    grad[k]
                );
            }
        }
    }
}

fn check_rk4_sensitivities(m: &RobotModel, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut ws = Rk4Workspace::new(m);
    let (nx, nu) = (m.nx(), m.nu());
    let (mut a, mut b) = (DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nu));
    let mut xn = DVector::zeros(nx);
    let (mut xp, mut xm) = (DVector::zeros(nx), DVector::zeros(nx));
    let h = 1e-6;
    for _ in 0..50 {
        let x = random_state(m, &mut rng);
        let u: Vec<f64> = (0..nu).map(|_| rng.gen_range(-5.0..5.0)).collect();
        m.rk4(&x, &u, 0.1, &mut xn, Some((&mut a, &mut b)), &mut ws);
        for c in 0..nx {
            let (mut x1, mut x2) = (x.clone(), x.clone());
            x1[c] += h;
            x2[c] -= h;
            m.rk4(&x1, &u, 0.1, &mut xp, None, &mut ws);
            m.rk4(&x2, &u, 0.1, &mut xm, None, &mut ws);
            for r in 0..nx {
                let fd = (xp[r] - xm[r]) / (2.0 * h);
                assert!(
                    rel_close(a[(r, c)], fd, 1e-6),
                    "A[{r},{c}] = {} vs fd {fd}",
                    a[(r, c)]
                );
            }
        }
        for c in 0..nu {
            let (mut u1, mut u2) = (u.clone(), u.clone());
            u1[c] += h;
            u2[c] -= h;
            m.rk4(&x, &u1, 0.1, &mut xp, None, &mut ws);
            m.rk4(&x, &u2, 0.1, &mut xm, None, &mut ws);
            for r in 0..nx {
                let fd = (xp[r] - xm[r]) / (2.0 * h);
                assert!(
                    rel_close(b[(r, c)], fd, 1e-6),
                    "B[{r},{c}] = {} vs fd {fd}",
                    b[(r, c)]
                );
            }
        }
    }
}

#[test]
fn rk4_sensitivities_match_finite_differences_diff_drive() {
    check_rk4_sensitivities(&panda(), 3);
}

#[test]
fn rk4_sensitivities_match_finite_differences_omni() {
    let m = omni_panda();
    assert_eq!(m.nu(), 10);
    check_rk4_sensitivities(&m, 4);
}

#[test]
fn diff_drive_kinematics_follow_the_wheels() {
    let m = panda();
    let mut ws = Rk4Workspace::new(&m);
    let x = m.default_state();
    // both wheels at 5 rad/s, R = 0.1: 0.5 m/s forward for 2 s
    let mut u = vec![0.0; m.nu()];
    u[0] = 5.0;
    u[1] = 5.0;
    let x2 = m.integrate(x.as_slice(), &u, 2.0, 20, &mut ws);
    assert!((x2[0] - 1.0).abs() < 1e-12 && x2[1].abs() < 1e-12 && x2[2].abs() < 1e-12);
    // opposite wheels: turn in place at omega = R/L * 2 * 2 = 0.8 rad/s
    u[0] = -2.0;
    u[1] = 2.0;
    let x3 = m.integrate(x.as_slice(), &u, 1.0, 10, &mut ws);
    assert!((x3[2] - 0.8).abs() < 1e-12 && x3[0].abs() < 1e-12);
}

fn omni_panda() -> RobotModel {
    RobotModel::resolve("panda-omni", &robots_dir()).expect("shipped omni robot loads")
}

pub(crate) fn tempdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wbmpc-test-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

// ---- bad URDFs: each case gives its clear error ----

const GOOD: &str = r#"<robot name="r">
  <link name="base"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <link name="l1"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <link name="l2"><inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.5"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"#;

fn urdf_error(text: &str) -> String {
    urdf::parse_urdf(text, Path::new("bad.urdf"))
        .expect_err("must be rejected")
        .to_string()
}

#[test]
fn good_urdf_parses() {
    let t = urdf::parse_urdf(GOOD, Path::new("good.urdf")).unwrap();
    assert_eq!(t.links[0].name, "base");
    assert_eq!(t.joints.len(), 2);
}

#[test]
fn bad_urdf_lower_above_upper() {
    let e = urdf_error(&GOOD.replacen(r#"lower="-1" upper="1""#, r#"lower="2" upper="1""#, 1));
    assert_eq!(
        e,
        "failed to load robot 'bad.urdf': joint 'j1' has lower limit 2 > upper limit 1"
    );
}

#[test]
fn bad_urdf_nan_limit() {
    let e = urdf_error(&GOOD.replacen(r#"upper="1""#, r#"upper="nan""#, 1));
    assert_eq!(
        e,
        "failed to load robot 'bad.urdf': joint 'j1' has upper limit NaN"
    );
}

#[test]
fn bad_urdf_zero_axis() {
    let e = urdf_error(&GOOD.replacen(r#"<axis xyz="0 1 0"/>"#, r#"<axis xyz="0 0 0"/>"#, 1));
    assert_eq!(e, "failed to load robot 'bad.urdf': joint 'j2' has axis [0 0 0]: the axis must be finite and non-zero");
}

#[test]
fn bad_urdf_negative_mass() {
    let e = urdf_error(&GOOD.replacen(r#"<mass value="1"/>"#, r#"<mass value="-3"/>"#, 1));
    assert_eq!(
        e,
        "failed to load robot 'bad.urdf': link 'base' has mass -3: mass must be finite and >= 0"
    );
}

#[test]
fn bad_urdf_missing_link() {
    let e = urdf_error(&GOOD.replacen(r#"<child link="l2"/>"#, r#"<child link="l9"/>"#, 1));
    assert_eq!(
        e,
        "failed to load robot 'bad.urdf': joint 'j2' names child link 'l9', which does not exist"
    );
}

#[test]
fn bad_urdf_loop() {
    let looped = GOOD.replace(
        "</robot>",
        r#"<joint name="j3" type="fixed"><parent link="l2"/><child link="l1"/></joint></robot>"#,
    );
    let e = urdf_error(&looped);
    assert_eq!(e, "failed to load robot 'bad.urdf': link 'l1' has two parent joints ('j1' and 'j3'): kinematic loops are not supported");
    // a loop that closes on the root: no root left
    let cyc = GOOD.replace(
        "</robot>",
        r#"<joint name="j3" type="fixed"><parent link="l2"/><child link="base"/></joint></robot>"#,
    );
    assert_eq!(
        urdf_error(&cyc),
        "failed to load robot 'bad.urdf': no root link: the joints form a loop"
    );
}

#[test]
fn bad_urdf_not_xml() {
    let e = urdf_error("<robot name=\"r\"><link name=\"a\">");
    assert!(
        e.starts_with("failed to load robot 'bad.urdf': not a valid URDF"),
        "{e}"
    );
}

#[test]
fn bad_robot_file_names_the_key() {
    let dir = tempdir("badtoml");
    let text = std::fs::read_to_string(robots_dir().join("panda-diffdrive.toml")).unwrap();
    let urdf = robots_dir().join("panda_diffdrive.urdf");
    let text = text.replace(
        "urdf = \"panda_diffdrive.urdf\"",
        &format!("urdf = \"{}\"", urdf.display()),
    );
    let write = |name: &str, t: &str| {
        let p = dir.join(name);
        std::fs::write(&p, t).unwrap();
        RobotModel::load(&p)
            .expect_err("must be rejected")
            .to_string()
    };
    let e = write("typo.toml", &text.replace("base_link =", "base_lnk ="));
    assert!(e.contains("unknown field `base_lnk`"), "{e}");
    let e = write(
        "ee.toml",
        &text.replace("link = \"panda_grasptarget\"", "link = \"panda_nothere\""),
    );
    assert!(
        e.contains(&format!(
            "end-effector link 'panda_nothere' is not in {}",
            urdf.display()
        )),
        "{e}"
    );
    let e = write(
        "order.toml",
        &text.replace(
            "\"panda_joint1\", \"panda_joint2\"",
            "\"panda_joint2\", \"panda_joint1\"",
        ),
    );
    assert!(
        e.contains("are not the movable joints from 'base_link' to 'panda_grasptarget'"),
        "{e}"
    );
    let e = RobotModel::resolve("no-such-robot", &robots_dir())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no robot named 'no-such-robot' (known robots in")
            && e.contains("panda-diffdrive"),
        "{e}"
    );
}

// ---- robot files that would make the simulator drive the robot wrongly: one test per rule, with its message ----

/// The shipped robot file `robot` with `edits` applied (each (from, to) must match), loaded from a temp folder with
/// its URDF path made absolute; the error message, or panics if it loads.
fn robot_file_error(robot: &str, tag: &str, edits: &[(&str, &str)]) -> String {
    robot_file_error_with_urdf(robot, tag, edits, None)
}

fn robot_file_error_with_urdf(
    robot: &str,
    tag: &str,
    edits: &[(&str, &str)],
    urdf_edits: Option<&[(&str, &str)]>,
) -> String {
    let dir = tempdir(&format!("rule-{tag}"));
    let mut text = std::fs::read_to_string(robots_dir().join(format!("{robot}.toml"))).unwrap();
    let urdf_line = text
        .lines()
        .find(|l| l.starts_with("urdf = "))
        .unwrap()
        .to_string();
    let urdf_name = urdf_line.trim_start_matches("urdf = ").trim_matches('"');
    let urdf = match urdf_edits {
        None => robots_dir().join(urdf_name),
        Some(ue) => {
            let mut u = std::fs::read_to_string(robots_dir().join(urdf_name)).unwrap();
            for (from, to) in ue {
                assert!(u.contains(from), "URDF edit '{from}' matches nothing");
                u = u.replacen(from, to, 1);
            }
            let p = dir.join(urdf_name);
            std::fs::write(&p, u).unwrap();
            p
        }
    };
    text = text.replace(&urdf_line, &format!("urdf = \"{}\"", urdf.display()));
    for (from, to) in edits {
        assert!(text.contains(from), "edit '{from}' matches nothing");
        text = text.replacen(from, to, 1);
    }
    let p = dir.join(format!("{tag}.toml"));
    std::fs::write(&p, &text).unwrap();
    let e = RobotModel::load(&p)
        .expect_err("must be rejected")
        .to_string();
    assert!(
        e.starts_with(&format!("failed to load robot '{}", dir.display())),
        "the message names the file: {e}"
    );
    e
}

const WHEELS: &str = r#"wheel_joints = ["left_wheel_joint", "right_wheel_joint"]"#;

#[test]
fn every_shipped_robot_file_loads() {
    let mut names: Vec<String> = std::fs::read_dir(robots_dir())
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["panda-diffdrive", "panda-omni", "xarm6-diffdrive"]);
    for n in &names {
        let m = RobotModel::resolve(n, &robots_dir()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.name(), n);
    }
    let xarm = RobotModel::resolve("xarm6-diffdrive", &robots_dir()).unwrap();
    assert_eq!((xarm.n_arm(), xarm.nx(), xarm.nu()), (6, 9, 8));
    assert_eq!(xarm.gripper().unwrap().hand_link, "xarm_gripper_base_link");
    assert_eq!(panda().gripper().unwrap().hand_link, "panda_hand");
}

#[test]
fn rule_wheel_joint_listed_twice() {
    let e = robot_file_error(
        "panda-diffdrive",
        "wheel-twice",
        &[(
            WHEELS,
            r#"wheel_joints = ["left_wheel_joint", "left_wheel_joint"]"#,
        )],
    );
    assert!(e.ends_with("[base] wheel_joints lists 'left_wheel_joint' twice: left and right must be different joints"), "{e}");
}

#[test]
fn rule_arm_joint_used_as_a_wheel() {
    let e = robot_file_error(
        "panda-diffdrive",
        "arm-wheel",
        &[(
            WHEELS,
            r#"wheel_joints = ["left_wheel_joint", "panda_joint1"]"#,
        )],
    );
    assert!(e.ends_with("[base] wheel_joints: 'panda_joint1' is an arm joint (in arm_joints) and cannot be a wheel"), "{e}");
}

#[test]
fn rule_wheel_radius_against_the_urdf() {
    let e = robot_file_error(
        "xarm6-diffdrive",
        "radius",
        &[("wheel_radius_m = 0.1", "wheel_radius_m = 0.12")],
    );
    assert!(
        e.contains("[base] wheel_radius_m = 0.12 but wheel 'left_wheel_joint' (link 'left_wheel_link') has radius 0.1 in")
            && e.ends_with("the simulated base would move 16.7 % slower than the model says"),
        "{e}"
    );
}

#[test]
fn rule_zero_velocity_limits() {
    let e = robot_file_error_with_urdf(
        "panda-diffdrive",
        "zero-velocity",
        &[],
        Some(&[(
            r#"lower="-3.1416" upper="0.0" velocity="2.175""#,
            r#"lower="-3.1416" upper="0.0" velocity="0""#,
        )]),
    );
    assert!(
        e.contains("arm joint 'panda_joint4' has velocity limit 0 in"),
        "{e}"
    );
    let e = robot_file_error_with_urdf(
        "panda-diffdrive",
        "zero-wheel-velocity",
        &[],
        Some(&[(
            r#"<limit effort="40" velocity="10.0"/>"#,
            r#"<limit effort="40" velocity="0"/>"#,
        )]),
    );
    assert!(
        e.contains("[base] wheel_joints: 'left_wheel_joint' has velocity limit 0 in"),
        "{e}"
    );
}

#[test]
fn rule_links_need_an_inertial() {
    let e = urdf_error(&GOOD.replacen(
        r#"<link name="l2"><inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>"#,
        r#"<link name="l2"><visual><geometry><sphere radius="0.1"/></geometry></visual></link>"#,
        1,
    ));
    assert_eq!(e, "failed to load robot 'bad.urdf': link 'l2' has no <inertial> (pybullet would give it 1 kg, the engine 0 kg); fix: add one, with <mass value=\"0\"/> for a frame without mass");
    let e = urdf_error(&GOOD.replacen(
        r#"<link name="l2"><inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>"#,
        r#"<link name="l2"/>"#,
        1,
    ));
    assert!(e.contains("link 'l2' has no <inertial>"), "{e}");
}

#[test]
fn rule_ee_link_below_the_arm() {
    let e = robot_file_error(
        "panda-diffdrive",
        "ee-on-base",
        &[(
            r#"link = "panda_grasptarget""#,
            r#"link = "front_caster_link""#,
        )],
    );
    assert!(e.ends_with("[end_effector] link = \"front_caster_link\" is not below the arm: no arm joint lies between 'base_link' and it"), "{e}");
}

#[test]
fn rule_ready_pose_inside_the_limits() {
    let e = robot_file_error(
        "xarm6-diffdrive",
        "ready",
        &[(
            "ready_pose = [0.0, -0.6, -0.8, 0.0, 1.4, 0.0]",
            "ready_pose = [0.0, -0.6, 0.17, 0.0, 1.4, 0.0]",
        )],
    );
    assert!(e.ends_with("ready_pose[2] = 0.17 for joint 'joint3' is outside its limits [-3.927, 0.19198] less position_margin_rad 0.05: the run would start against a bound"), "{e}");
}

#[test]
fn rule_omni_takes_no_wheel_keys() {
    let e = robot_file_error(
        "panda-omni",
        "omni-wheels",
        &[("speed_max_mps = 1.0", "wheel_radius_m = 0.1")],
    );
    assert!(
        e.contains("[base] kind = \"omni\" takes no wheel_* or track_width_m keys"),
        "{e}"
    );
}

#[test]
fn rule_gripper_joints_and_units() {
    let e = robot_file_error(
        "xarm6-diffdrive",
        "gripper-units",
        &[("open_rad = 0.0", "open_m = 0.0")],
    );
    assert!(
        e.ends_with(
            "[gripper] the joints are revolute: give open_rad and closed_rad, not open_m/closed_m"
        ),
        "{e}"
    );
    let e = robot_file_error(
        "xarm6-diffdrive",
        "gripper-range",
        &[("closed_rad = 0.85", "closed_rad = 1.2")],
    );
    assert!(
        e.ends_with("[gripper] closed_rad = 1.2 is outside joint 'drive_joint' limits [0, 0.85]"),
        "{e}"
    );
    let e = robot_file_error(
        "panda-diffdrive",
        "gripper-arm",
        &[(
            r#"joints = ["panda_finger_joint1", "panda_finger_joint2"]"#,
            r#"joints = ["panda_finger_joint1", "panda_joint7"]"#,
        )],
    );
    assert!(
        e.ends_with("[gripper] joints: 'panda_joint7' is an arm joint (in arm_joints)"),
        "{e}"
    );
}

#[test]
fn rule_sim_gains_one_per_arm_joint() {
    let e = robot_file_error(
        "panda-diffdrive",
        "gains",
        &[(
            "arm_kd = [50.0, 50.0, 50.0, 50.0, 15.0, 10.0, 4.0]",
            "arm_kd = [50.0, 50.0, 50.0, 50.0, 15.0, 10.0]",
        )],
    );
    assert!(
        e.ends_with("[sim] arm_kd has 6 values but there are 7 arm joints"),
        "{e}"
    );
    let e = robot_file_error(
        "panda-diffdrive",
        "gains-zero",
        &[("arm_kp = [600.0,", "arm_kp = [0.0,")],
    );
    assert!(
        e.ends_with("[sim] arm_kp[0] = 0 (joint 'panda_joint1') must be > 0"),
        "{e}"
    );
}

/// The link groups `allow_contact` lets touch: the gripper (hand and below) and the base (links no arm
/// joint moves); which of the robot file's shapes they carry.
#[test]
fn gripper_and_base_links_of_the_panda() {
    let model = panda();
    let mut gripper = model.gripper_links();
    gripper.sort();
    assert_eq!(
        gripper,
        [
            "panda_grasptarget",
            "panda_hand",
            "panda_leftfinger",
            "panda_rightfinger"
        ]
    );
    let base = model.base_links();
    assert!(
        base.iter().any(|l| l == "base_link") && base.iter().any(|l| l == "left_wheel_link"),
        "{base:?}"
    );
    assert!(
        !base
            .iter()
            .any(|l| l.starts_with("panda_link1") || l.contains("finger")),
        "{base:?}"
    );
    let g = model.collision();
    let touching: Vec<&str> = g
        .shapes
        .iter()
        .zip(&g.may_touch_allowed)
        .filter(|(_, &m)| m)
        .map(|(s, _)| s.link_name.as_str())
        .collect();
    assert_eq!(
        touching,
        ["base_link", "base_link", "base_link", "panda_hand"]
    );
}
