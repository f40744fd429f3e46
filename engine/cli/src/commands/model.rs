//! `wbmpc model`: load a robot file, print its summary and, for a state, the EE pose, Jacobian and m(q).
use crate::paths;
use anyhow::{bail, Context, Result};
use nalgebra::{DMatrix, Isometry3};
use serde_json::{json, Value};
use wbmpc_core::model::{world_from_base, BaseKind, KinematicsData, RobotModel};

/// The robot every command uses without `--robot` (one of the files in sim/robots/).
pub const DEFAULT_ROBOT: &str = "panda-diffdrive";

#[derive(clap::Args, Debug)]
pub struct ModelArgs {
    /// robot name (looked up in sim/robots/) or path to a robot .toml file
    #[arg(long, default_value = DEFAULT_ROBOT)]
    pub robot: String,
    /// whole-body state x,y,theta,q1,..,qn (m, rad); default: base at the origin, arm in the ready pose
    #[arg(long, allow_hyphen_values = true)]
    pub state: Option<String>,
    /// print one JSON object instead of the table
    #[arg(long)]
    pub json: bool,
    /// check this robot file (instead of --robot): what it leaves to defaults or probably gets wrong;
    /// exit 2 on an error that stops it loading
    #[arg(long, value_name = "FILE")]
    pub check: Option<String>,
}

pub fn load_robot(name_or_path: &str) -> Result<RobotModel> {
    Ok(RobotModel::resolve(
        name_or_path,
        &paths::project()?.robots_dir(),
    )?)
}

pub fn parse_state(model: &RobotModel, text: &str) -> Result<Vec<f64>> {
    let values: Vec<f64> = text
        .split(',')
        .enumerate()
        .map(|(i, s)| {
            s.trim().parse::<f64>().with_context(|| {
                format!("--state entry {} ('{}') is not a number", i + 1, s.trim())
            })
        })
        .collect::<Result<_>>()?;
    if values.len() != model.nx() {
        bail!(
            "--state has {} values but robot '{}' has {} state entries ({})",
            values.len(),
            model.name(),
            model.nx(),
            model.state_names().join(", ")
        );
    }
    for (i, v) in values.iter().enumerate() {
        if !v.is_finite() {
            bail!(
                "--state entry {} ({}) is not finite",
                i + 1,
                model.state_names()[i]
            );
        }
    }
    for (j, joint) in model.arm_joints().iter().enumerate() {
        let q = values[3 + j];
        if q < joint.lower || q > joint.upper {
            bail!(
                "--state: joint '{}' = {q} rad is outside its limits [{}, {}]",
                joint.name,
                joint.lower,
                joint.upper
            );
        }
    }
    Ok(values)
}

fn pose_json(t: &Isometry3<f64>) -> Value {
    let q = t.rotation.coords; // nalgebra stores [x, y, z, w]
    json!({ "position": [t.translation.x, t.translation.y, t.translation.z], "quaternion_xyzw": [q[0], q[1], q[2], q[3]] })
}

