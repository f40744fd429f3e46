//! Forward kinematics and the EE Jacobian of every robot file in sim/robots/ against pybullet's own of the same
//! URDF, 100 seeded random states each, every link frame. pybullet 3.2.7 from PyPI is built in single precision
//! (getLinkState returns float32 values: 1.221 -> 1.2209999561309814), so the agreement is bounded by
//! float32 rounding of coordinates of a few metres (~2.4e-7 m); we assert 1e-6 m and 1e-6 rad (1e-5 for the
//! Jacobian, whose entries pybullet computes from those float32 frames).
use crate::common::{robot_files, root, venv_python};
use nalgebra::DMatrix;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io::Write;
use std::process::{Command, Stdio};
use std::sync::Arc;
use wbmpc_core::model::RobotModel;
use wbmpc_core::model::{world_from_base, KinematicsData};

#[test]
fn forward_kinematics_and_jacobian_match_pybullet_for_every_robot_file() {
    let files = robot_files();
    assert!(files.len() >= 3, "{files:?}");
    for f in files {
        let model = Arc::new(RobotModel::load(&f).unwrap_or_else(|e| panic!("{e}")));
        compare_with_pybullet(&model);
    }
}

fn compare_with_pybullet(model: &RobotModel) {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let states: Vec<Vec<f64>> = (0..100)
        .map(|_| {
            let mut x = vec![
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-3.1..3.1),
            ];
            x.extend(
                model
                    .arm_joints()
                    .iter()
                    .map(|j| rng.gen_range(j.lower..j.upper)),
            );
            x
        })
        .collect();
    let req = serde_json::json!({"robot": model.toml_path(), "states": states});
    let mut child = Command::new(venv_python())
        .args(["-m", "wbmpc_sim.fk_reference"])
        .env("PYTHONPATH", root().join("sim"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start python");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(req.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "fk_reference failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["pybullet_version"], "3.2.7");
    let mut data = KinematicsData::new(model);
    let (mut worst_p, mut worst_r, mut compared) = (0.0f64, 0.0f64, 0);
    let mut worst_j = 0.0f64;
    let mut jac = DMatrix::zeros(6, model.nx());
    let jacobians = v["ee_jacobians"].as_array().unwrap();
    assert_eq!(jacobians.len(), states.len());
    for ((x, poses), theirs) in states
        .iter()
        .zip(v["poses"].as_array().unwrap())
        .zip(jacobians)
    {
        model.ee_jacobian(x, &mut data, &mut jac);
        for (block, rows) in [("linear", 0), ("angular", 3)] {
            for (r, row) in theirs[block].as_array().unwrap().iter().enumerate() {
                for (c, val) in row.as_array().unwrap().iter().enumerate() {
                    worst_j = worst_j.max((jac[(rows + r, 3 + c)] - val.as_f64().unwrap()).abs());
                }
            }
        }
        model.forward_kinematics(&x[3..], &mut data);
        let wb = world_from_base(x[0], x[1], x[2]);
        for (name, pose) in poses.as_object().unwrap() {
            let id = model
                .frame_id(name)
                .unwrap_or_else(|| panic!("pybullet link {name} not in the model"));
            let ours = wb * data.base_from_link[id.0];
            let p: Vec<f64> = pose["position"]
                .as_array()
                .unwrap()
                .iter()
                .map(|a| a.as_f64().unwrap())
                .collect();
            let q: Vec<f64> = pose["quaternion_xyzw"]
                .as_array()
                .unwrap()
                .iter()
                .map(|a| a.as_f64().unwrap())
                .collect();
            let theirs_r = UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]));
            worst_p =
                worst_p.max((ours.translation.vector - Vector3::new(p[0], p[1], p[2])).norm());
            worst_r = worst_r.max(ours.rotation.angle_to(&theirs_r));
            compared += 1;
        }
    }
    assert_eq!(
        compared,
        100 * model.n_frames(),
        "every link of every state compared"
    );
    assert!(
        worst_p < 1e-6 && worst_r < 1e-6,
        "{}: worst position error {worst_p:.3e} m, rotation {worst_r:.3e} rad",
        model.name()
    );
    assert!(
        worst_j < 1e-5,
        "{}: worst EE Jacobian entry differs by {worst_j:.3e}",
        model.name()
    );
    eprintln!(
        "{}: fk vs pybullet: {compared} frames, worst {worst_p:.2e} m / {worst_r:.2e} rad; Jacobian {worst_j:.2e}",
        model.name()
    );
}
