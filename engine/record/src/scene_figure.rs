//! A screenshot-style 3-D drawing of a recording at one moment, made from the recorded data alone:
//! the robot from `/robot_description` (its URDF's box, cylinder and sphere visuals) placed by the
//! recorded `/tf` and `/tf_static`, the world from `/world/scene`, the plan from `/mpc/plan`, and the
//! base path driven so far. Flat-shaded faces sorted back to front (a painter's algorithm), seen from
//! a perspective camera that looks at the robot. Meshes are not drawn (their links are named in the
//! caption).
use crate::convert::nanos;
use crate::plot::{ensure_font, write_png, FONT};
use crate::RecordError;
use foxglove::messages::{FrameTransform, FrameTransforms, SceneUpdate};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;

/// What a recording holds for a 3-D view (empty for format-1 recordings).
#[derive(Clone, Debug, Default)]
pub struct RecordedScene {
    /// the URDF text of `/robot_description`
    pub urdf: String,
    pub statics: Vec<FrameTransform>,
    pub world: SceneUpdate,
    /// `/tf` and `/mpc/plan` by log time (ns)
    pub tf: BTreeMap<u64, FrameTransforms>,
    pub plans: BTreeMap<u64, SceneUpdate>,
}

impl RecordedScene {
    pub fn is_empty(&self) -> bool {
        self.urdf.is_empty() || self.tf.is_empty()
    }
}

const SIZE: (u32, u32) = (1200, 800);
const FOV_Y_RAD: f64 = 0.75;

