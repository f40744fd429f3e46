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
    /// print collision shapes for the robot file (TOML to paste), proposed from its URDF's collision
    /// geometry; works on a robot file that does not load yet (only its `urdf` key is read)
    #[arg(long)]
    pub collision: bool,
    /// sample this many arm postures within the joint limits and list every checked self pair with
    /// the smallest distance its shapes came to; the pairs that never come within the margin are
    /// printed as `collision.allowed_pairs` to paste (MoveIt's "never in collision" test)
    #[arg(long, value_name = "SAMPLES", num_args = 0..=1, default_missing_value = "10000")]
    pub self_pairs: Option<usize>,
}

/// `--collision`: the URDF named by the robot file, proposals as TOML on stdout.
fn propose(name_or_path: &str) -> Result<()> {
    let robots = paths::project()?.robots_dir();
    let p = std::path::Path::new(name_or_path);
    let toml_path = if p.extension().is_some_and(|e| e == "toml") || p.components().count() > 1 {
        p.to_path_buf()
    } else {
        robots.join(format!("{name_or_path}.toml"))
    };
    let text = std::fs::read_to_string(&toml_path)
        .with_context(|| format!("cannot read robot file {}", toml_path.display()))?;
    let value: toml::Value = toml::from_str(&text)
        .with_context(|| format!("{}: not valid TOML", toml_path.display()))?;
    let Some(urdf) = value.get("urdf").and_then(|u| u.as_str()) else {
        bail!("{}: no `urdf = \"...\"` key", toml_path.display());
    };
    let urdf_path = toml_path
        .parent()
        .unwrap_or(std::path::Path::new("."))
        .join(urdf);
    let shapes =
        wbmpc_core::model::propose_collision_shapes(&urdf_path, &crate::recording::mesh_search())?;
    println!(
        "# collision shapes proposed from {} ({} shapes; each covers its URDF geometry: check and tighten,\n\
         # then replace the robot file's collision shapes with them; `wbmpc model --check` tests the result)",
        urdf_path.display(),
        shapes.len()
    );
    print!("{}", wbmpc_core::model::proposals_toml(&shapes));
    Ok(())
}

/// `--self-pairs N`: the sampled distances of every checked self pair, and the pairs that never came
/// within the margin as TOML.
fn self_pairs(model: &RobotModel, samples: usize) -> Result<()> {
    if !(1..=10_000_000).contains(&samples) {
        bail!("--self-pairs {samples}: sample between 1 and 10000000 postures");
    }
    let g = model.collision();
    if g.self_pairs.is_empty() {
        println!(
            "{}: no self pairs are checked (no collision shapes on links an arm joint moves)",
            model.name()
        );
        return Ok(());
    }
    let pairs = model.sample_self_distances(samples, 0);
    println!(
        "{} checked link pairs over the ready pose and {samples} sampled postures (seed 0), self margin {} m:",
        pairs.len(),
        g.self_margin_m
    );
    println!("  {:<24} {:<24} {:>16}", "link", "link", "min distance [m]");
    for p in &pairs {
        println!("  {:<24} {:<24} {:>16.3}", p.a, p.b, p.min_distance_m);
    }
    let never: Vec<String> = g
        .allowed_pairs
        .iter()
        .map(|[a, b]| format!("[\"{a}\", \"{b}\"]"))
        .chain(
            pairs
                .iter()
                .filter(|p| p.min_distance_m > g.self_margin_m)
                .map(|p| format!("[\"{}\", \"{}\"]", p.a, p.b)),
        )
        .collect();
    println!(
        "\n# the robot file's allowed pairs and the pairs that never came within the margin in {samples} postures\n\
         # (a pair that can meet only in postures the samples missed would go unchecked: sample more for a\n\
         # finer answer); in the robot file's [collision] table:\nallowed_pairs = [{}]",
        never.join(", ")
    );
    Ok(())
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
    if args.collision {
        return propose(args.check.as_deref().unwrap_or(&args.robot));
    }
    let model = load_robot(args.check.as_deref().unwrap_or(&args.robot))?;
    if let Some(samples) = args.self_pairs {
        return self_pairs(&model, samples);
    }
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
    let self_clearance = self_clearance(&model, &x, &data);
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
        "collision": {
            "margin_m": model.collision().margin_m,
            "self_margin_m": model.collision().self_margin_m,
            "shapes": model.collision().shapes.iter().map(shape_json).collect::<Vec<_>>(),
            "self_pairs": model.collision().self_pairs.len(),
            "self_clearance_m": self_clearance.0,
            "self_clearance_pair": self_clearance.1,
        },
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
    let g = model.collision();
    println!(
        "\ncollision shapes: {} ({} self pairs checked, margin {} m, self margin {} m; self clearance at this state {:.3} m{})",
        g.shapes.len(),
        g.self_pairs.len(),
        g.margin_m,
        g.self_margin_m,
        self_clearance.0,
        self_clearance
            .1
            .as_ref()
            .map_or(String::new(), |p| format!(", {p}"))
    );
    for s in &g.shapes {
        let (a, b) = s.segment();
        let v = |p: nalgebra::Vector3<f64>| format!("({:.3}, {:.3}, {:.3})", p.x, p.y, p.z);
        match s.kind_name() {
            "sphere" => println!(
                "  {:<18} sphere  centre {} m  radius {:.3} m",
                s.link_name,
                v(a),
                s.radius
            ),
            _ => println!(
                "  {:<18} capsule {} - {} m  radius {:.3} m",
                s.link_name,
                v(a),
                v(b),
                s.radius
            ),
        }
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

fn shape_json(s: &wbmpc_core::collision::RobotShape) -> Value {
    let (a, b) = s.segment();
    json!({"link": s.link_name, "kind": s.kind_name(), "a_m": [a.x, a.y, a.z], "b_m": [b.x, b.y, b.z], "radius_m": s.radius})
}

/// The smallest distance between two self-checked shapes at `x` and which ones ("a / b").
fn self_clearance(model: &RobotModel, x: &[f64], kin: &KinematicsData) -> (f64, Option<String>) {
    let g = model.collision();
    let mut rows = wbmpc_core::collision::CollisionRows::new(model.nx(), 0);
    let (d, pair) = rows.clearance(g, x, kin, &wbmpc_core::collision::Obstacles::default());
    let names = pair.map(|p| match p {
        wbmpc_core::collision::PairRef::Robot { a, b } => {
            format!("{} / {}", g.label(a), g.label(b))
        }
        wbmpc_core::collision::PairRef::World { shape, .. } => g.label(shape),
    });
    (d, names)
}
