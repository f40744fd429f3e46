//! `propose_collision_shapes`: robot-file collision shapes proposed from a URDF's collision geometry,
//! for `wbmpc model --collision`. Each shape covers its URDF primitive (a sphere is itself, a cylinder a
//! capsule along its axis over its full length, a box a capsule along its longest side whose radius
//! holds the cross-section, or a sphere when the box is nearly a cube); a mesh is not read: it gets a
//! capsule along the link's bone (link origin to child joint) with a guessed radius, marked to check.
use super::error::ModelError;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use std::fmt::Write;
use std::path::Path;

/// A proposed shape on `link` (link frame, m); `note` says how it was made.
#[derive(Clone, Debug, PartialEq)]
pub struct ProposedShape {
    pub link: String,
    /// a sphere when a == b
    pub a: Vector3<f64>,
    pub b: Vector3<f64>,
    pub radius_m: f64,
    pub note: String,
}

/// The radius given to a mesh link's bone capsule, m.
pub const MESH_GUESS_RADIUS_M: f64 = 0.05;

/// Shapes covering every link's collision geometry in the URDF at `urdf_path`.
pub fn propose_collision_shapes(urdf_path: &Path) -> Result<Vec<ProposedShape>, ModelError> {
    let text = std::fs::read_to_string(urdf_path)
        .map_err(|e| ModelError::new(urdf_path, format!("cannot read file: {e}")))?;
    let robot = urdf_rs::read_from_string(&text)
        .map_err(|e| ModelError::new(urdf_path, format!("not a valid URDF: {e}")))?;
    let mut out = Vec::new();
    for link in &robot.links {
        for c in &link.collision {
            let (xyz, rpy) = (c.origin.xyz.0, c.origin.rpy.0);
            let pose = Isometry3::from_parts(
                Translation3::new(xyz[0], xyz[1], xyz[2]),
                UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
            );
            let along = |axis: Vector3<f64>, half: f64| {
                (
                    (pose * Point3::from(-half * axis)).coords,
                    (pose * Point3::from(half * axis)).coords,
                )
            };
            let (a, b, radius_m, note) = match &c.geometry {
                urdf_rs::Geometry::Sphere { radius } => {
                    let p = pose.translation.vector;
                    (p, p, *radius, format!("URDF sphere r {radius}"))
                }
                urdf_rs::Geometry::Cylinder { radius, length }
                | urdf_rs::Geometry::Capsule { radius, length } => {
                    let (a, b) = along(Vector3::z(), 0.5 * length);
                    (
                        a,
                        b,
                        *radius,
                        format!("URDF cylinder r {radius} length {length}"),
                    )
                }
                urdf_rs::Geometry::Box { size } => {
                    let s = size.0;
                    let long = (0..3).max_by(|&i, &j| s[i].total_cmp(&s[j])).unwrap_or(0);
                    let short = s.iter().cloned().fold(f64::INFINITY, f64::min);
                    let note = format!("URDF box {} x {} x {}", s[0], s[1], s[2]);
                    if s[long] <= 1.5 * short {
                        let r = 0.5 * (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
                        let p = pose.translation.vector;
                        (p, p, r, note)
                    } else {
                        let cross: f64 = (0..3)
                            .filter(|&i| i != long)
                            .map(|i| 0.25 * s[i] * s[i])
                            .sum();
                        let (a, b) = along(Vector3::ith(long, 1.0), 0.5 * s[long]);
                        (a, b, cross.sqrt(), note)
                    }
                }
                urdf_rs::Geometry::Mesh { filename, .. } => {
                    let child = robot
                        .joints
                        .iter()
                        .filter(|j| j.parent.link == link.name)
                        .map(|j| Vector3::from(j.origin.xyz.0))
                        .max_by(|p, q| p.norm().total_cmp(&q.norm()))
                        .unwrap_or_else(Vector3::zeros);
                    (
                        Vector3::zeros(),
                        child,
                        MESH_GUESS_RADIUS_M,
                        format!("mesh {filename} not read: a guess along the link, CHECK IT"),
                    )
                }
            };
            out.push(ProposedShape {
                link: link.name.clone(),
                a,
                b,
                radius_m,
                note,
            });
        }
    }
    Ok(out)
}

/// The proposals as robot-file TOML (`[[collision_spheres]]` and `[[collision_capsules]]`).
pub fn proposals_toml(shapes: &[ProposedShape]) -> String {
    let v = |p: &Vector3<f64>| format!("[{:.4}, {:.4}, {:.4}]", p.x, p.y, p.z);
    let mut s = String::new();
    for p in shapes {
        let _ = writeln!(s, "# {}", p.note);
        if p.a == p.b {
            let _ = writeln!(
                s,
                "[[collision_spheres]]\nlink = \"{}\"\ncenter_m = {}\nradius_m = {:.4}\n",
                p.link,
                v(&p.a),
                p.radius_m
            );
        } else {
            let _ = writeln!(
                s,
                "[[collision_capsules]]\nlink = \"{}\"\na_m = {}\nb_m = {}\nradius_m = {:.4}\n",
                p.link,
                v(&p.a),
                v(&p.b),
                p.radius_m
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_become_covering_shapes() {
        let dir = std::env::temp_dir().join(format!("wbmpc-proposal-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let urdf = dir.join("r.urdf");
        std::fs::write(
            &urdf,
            r#"<robot name="r">
  <link name="a"><collision><origin xyz="0 0 0.3"/><geometry><box size="0.6 0.4 0.2"/></geometry></collision></link>
  <link name="b"><collision><origin xyz="0 0 -0.1" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.05" length="0.2"/></geometry></collision></link>
  <link name="c"><collision><geometry><sphere radius="0.03"/></geometry></collision></link>
  <joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint>
  <joint name="k" type="fixed"><parent link="b"/><child link="c"/></joint>
</robot>"#,
        )
        .unwrap();
        let p = propose_collision_shapes(&urdf).unwrap();
        assert_eq!(p.len(), 3);
        // the box: a capsule along x at z 0.3 holding the 0.4 x 0.2 cross-section
        assert!((p[0].a - Vector3::new(-0.3, 0.0, 0.3)).norm() < 1e-12);
        assert!((p[0].radius_m - (0.04f64 + 0.01).sqrt()).abs() < 1e-12);
        // the cylinder turned onto y (roll pi/2 takes z to -y)
        assert!(
            (p[1].a - Vector3::new(0.0, 0.1, -0.1)).norm() < 1e-9,
            "{}",
            p[1].a
        );
        assert_eq!(p[2].a, p[2].b);
        let toml = proposals_toml(&p);
        assert!(toml.contains("[[collision_spheres]]") && toml.contains("[[collision_capsules]]"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