pub fn run(args: &ModelArgs) -> Result<()> {
    let model = load_robot(args.check.as_deref().unwrap_or(&args.robot))?;
    let x = match &args.state {
        Some(s) => parse_state(&model, s)?,
        None => model.default_state().as_slice().to_vec(),
    };
    let mut data = KinematicsData::new(&model);
    let mut jac = DMatrix::zeros(6, model.nx());
    let world_from_ee = model.ee_jacobian(&x, &mut data, &mut jac);
    let world_from_base = world_from_base(x[0], x[1], x[2]);
    let manip = model.manipulability(&x[3..], 0.0, &mut data);
    model.forward_kinematics(&x[3..], &mut data);
    let base = match model.base() {
        BaseKind::DiffDrive {
            wheel_radius,
            track_width,
        } => {
            json!({"kind": "diff-drive", "wheel_radius_m": wheel_radius, "track_width_m": track_width})
        }
        BaseKind::Omni => json!({"kind": "omni"}),
    };
    // the MPC's bounds (as wbmpc_core::ocp builds them): URDF limits less the margin, velocities scaled
    let nb = model.base().n_controls();
    let m = model.position_margin();
    let q_lo: Vec<f64> = model.arm_joints().iter().map(|j| j.lower + m).collect();
    let q_hi: Vec<f64> = model.arm_joints().iter().map(|j| j.upper - m).collect();
    let v_max: Vec<f64> = model
        .arm_joints()
        .iter()
        .map(|j| j.velocity * model.velocity_scale())
        .collect();
    let joints: Vec<Value> = model
        .arm_joints()
        .iter()
        .enumerate()
        .map(|(i, j)| json!({"name": j.name, "lower_rad": j.lower, "upper_rad": j.upper, "velocity_max_radps": j.velocity, "effort_max": j.effort,
            "effective": {"lower_rad": q_lo[i], "upper_rad": q_hi[i], "velocity_max_radps": v_max[i]}}))
        .collect();
    let findings: Vec<Value> = model
        .findings()
        .iter()
        .map(|f| json!({"field": f.field, "message": f.message}))
        .collect();
    let frames: Vec<Value> = (0..model.n_frames())
        .map(|i| {
            let t = world_from_base * data.base_from_link[i];
            json!({"name": model.frame_name(wbmpc_core::model::FrameId(i)), "world_from_frame": pose_json(&t)})
        })
        .collect();
    let jac_rows: Vec<Vec<f64>> = (0..6)
        .map(|r| (0..model.nx()).map(|c| jac[(r, c)]).collect())
        .collect();
    let out = json!({
        "robot": model.name(),
        "robot_file": model.toml_path().display().to_string(),
        "urdf": model.urdf_path().display().to_string(),
        "base": base,
        "base_link": model.base_link(),
        "ee_link": model.ee_link(),
        "arm_joints": model.arm_joints().iter().map(|j| j.name.clone()).collect::<Vec<_>>(),
        "joints": joints,
        "state_names": model.state_names(),
        "control_names": model.control_names(),
        "state": x,
        "world_from_base": pose_json(&world_from_base),
        "world_from_ee": pose_json(&world_from_ee),
        "jacobian": jac_rows,
        "manipulability": manip,
        "frames": frames,
        "collision_circles": model.collision_circles().iter().map(|c| json!({"link": c.link_name, "offset_m": [c.offset.x, c.offset.y, c.offset.z], "radius_m": c.radius})).collect::<Vec<_>>(),
        "limits": {"position_margin_rad": model.position_margin(), "velocity_scale": model.velocity_scale(), "base_control_max": model.base_control_max()},
        "findings": findings,
    });
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
        return Ok(());
    }
    println!(
        "robot      {}  ({})",
        model.name(),
        model.toml_path().display()
    );
    println!("urdf       {}", model.urdf_path().display());
    println!(
        "base       {}  base link '{}'",
        out["base"],
        model.base_link()
    );
    let o = model.link_from_ee().translation.vector;
    println!(
        "ee         link '{}', offset ({:.4}, {:.4}, {:.4}) m",
        model.ee_link(),
        o.x,
        o.y,
        o.z
    );
    if let Some(g) = model.gripper() {
        println!(
            "gripper    joints {} (open {}, closed {}), hand link '{}'",
            g.joints.join(", "),
            g.open,
            g.closed,
            g.hand_link
        );
    }
    println!(
        "state      nx = {} ({}),  nu = {} ({})",
        model.nx(),
        model.state_names().join(", "),
        model.nu(),
        model.control_names().join(", ")
    );
    println!(
        "\narm joints            URDF: lower [rad]  upper [rad]  vmax [rad/s]   MPC (margin {} rad, velocity x {}): lower  upper  vmax",
        model.position_margin(),
        model.velocity_scale()
    );
    for (i, j) in model.arm_joints().iter().enumerate() {
        println!(
            "  {:<20} {:>16.4} {:>12.4} {:>12.4}   {:>10.4} {:>8.4} {:>8.4}",
            j.name, j.lower, j.upper, j.velocity, q_lo[i], q_hi[i], v_max[i]
        );
    }
    let base_names = &model.control_names()[..nb];
    println!(
        "base limits  {}",
        base_names
            .iter()
            .zip(model.base_control_max())
            .map(|(n, v)| format!("|{n}| <= {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "\nstate      [{}]",
        x.iter()
            .map(|v| format!("{v:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let p = world_from_ee.translation.vector;
    let q = world_from_ee.rotation.coords;
    println!("EE pose    position [m] ({:.4}, {:.4}, {:.4})  quaternion xyzw ({:.4}, {:.4}, {:.4}, {:.4})", p.x, p.y, p.z, q[0], q[1], q[2], q[3]);
    println!("m(q)       {manip:.5}  (translational manipulability of the arm)");
    println!(
        "\nEE Jacobian (world frame; rows vx vy vz wx wy wz; columns {})",
        model.state_names().join(" ")
    );
    for r in 0..6 {
        println!(
            "  {}",
            (0..model.nx())
                .map(|c| format!("{:>8.4}", jac[(r, c)]))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    println!("\ncollision circles: {}", model.collision_circles().len());
    for c in model.collision_circles() {
        println!(
            "  {:<14} offset ({:.2}, {:.2}, {:.2}) m  radius {:.2} m",
            c.link_name, c.offset.x, c.offset.y, c.offset.z, c.radius
        );
    }
    if args.check.is_some() {
        println!(
            "\ncheck: the file loads (every rule passed); {} finding(s)",
            model.findings().len()
        );
        for f in model.findings() {
            println!("  {}: {}", f.field, f.message);
        }
    }
    Ok(())
}