fn iso(t: &FrameTransform) -> Isometry3<f64> {
    let p = t.translation.unwrap_or_default();
    let q = t.rotation.unwrap_or_default();
    Isometry3::from_parts(
        Translation3::new(p.x, p.y, p.z),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

fn pose_of(p: &Option<foxglove::messages::Pose>) -> Isometry3<f64> {
    let p = p.unwrap_or_default();
    let (v, q) = (
        p.position.unwrap_or_default(),
        p.orientation.unwrap_or_default(),
    );
    Isometry3::from_parts(
        Translation3::new(v.x, v.y, v.z),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

/// world_from_frame of every frame reachable from "world" through `edges` (parent, child, transform).
fn world_poses(edges: &[FrameTransform]) -> BTreeMap<String, Isometry3<f64>> {
    let mut out = BTreeMap::new();
    out.insert("world".to_string(), Isometry3::identity());
    // the tree is shallow; repeat until nothing new is placed
    loop {
        let mut placed = false;
        for e in edges {
            if out.contains_key(&e.child_frame_id) {
                continue;
            }
            if let Some(parent) = out.get(&e.parent_frame_id).copied() {
                out.insert(e.child_frame_id.clone(), parent * iso(e));
                placed = true;
            }
        }
        if !placed {
            return out;
        }
    }
}

/// A flat polygon in the world with its colour.
struct Face {
    points: Vec<Point3<f64>>,
    rgb: [f64; 3],
}

fn box_faces(at: &Isometry3<f64>, size: [f64; 3], rgb: [f64; 3], out: &mut Vec<Face>) {
    let h = Vector3::new(size[0], size[1], size[2]) * 0.5;
    let corner = |sx: f64, sy: f64, sz: f64| at * Point3::new(sx * h.x, sy * h.y, sz * h.z);
    let quads = [
        [(1., -1., -1.), (1., 1., -1.), (1., 1., 1.), (1., -1., 1.)],
        [
            (-1., -1., -1.),
            (-1., -1., 1.),
            (-1., 1., 1.),
            (-1., 1., -1.),
        ],
        [(-1., 1., -1.), (-1., 1., 1.), (1., 1., 1.), (1., 1., -1.)],
        [
            (-1., -1., -1.),
            (1., -1., -1.),
            (1., -1., 1.),
            (-1., -1., 1.),
        ],
        [(-1., -1., 1.), (1., -1., 1.), (1., 1., 1.), (-1., 1., 1.)],
        [
            (-1., -1., -1.),
            (-1., 1., -1.),
            (1., 1., -1.),
            (1., -1., -1.),
        ],
    ];
    // large faces in tiles of at most TILE_M, so that sorting by depth stays right next to small ones
    for q in quads {
        let [a, b, _, d] = q.map(|(x, y, z)| corner(x, y, z));
        let (u, v) = (b - a, d - a);
        let (nu, nv) = (tiles(u.norm()), tiles(v.norm()));
        for i in 0..nu {
            for j in 0..nv {
                let at = |di: usize, dj: usize| {
                    a + u * ((i + di) as f64 / nu as f64) + v * ((j + dj) as f64 / nv as f64)
                };
                out.push(Face {
                    points: vec![at(0, 0), at(1, 0), at(1, 1), at(0, 1)],
                    rgb,
                });
            }
        }
    }
}

/// Tiles of a box face edge of `len` m.
fn tiles(len: f64) -> usize {
    const TILE_M: f64 = 0.25;
    ((len / TILE_M).ceil() as usize).clamp(1, 40)
}

/// A cylinder along its z axis (`radius_xy` per axis), centred at `at`, as a 16-sided prism.
fn cylinder_faces(
    at: &Isometry3<f64>,
    radius_xy: [f64; 2],
    length: f64,
    rgb: [f64; 3],
    out: &mut Vec<Face>,
) {
    const N: usize = 16;
    let ring = |z: f64| -> Vec<Point3<f64>> {
        (0..N)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / N as f64;
                at * Point3::new(radius_xy[0] * a.cos(), radius_xy[1] * a.sin(), z)
            })
            .collect()
    };
    let (bottom, top) = (ring(-0.5 * length), ring(0.5 * length));
    for i in 0..N {
        let j = (i + 1) % N;
        out.push(Face {
            points: vec![bottom[i], bottom[j], top[j], top[i]],
            rgb,
        });
    }
    out.push(Face { points: top, rgb });
    out.push(Face {
        points: bottom.into_iter().rev().collect(),
        rgb,
    });
}

/// The faces of the robot's URDF visuals at the link poses; also the links drawn without geometry
/// (meshes).
fn robot_faces(
    urdf: &str,
    poses: &BTreeMap<String, Isometry3<f64>>,
    out: &mut Vec<Face>,
) -> Result<Vec<String>, String> {
    let robot = urdf_rs::read_from_string(urdf).map_err(|e| format!("/robot_description: {e}"))?;
    let named: BTreeMap<&str, [f64; 3]> = robot
        .materials
        .iter()
        .filter_map(|m| {
            m.color
                .as_ref()
                .map(|c| (m.name.as_str(), [c.rgba[0], c.rgba[1], c.rgba[2]]))
        })
        .collect();
    let mut meshes = Vec::new();
    for link in &robot.links {
        let Some(world_from_link) = poses.get(&link.name) else {
            continue;
        };
        for v in &link.visual {
            let o = &v.origin;
            let link_from_visual = Isometry3::from_parts(
                Translation3::new(o.xyz[0], o.xyz[1], o.xyz[2]),
                UnitQuaternion::from_euler_angles(o.rpy[0], o.rpy[1], o.rpy[2]),
            );
            let at = world_from_link * link_from_visual;
            let rgb = v
                .material
                .as_ref()
                .and_then(|m| {
                    m.color
                        .as_ref()
                        .map(|c| [c.rgba[0], c.rgba[1], c.rgba[2]])
                        .or_else(|| named.get(m.name.as_str()).copied())
                })
                .unwrap_or([0.7, 0.7, 0.7]);
            match &v.geometry {
                urdf_rs::Geometry::Box { size } => {
                    box_faces(&at, [size[0], size[1], size[2]], rgb, out)
                }
                urdf_rs::Geometry::Cylinder { radius, length }
                | urdf_rs::Geometry::Capsule { radius, length } => {
                    cylinder_faces(&at, [*radius, *radius], *length, rgb, out)
                }
                urdf_rs::Geometry::Sphere { radius } => {
                    cylinder_faces(&at, [*radius, *radius], 2.0 * radius, rgb, out)
                }
                urdf_rs::Geometry::Mesh { .. } => meshes.push(link.name.clone()),
            }
        }
    }
    Ok(meshes)
}

fn scene_faces(scene: &SceneUpdate, poses: &BTreeMap<String, Isometry3<f64>>, out: &mut Vec<Face>) {
    for e in &scene.entities {
        let Some(frame) = poses.get(&e.frame_id) else {
            continue;
        };
        for c in &e.cubes {
            let s = c.size.unwrap_or_default();
            let k = c.color.unwrap_or_default();
            box_faces(
                &(frame * pose_of(&c.pose)),
                [s.x, s.y, s.z],
                [k.r, k.g, k.b],
                out,
            );
        }
        for c in &e.cylinders {
            let s = c.size.unwrap_or_default();
            let k = c.color.unwrap_or_default();
            cylinder_faces(
                &(frame * pose_of(&c.pose)),
                [0.5 * s.x, 0.5 * s.y],
                s.z,
                [k.r, k.g, k.b],
                out,
            );
        }
    }
}

/// A perspective camera looking from `eye` at `target`, z up.
struct Camera {
    eye: Point3<f64>,
    right: Vector3<f64>,
    up: Vector3<f64>,
    forward: Vector3<f64>,
    focal_px: f64,
}

impl Camera {
    fn new(eye: Point3<f64>, target: Point3<f64>) -> Camera {
        let forward = (target - eye).normalize();
        let right = forward.cross(&Vector3::z()).normalize();
        let up = right.cross(&forward);
        Camera {
            eye,
            right,
            up,
            forward,
            focal_px: 0.5 * SIZE.1 as f64 / (0.5 * FOV_Y_RAD).tan(),
        }
    }
    fn depth(&self, p: &Point3<f64>) -> f64 {
        (p - self.eye).dot(&self.forward)
    }
    /// Pixel coordinates, None behind the camera.
    fn project(&self, p: &Point3<f64>) -> Option<(i32, i32)> {
        let d = p - self.eye;
        let z = d.dot(&self.forward);
        (z > 0.05).then(|| {
            let x = 0.5 * SIZE.0 as f64 + self.focal_px * d.dot(&self.right) / z;
            let y = 0.5 * SIZE.1 as f64 - self.focal_px * d.dot(&self.up) / z;
            (x.round() as i32, y.round() as i32)
        })
    }
}

fn rgb8(c: [f64; 3], shade: f64) -> RGBColor {
    let f = |v: f64| ((v * shade).clamp(0.0, 1.0) * 255.0).round() as u8;
    RGBColor(f(c[0]), f(c[1]), f(c[2]))
}

/// The key of `m` nearest to `at`.
fn nearest<V>(m: &BTreeMap<u64, V>, at: u64) -> Option<u64> {
    let after = m.range(at..).next().map(|(k, _)| *k);
    let before = m.range(..=at).next_back().map(|(k, _)| *k);
    [before, after]
        .into_iter()
        .flatten()
        .min_by_key(|k| k.abs_diff(at))
}

/// Draw the recording at time `t` (s; the nearest recorded tick) into `path` (PNG). `trail` is the
/// base path (x, y) driven up to then; `caption` goes under the title.
pub fn draw_scene(
    scene: &RecordedScene,
    t: f64,
    trail: &[[f64; 2]],
    title: &str,
    path: &Path,
) -> Result<(), RecordError> {
    let perr = |m: String| RecordError::Plot {
        path: path.to_path_buf(),
        message: m,
    };
    if scene.is_empty() {
        return Err(perr(
            "the recording has no 3-D scene (recording format 1)".into(),
        ));
    }
    ensure_font().map_err(perr)?;
    let at = nanos(t);
    let tf_at = nearest(&scene.tf, at).ok_or_else(|| perr("no /tf".into()))?;
    let mut edges = scene.statics.clone();
    edges.extend(scene.tf[&tf_at].transforms.iter().cloned());
    let poses = world_poses(&edges);
    let mut faces = Vec::new();
    let meshes = robot_faces(&scene.urdf, &poses, &mut faces).map_err(perr)?;
    scene_faces(&scene.world, &poses, &mut faces);

    // look down at the robot and what it works on (the door, if any) from behind its right shoulder
    let base = poses.get("base_link").copied().unwrap_or_else(|| {
        edges
            .first()
            .and_then(|e| poses.get(&e.child_frame_id).copied())
            .unwrap_or_else(Isometry3::identity)
    });
    let ahead = base * Point3::new(0.8, 0.0, 0.5);
    let target = match poses.get("door/frame") {
        Some(door) => Point3::from(
            (ahead.coords + door.translation.vector) * 0.5 + Vector3::new(0.0, 0.0, 0.25),
        ),
        None => ahead,
    };
    // from the side the robot started on (a door's swing side), 35 degrees off that line
    let start = scene
        .tf
        .values()
        .next()
        .and_then(|f| f.transforms.first())
        .map(|t| iso(t).translation.vector);
    let back = start
        .map(|s| s - target.coords)
        .filter(|d| d.xy().norm() > 0.3);
    let yaw = match back {
        Some(d) => d.y.atan2(d.x) - 0.6,
        None => base.rotation.euler_angles().2 + std::f64::consts::PI - 0.6,
    };
    let (dist, elev) = (6.5, 0.7_f64);
    let eye =
        target + Vector3::new(yaw.cos() * elev.cos(), yaw.sin() * elev.cos(), elev.sin()) * dist;
    let cam = Camera::new(eye, target);
    let light = Vector3::new(0.4, 0.3, 1.0).normalize();

    let mut buf = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, SIZE).into_drawing_area();
        root.fill(&RGBColor(246, 247, 250))
            .map_err(|e| perr(e.to_string()))?;
        let draw_line = |pts: &[Point3<f64>], style: ShapeStyle| -> Result<(), String> {
            let px: Vec<(i32, i32)> = pts.iter().filter_map(|p| cam.project(p)).collect();
            if px.len() >= 2 {
                root.draw(&PathElement::new(px, style))
                    .map_err(|e| e.to_string())?;
            }
            Ok(())
        };
        // the floor grid, 0.5 m around the robot
        let (cx, cy) = (
            (base.translation.x / 0.5).round() * 0.5,
            (base.translation.y / 0.5).round() * 0.5,
        );
        for i in -8..=8 {
            let o = i as f64 * 0.5;
            let grey = RGBColor(215, 218, 225).stroke_width(1);
            draw_line(
                &[
                    Point3::new(cx + o, cy - 4.0, 0.0),
                    Point3::new(cx + o, cy + 4.0, 0.0),
                ],
                grey,
            )
            .map_err(perr)?;
            draw_line(
                &[
                    Point3::new(cx - 4.0, cy + o, 0.0),
                    Point3::new(cx + 4.0, cy + o, 0.0),
                ],
                grey,
            )
            .map_err(perr)?;
        }
        let trail3: Vec<Point3<f64>> = trail
            .iter()
            .map(|p| Point3::new(p[0], p[1], 0.005))
            .collect();
        draw_line(&trail3, RGBColor(120, 120, 130).stroke_width(2)).map_err(perr)?;
        // faces back to front, the ones turned away left out
        let mut visible: Vec<(f64, &Face, f64)> = faces
            .iter()
            .filter_map(|f| {
                let (a, b, c) = (f.points[0], f.points[1], f.points[2]);
                let n = (b - a).cross(&(c - a));
                let n = n.try_normalize(1e-12)?;
                let centre = f.points.iter().fold(Vector3::zeros(), |s, p| s + p.coords)
                    / f.points.len() as f64;
                let to_eye = cam.eye.coords - centre;
                (n.dot(&to_eye) > 0.0).then(|| {
                    let shade = 0.55 + 0.45 * n.dot(&light).abs();
                    (cam.depth(&Point3::from(centre)), f, shade)
                })
            })
            .collect();
        visible.sort_by(|x, y| y.0.total_cmp(&x.0));
        for (_, f, shade) in visible {
            let px: Vec<(i32, i32)> = f.points.iter().filter_map(|p| cam.project(p)).collect();
            if px.len() == f.points.len() {
                root.draw(&Polygon::new(px.clone(), rgb8(f.rgb, shade).filled()))
                    .map_err(|e| perr(e.to_string()))?;
                let mut outline = px;
                outline.push(outline[0]);
                root.draw(&PathElement::new(
                    outline,
                    rgb8(f.rgb, shade * 0.8).stroke_width(1),
                ))
                .map_err(|e| perr(e.to_string()))?;
            }
        }
        // the plan on top
        if let Some(k) = nearest(&scene.plans, at) {
            for e in &scene.plans[&k].entities {
                for l in &e.lines {
                    let c = l.color.unwrap_or_default();
                    let pts: Vec<Point3<f64>> = l
                        .points
                        .iter()
                        .map(|p| Point3::new(p.x, p.y, p.z))
                        .collect();
                    let width = if l.thickness >= 3.0 { 4 } else { 2 };
                    draw_line(&pts, rgb8([c.r, c.g, c.b], 1.0).stroke_width(width))
                        .map_err(perr)?;
                }
            }
        }
        let text = |s: &str, y: i32, size: f64| {
            root.draw(&Text::new(
                s.to_string(),
                (20, y),
                (FONT, size).into_font().color(&RGBColor(30, 30, 40)),
            ))
            .map_err(|e| perr(e.to_string()))
        };
        text(title, 18, 26.0)?;
        text(
            "plan over the horizon: predicted EE path (orange) and EE reference (green); predicted base path (blue) and base reference (cyan); grey: base path so far",
            52,
            15.0,
        )?;
        if !meshes.is_empty() {
            text(
                &format!("links with mesh visuals, not drawn: {}", meshes.join(", ")),
                74,
                14.0,
            )?;
        }
        root.present().map_err(|e| perr(e.to_string()))?;
    }
    write_png(path, SIZE, &buf).map_err(perr)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_chain_from_the_world() {
        let edge = |p: &str, c: &str, x: f64| {
            crate::convert::transform(0.0, p, c, &Isometry3::translation(x, 0.0, 0.0))
        };
        let poses = world_poses(&[
            edge("a", "b", 1.0),
            edge("world", "a", 2.0),
            edge("zz", "c", 1.0),
        ]);
        assert_eq!(poses["b"].translation.x, 3.0);
        assert!(
            !poses.contains_key("c"),
            "a frame not connected to the world is not placed"
        );
    }
}
