//! The experiments' combined figures (several runs in one figure), drawn by `wbmpc_record::figures`:
//! `manipulability/base_paths.png` and `door/door_runs.png`.
use anyhow::{Context, Result};
use serde_json::Value;
use std::path::{Path, PathBuf};
use wbmpc_core::world::{World, WorldJoints, DOOR_HINGE};
use wbmpc_record::figures::{
    equal_aspect_view, plot_panels, shape_outline, Curve, Field, Outline, Panel,
};
use wbmpc_record::PlotFormat;

/// (a, b) pairs from a JSON list of [a, b] (entries that are not two numbers are skipped).
pub fn pairs(v: &Value) -> Vec<(f64, f64)> {
    v.as_array()
        .map(|a| {
            a.iter()
                .filter_map(|p| Some((p.get(0)?.as_f64()?, p.get(1)?.as_f64()?)))
                .collect()
        })
        .unwrap_or_default()
}

/// All base paths of the manipulability experiment in one figure: one colour per start, WBMPC solid, the
/// IK-WBC baseline dashed; `rows` are the `starts` entries of its metrics.json.
pub fn manipulability_paths(dir: &Path, rows: &[Value]) -> Result<PathBuf> {
    let mut curves = Vec::new();
    let mut markers = vec![("EE target (0, 0)".to_string(), (0.0, 0.0))];
    for (i, r) in rows.iter().enumerate() {
        let start = pairs(&Value::Array(vec![r["start"].clone()]));
        if let Some(s) = start.first() {
            markers.push((format!("start ({}, {})", s.0, s.1), *s));
        }
        for (key, name, dashed) in [("wbmpc", "WBMPC", false), ("ik_wbc", "IK-WBC", true)] {
            curves.push(Curve {
                name: format!("{name} from {}", r["start"]),
                color: i,
                dashed,
                points: pairs(&r[key]["base_path"]),
            });
        }
    }
    let path = dir.join("base_paths.png");
    let panel = Panel {
        title: "base paths: WBMPC (solid) and IK-WBC (dashed), EE target at the origin".into(),
        x_desc: "x (m)".into(),
        y_desc: "y (m)".into(),
        curves,
        markers,
        equal_aspect: true,
        ..Default::default()
    };
    plot_panels(&path, PlotFormat::Png, (1000, 700), &[panel])
        .with_context(|| format!("figure {}", path.display()))?;
    Ok(path)
}

/// One door run for the figure: its label, door angle [(t s, deg)] and base path [(x, y)].
pub struct DoorRun {
    pub label: String,
    pub angle_deg: Vec<(f64, f64)>,
    pub base_path: Vec<(f64, f64)>,
}

/// One solid curve per run, labelled and coloured by run.
fn run_curves(runs: &[DoorRun], points: impl Fn(&DoorRun) -> &Vec<(f64, f64)>) -> Vec<Curve> {
    runs.iter()
        .enumerate()
        .map(|(i, r)| Curve {
            name: r.label.clone(),
            color: i,
            dashed: false,
            points: points(r).clone(),
        })
        .collect()
}

/// The door experiment in one figure: left the door angle of every run over time, right every base path over
/// the collision field of `world` (shaded within 0.5 m of the walls, the door frame and the closed leaf; the
/// closed leaf filled, the leaf's outline also drawn at the angles in `leaf_angles_deg`).
pub fn door_runs(
    dir: &Path,
    world: &World,
    runs: &[DoorRun],
    leaf_angles_deg: &[f64],
) -> Result<PathBuf> {
    let angle = Panel {
        title: "door angle, every run".into(),
        x_desc: "t (s)".into(),
        y_desc: "door angle (deg)".into(),
        curves: run_curves(runs, |r| &r.angle_deg),
        ..Default::default()
    };
    // the view: every path and the door, with a margin
    let mut xs: Vec<f64> = runs
        .iter()
        .flat_map(|r| r.base_path.iter().map(|p| p.0))
        .collect();
    let mut ys: Vec<f64> = runs
        .iter()
        .flat_map(|r| r.base_path.iter().map(|p| p.1))
        .collect();
    if let Some(d) = &world.door {
        let f = d.world_from_frame();
        let w = d.doorway_width_m();
        for (px, py) in [(0.0, 0.0), (w, 0.0)] {
            let p = f * nalgebra::Point3::new(px, py, 0.0);
            xs.push(p.x);
            ys.push(p.y);
        }
    }
    let lim = |v: &[f64]| {
        let lo = v
            .iter()
            .copied()
            .filter(|x| x.is_finite())
            .fold(f64::INFINITY, f64::min);
        let hi = v
            .iter()
            .copied()
            .filter(|x| x.is_finite())
            .fold(f64::NEG_INFINITY, f64::max);
        if lo.is_finite() {
            (lo - 0.6, hi + 0.6)
        } else {
            (-1.0, 1.0)
        }
    };
    const SIZE: (u32, u32) = (1700, 700);
    // the field is sampled over exactly what the panel (the right half) shows
    let (xr, yr) = equal_aspect_view((SIZE.0 / 2, SIZE.1), lim(&xs), lim(&ys));
    let closed = WorldJoints::new();
    let (nx, ny) = (160usize, 160usize);
    let mut values = Vec::with_capacity(nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            let x = xr.0 + (i as f64 + 0.5) * (xr.1 - xr.0) / nx as f64;
            let y = yr.0 + (j as f64 + 0.5) * (yr.1 - yr.0) / ny as f64;
            values.push(world.distance_2d(&nalgebra::Point2::new(x, y), &closed));
        }
    }
    let names = world.shape_names();
    let mut outlines: Vec<Outline> = world
        .shapes_2d(&closed)
        .iter()
        .map(|s| Outline {
            points: shape_outline(s),
            filled: true,
        })
        .collect();
    for a in leaf_angles_deg {
        let mut j = WorldJoints::new();
        j.set(DOOR_HINGE, a.to_radians());
        for (s, n) in world.shapes_2d(&j).iter().zip(&names) {
            if n == "door/leaf" || n == "door/handle" {
                outlines.push(Outline {
                    points: shape_outline(s),
                    filled: false,
                });
            }
        }
    }
    let markers = runs
        .iter()
        .filter_map(|r| r.base_path.first().copied())
        .take(1)
        .map(|p| ("start".to_string(), p))
        .collect();
    let angles: Vec<String> = leaf_angles_deg.iter().map(|a| format!("{a:.0}")).collect();
    let paths = Panel {
        title: format!(
            "base paths; field within 0.5 m of walls, frame, closed leaf; leaf outline at {} deg",
            angles.join(", ")
        ),
        x_desc: "x (m)".into(),
        y_desc: "y (m)".into(),
        curves: run_curves(runs, |r| &r.base_path),
        outlines,
        field: Some(Field {
            x: xr,
            y: yr,
            nx,
            ny,
            values,
            saturate: 0.5,
        }),
        markers,
        equal_aspect: true,
        view: Some((xr, yr)),
    };
    let path = dir.join("door_runs.png");
    plot_panels(&path, PlotFormat::Png, SIZE, &[angle, paths])
        .with_context(|| format!("figure {}", path.display()))?;
    Ok(path)
}
