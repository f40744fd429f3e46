//! `propose_collision_shapes`: robot-file collision shapes proposed from a URDF's collision geometry,
//! for `wbmpc model --collision`. Each shape covers its URDF geometry: a sphere is itself, a cylinder a
//! capsule along its axis over its full length, a box a capsule along its longest side whose radius
//! holds the cross-section (or a sphere when the box is nearly a cube), and a mesh (STL or OBJ) the
//! tighter of a capsule along its principal axis and a sphere, both fitted around its vertices. A
//! mesh that cannot be found or read gets a capsule along the link's bone (link origin to child
//! joint) with a guessed radius, marked to check.
use super::error::ModelError;
use super::mesh::{self, find_mesh, mesh_vertices};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use std::fmt::Write;
use std::path::{Path, PathBuf};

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

/// The radius given to the bone capsule of a mesh that could not be read, m.
pub const MESH_GUESS_RADIUS_M: f64 = 0.05;

/// Shapes covering every link's collision geometry in the URDF at `urdf_path`; mesh files are looked
/// for in the URDF's folder, then in `mesh_roots` (`package://` as in `find_mesh`).
pub fn propose_collision_shapes(
    urdf_path: &Path,
    mesh_roots: &[PathBuf],
) -> Result<Vec<ProposedShape>, ModelError> {
    let text = std::fs::read_to_string(urdf_path)
        .map_err(|e| ModelError::new(urdf_path, format!("cannot read file: {e}")))?;
    let robot = urdf_rs::read_from_string(&text)
        .map_err(|e| ModelError::new(urdf_path, format!("not a valid URDF: {e}")))?;
    let roots = mesh::mesh_roots(urdf_path, mesh_roots);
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
                urdf_rs::Geometry::Mesh { filename, scale } => {
                    let scale = scale.map_or(Vector3::repeat(1.0), |s| Vector3::from(s.0));
                    let read = find_mesh(filename, &roots)
                        .ok_or_else(|| "not found".to_string())
                        .and_then(|path| mesh_vertices(&path, scale));
                    match read {
                        Ok(vertices) => {
                            let in_link: Vec<Point3<f64>> =
                                vertices.iter().map(|v| pose * v).collect();
                            let (a, b, r) = covering_shape(&in_link);
                            let note = format!(
                                "mesh {filename}: fitted around its {} vertices",
                                in_link.len()
                            );
                            (a, b, r, note)
                        }
                        Err(why) => {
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
                                format!(
                                    "mesh {filename} not read ({why}): a guess along the link, CHECK IT"
                                ),
                            )
                        }
                    }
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

/// The tighter (by volume) of two shapes that hold every point of `points`: a capsule along their
/// principal axis, centred on their extent across it, with the shortest segment that still covers
/// the ends; and a sphere about the centre of their bounding box. Returns (a, b, radius), a == b for
/// a sphere.
pub fn covering_shape(points: &[Point3<f64>]) -> (Vector3<f64>, Vector3<f64>, f64) {
    let n = points.len().max(1) as f64;
    let centroid = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p.coords - centroid;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let imax = eig.eigenvalues.imax();
    let axis = eig.eigenvectors.column(imax).normalize();
    let axis = if axis.iter().all(|v| v.is_finite()) {
        axis
    } else {
        Vector3::z()
    };
    let u = axis.cross(&Vector3::x());
    let u = if u.norm() > 0.1 {
        u.normalize()
    } else {
        axis.cross(&Vector3::y()).normalize()
    };
    let v = axis.cross(&u);
    // the line through the centre of the points' extent across the axis
    let across = |p: &Point3<f64>| {
        let d = p.coords - centroid;
        (d.dot(&u), d.dot(&v))
    };
    let (mut lo, mut hi) = (
        (f64::INFINITY, f64::INFINITY),
        (f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    for p in points {
        let (x, y) = across(p);
        lo = (lo.0.min(x), lo.1.min(y));
        hi = (hi.0.max(x), hi.1.max(y));
    }
    let origin = centroid + 0.5 * (lo.0 + hi.0) * u + 0.5 * (lo.1 + hi.1) * v;
    let perp = |p: &Point3<f64>| {
        let d = p.coords - origin;
        (d - d.dot(&axis) * axis).norm()
    };
    let r = points.iter().map(perp).fold(0.0, f64::max);
    // the segment [s_lo, s_hi] along the axis: each point needs an end within sqrt(r^2 - perp^2)
    let (mut s_lo, mut s_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in points {
        let t = (p.coords - origin).dot(&axis);
        let reach = (r * r - perp(p).powi(2)).max(0.0).sqrt();
        s_hi = s_hi.max(t - reach);
        s_lo = s_lo.min(t + reach);
    }
    let (s_lo, s_hi) = if s_lo >= s_hi {
        let mid = 0.5 * (s_lo + s_hi);
        (mid, mid)
    } else {
        (s_lo, s_hi)
    };
    let capsule = (origin + s_lo * axis, origin + s_hi * axis, r);
    let capsule_volume =
        std::f64::consts::PI * r * r * (s_hi - s_lo) + 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    let (mut blo, mut bhi) = (
        Vector3::repeat(f64::INFINITY),
        Vector3::repeat(f64::NEG_INFINITY),
    );
    for p in points {
        blo = blo.inf(&p.coords);
        bhi = bhi.sup(&p.coords);
    }
    let centre = 0.5 * (blo + bhi);
    let radius = points
        .iter()
        .map(|p| (p.coords - centre).norm())
        .fold(0.0, f64::max);
    if 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3) < capsule_volume {
        (centre, centre, radius)
    } else {
        capsule
    }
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
        let p = propose_collision_shapes(&urdf, &[]).unwrap();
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

    /// Distance from `p` to the segment a-b.
    fn to_segment(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
        let ab = b - a;
        let t = if ab.norm_squared() > 0.0 {
            ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (p - (a + t * ab)).norm()
    }

    #[test]
    fn meshes_get_a_fitted_shape_that_holds_every_vertex() {
        let dir = std::env::temp_dir().join(format!("wbmpc-proposal-mesh-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("arm/meshes")).unwrap();
        // a cylinder of radius 0.06 from z 0 to 0.3 about a tilted axis, offset from the link origin:
        // rings of 24 vertices as a triangle strip, written as binary STL
        let axis = Vector3::new(0.3, 0.2, 1.0).normalize();
        let u = axis.cross(&Vector3::x()).normalize();
        let v = axis.cross(&u);
        let offset = Vector3::new(0.02, -0.05, 0.01);
        let ring = |z: f64, k: usize| {
            let a = k as f64 * std::f64::consts::TAU / 24.0;
            offset + z * axis + 0.06 * (a.cos() * u + a.sin() * v)
        };
        let vtx = |p: Vector3<f64>| stl_io::Vertex::new([p.x as f32, p.y as f32, p.z as f32]);
        let mut tris = Vec::new();
        for k in 0..24 {
            let (p0, p1) = (ring(0.0, k), ring(0.0, (k + 1) % 24));
            let (q0, q1) = (ring(0.3, k), ring(0.3, (k + 1) % 24));
            for t in [[p0, p1, q0], [p1, q1, q0]] {
                tris.push(stl_io::Triangle {
                    normal: stl_io::Normal::new([0.0, 0.0, 0.0]),
                    vertices: t.map(vtx),
                });
            }
        }
        let stl = dir.join("arm/meshes/link1.stl");
        stl_io::write_stl(&mut std::fs::File::create(&stl).unwrap(), tris.iter()).unwrap();
        // a cube of side 0.1 as OBJ, scaled by 2 in the URDF
        let mut obj = String::new();
        for i in 0..8 {
            let c = |b: usize| if i & b != 0 { 0.05 } else { -0.05 };
            obj.push_str(&format!("v {} {} {}\n", c(1), c(2), c(4)));
        }
        obj.push_str("f 1 2 4 3\nf 5 6 8 7\nf 1 2 6 5\nf 3 4 8 7\nf 1 3 7 5\nf 2 4 8 6\n");
        std::fs::write(dir.join("arm/meshes/hand.obj"), obj).unwrap();
        let urdf = dir.join("arm/r.urdf");
        std::fs::write(
            &urdf,
            r#"<robot name="r">
  <link name="l1"><collision><geometry><mesh filename="package://arm/meshes/link1.stl"/></geometry></collision></link>
  <link name="hand"><collision><origin xyz="0 0 0.1"/><geometry><mesh filename="meshes/hand.obj" scale="2 2 2"/></geometry></collision></link>
  <link name="gone"><collision><geometry><mesh filename="package://arm/meshes/missing.stl"/></geometry></collision></link>
  <joint name="j" type="fixed"><parent link="l1"/><child link="hand"/></joint>
  <joint name="k" type="fixed"><parent link="hand"/><child link="gone"/></joint>
</robot>"#,
        )
        .unwrap();
        let p = propose_collision_shapes(&urdf, std::slice::from_ref(&dir)).unwrap();
        assert_eq!(p.len(), 3);
        // the cylinder: a capsule whose radius is the cylinder's (to the STL's f32 rounding) and
        // that holds every vertex
        let (a, b, r) = (p[0].a, p[0].b, p[0].radius_m);
        assert!((r - 0.06).abs() < 1e-4, "radius {r}");
        assert!(
            ((b - a).normalize().dot(&axis)).abs() > 0.999,
            "axis {a} {b}"
        );
        for t in &tris {
            for w in &t.vertices {
                let w = Vector3::new(f64::from(w.0[0]), f64::from(w.0[1]), f64::from(w.0[2]));
                assert!(to_segment(&w, &a, &b) <= r + 1e-9, "vertex {w} outside");
            }
        }
        assert!(
            p[0].note.contains("fitted around its 48 vertices"),
            "{}",
            p[0].note
        );
        // the cube, scaled to side 0.2 and moved up 0.1: a shape about its centre that holds its
        // corners and is no bigger than the sphere through them
        let (a, b, r) = (p[1].a, p[1].b, p[1].radius_m);
        assert!(
            (0.5 * (a + b) - Vector3::new(0.0, 0.0, 0.1)).norm() < 1e-6,
            "{a} {b}"
        );
        assert!(r <= 0.1 * 3f64.sqrt() + 1e-6, "radius {r}");
        for i in 0..8 {
            let c = |bit: usize| if i & bit != 0 { 0.1 } else { -0.1 };
            let corner = Vector3::new(c(1), c(2), 0.1 + c(4));
            assert!(
                to_segment(&corner, &a, &b) <= r + 1e-9,
                "corner {corner} outside"
            );
        }
        // a mesh that is not there: the bone guess, marked
        assert_eq!(p[2].radius_m, MESH_GUESS_RADIUS_M);
        assert!(p[2].note.contains("not read (not found)"), "{}", p[2].note);
        std::fs::remove_dir_all(&dir).ok();
    }
}
