//! Experiment-level figures: several runs in one figure (the standard per-run figures are in `plot`). A figure
//! is one or more panels side by side; a panel draws curves (a time series or a floor path), optionally over a
//! distance field (shaded where it is near an obstacle) and obstacle outlines, with named markers.
use crate::plot::{draw_legend, e, ensure_font, range, write_png, PlotFormat, FONT, PALETTE};
use crate::RecordError;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use wbmpc_core::world::Shape2;

/// One line: `color` indexes a fixed palette (wrapping), so that the same index means the same run or start
/// across panels.
#[derive(Clone, Debug, Default)]
pub struct Curve {
    pub name: String,
    pub color: usize,
    pub dashed: bool,
    pub points: Vec<(f64, f64)>,
}

/// A closed polygon (world floor plane): `filled` draws it solid grey, otherwise a thin outline.
#[derive(Clone, Debug, Default)]
pub struct Outline {
    pub points: Vec<(f64, f64)>,
    pub filled: bool,
}

/// A scalar field on a regular grid over [x0, x1] x [y0, y1] (`values[j * nx + i]`, cell centres), shaded from
/// dark at 0 (or below) to white at `saturate` and above, in 8 bands: a distance field near its obstacles.
#[derive(Clone, Debug, Default)]
pub struct Field {
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub nx: usize,
    pub ny: usize,
    pub values: Vec<f64>,
    pub saturate: f64,
}

#[derive(Clone, Debug, Default)]
pub struct Panel {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub curves: Vec<Curve>,
    pub outlines: Vec<Outline>,
    pub field: Option<Field>,
    /// labelled points (a start, a target), drawn as small circles
    pub markers: Vec<(String, (f64, f64))>,
    /// one metre is as long on x as on y (floor paths)
    pub equal_aspect: bool,
    /// the view, when the data's own range is not wanted (e.g. to include the obstacles)
    pub view: Option<((f64, f64), (f64, f64))>,
}

/// The outline of a floor footprint as a closed polygon (capsules and circles with 24 points per half turn).
pub fn shape_outline(shape: &Shape2) -> Vec<(f64, f64)> {
    let arc = |c: (f64, f64), r: f64, a0: f64, out: &mut Vec<(f64, f64)>| {
        for k in 0..=24 {
            let a = a0 + std::f64::consts::PI * k as f64 / 24.0;
            out.push((c.0 + r * a.cos(), c.1 + r * a.sin()));
        }
    };
    let mut out = Vec::new();
    match shape {
        Shape2::Circle { center, radius } => {
            arc((center.x, center.y), *radius, 0.0, &mut out);
            arc(
                (center.x, center.y),
                *radius,
                std::f64::consts::PI,
                &mut out,
            );
        }
        Shape2::Box {
            center,
            half_extents,
            yaw,
        } => {
            let (s, c) = yaw.sin_cos();
            for (u, v) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)] {
                let (lx, ly) = (u * half_extents.x, v * half_extents.y);
                out.push((center.x + c * lx - s * ly, center.y + s * lx + c * ly));
            }
        }
        Shape2::Segment { a, b, radius } => {
            let d = b - a;
            let heading = d.y.atan2(d.x);
            let half = std::f64::consts::FRAC_PI_2;
            arc((b.x, b.y), *radius, heading - half, &mut out);
            arc((a.x, a.y), *radius, heading + half, &mut out);
        }
    }
    out
}

/// Draw `panels` side by side into one PNG or SVG file of `size` pixels.
pub fn plot_panels(
    path: &Path,
    format: PlotFormat,
    size: (u32, u32),
    panels: &[Panel],
) -> Result<(), RecordError> {
    let perr = |message: String| RecordError::Plot {
        path: path.to_path_buf(),
        message,
    };
    if panels.is_empty() {
        return Err(perr("no panels to draw".into()));
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|err| perr(err.to_string()))?;
    }
    ensure_font().map_err(perr)?;
    match format {
        PlotFormat::Svg => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            draw_all(&root, panels).map_err(perr)?;
            root.present().map_err(|err| perr(err.to_string()))
        }
        PlotFormat::Png => {
            let mut buf = vec![0u8; (size.0 * size.1 * 3) as usize];
            {
                let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
                draw_all(&root, panels).map_err(perr)?;
                root.present().map_err(|err| perr(err.to_string()))?;
            }
            write_png(path, size, &buf).map_err(perr)
        }
    }
}

fn draw_all<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    panels: &[Panel],
) -> Result<(), String> {
    root.fill(&WHITE).map_err(e)?;
    let areas = root.split_evenly((1, panels.len()));
    for (p, area) in panels.iter().zip(areas.iter()) {
        draw_panel(area, p)?;
    }
    Ok(())
}

const X_LABELS: u32 = 40;
const Y_LABELS: u32 = 60;
const MARGIN: u32 = 12;
const CAPTION: u32 = 30;

/// The view (x range, y range) that shows `xr` x `yr` with one metre as long on x as on y in a panel of
/// `panel_px` pixels (the narrower range is widened about its centre). A figure of `n` panels side by side of
/// `size` pixels has panels of (size.0 / n, size.1).
pub fn equal_aspect_view(
    panel_px: (u32, u32),
    xr: (f64, f64),
    yr: (f64, f64),
) -> ((f64, f64), (f64, f64)) {
    let (w, h) = panel_px;
    let pw = w.saturating_sub(Y_LABELS + 2 * MARGIN).max(1) as f64;
    let ph = h.saturating_sub(X_LABELS + CAPTION + 2 * MARGIN).max(1) as f64;
    let (sx, sy) = ((xr.1 - xr.0) / pw, (yr.1 - yr.0) / ph);
    if sx > sy {
        let c = 0.5 * (yr.0 + yr.1);
        (xr, (c - 0.5 * sx * ph, c + 0.5 * sx * ph))
    } else {
        let c = 0.5 * (xr.0 + xr.1);
        ((c - 0.5 * sy * pw, c + 0.5 * sy * pw), yr)
    }
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> Result<(), String> {
    let (mut xr, mut yr) = p.view.unwrap_or_else(|| {
        let pts = || p.curves.iter().flat_map(|c| c.points.iter());
        let marks = p.markers.iter().map(|m| m.1);
        let mut xr = range(pts().map(|q| q.0).chain(marks.clone().map(|m| m.0)));
        // marker labels are written to the right of their point: room for them at the right edge
        if let Some(right) = p.markers.iter().map(|m| m.1 .0).reduce(f64::max) {
            xr.1 = xr.1.max(right + 0.12 * (xr.1 - xr.0));
        }
        (xr, range(pts().map(|q| q.1).chain(marks.map(|m| m.1))))
    });
    if p.equal_aspect {
        (xr, yr) = equal_aspect_view(area.dim_in_pixel(), xr, yr);
    }
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, (FONT, 18))
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(p.x_desc.as_str())
        .y_desc(p.y_desc.as_str())
        .label_style((FONT, 12))
        .light_line_style(RGBColor(238, 238, 238))
        .draw()
        .map_err(e)?;
    if let Some(f) = &p.field {
        if f.nx > 0 && f.ny > 0 && f.values.len() == f.nx * f.ny && f.saturate > 0.0 {
            let (dx, dy) = ((f.x.1 - f.x.0) / f.nx as f64, (f.y.1 - f.y.0) / f.ny as f64);
            chart
                .draw_series(f.values.iter().enumerate().filter_map(|(k, v)| {
                    let s = (v / f.saturate).clamp(0.0, 1.0);
                    (s < 1.0 && v.is_finite()).then(|| {
                        let (i, j) = ((k % f.nx) as f64, (k / f.nx) as f64);
                        // 8 bands (iso-distance steps of saturate / 8): readable, and a small PNG
                        let shade = (170.0 + 85.0 * (s * 8.0).floor() / 8.0) as u8;
                        let x0 = f.x.0 + i * dx;
                        let y0 = f.y.0 + j * dy;
                        Rectangle::new(
                            [(x0, y0), (x0 + dx, y0 + dy)],
                            RGBColor(255, shade, shade).filled(),
                        )
                    })
                }))
                .map_err(e)?;
        }
    }
    for o in p.outlines.iter().filter(|o| o.points.len() > 2) {
        if o.filled {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    o.points.clone(),
                    RGBColor(120, 120, 120).filled(),
                )))
                .map_err(e)?;
        } else {
            let mut ring = o.points.clone();
            ring.push(o.points[0]);
            chart
                .draw_series(LineSeries::new(
                    ring,
                    RGBColor(110, 110, 110).stroke_width(1),
                ))
                .map_err(e)?;
        }
    }
    for c in p.curves.iter().filter(|c| !c.points.is_empty()) {
        let color = PALETTE[c.color % PALETTE.len()];
        let style = color.stroke_width(2);
        let series = if c.dashed {
            chart.draw_series(DashedLineSeries::new(c.points.iter().copied(), 6, 4, style))
        } else {
            chart.draw_series(LineSeries::new(c.points.iter().copied(), style))
        };
        let dashed = c.dashed;
        series
            .map_err(e)?
            .label(c.name.clone())
            .legend(move |(x, y)| {
                if dashed {
                    PathElement::new(vec![(x, y), (x + 7, y)], color.stroke_width(2))
                } else {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                }
            });
    }
    chart
        .draw_series(p.markers.iter().map(|(name, q)| {
            EmptyElement::at(*q)
                + Circle::new((0, 0), 4, BLACK.filled())
                + Text::new(
                    name.clone(),
                    (6, -16),
                    (FONT, 12).into_font().color(&RGBColor(40, 40, 40)),
                )
        }))
        .map_err(e)?;
    if p.curves.iter().any(|c| !c.name.is_empty()) {
        draw_legend(&mut chart)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point2, Vector2};

    #[test]
    fn outlines_enclose_their_shapes() {
        let shapes = [
            Shape2::Circle {
                center: Point2::new(1.0, 2.0),
                radius: 0.5,
            },
            Shape2::Box {
                center: Point2::new(-1.0, 0.5),
                half_extents: Vector2::new(0.4, 0.1),
                yaw: 0.7,
            },
            Shape2::Segment {
                a: Point2::new(0.0, 0.0),
                b: Point2::new(1.0, 1.0),
                radius: 0.05,
            },
        ];
        for s in &shapes {
            let o = shape_outline(s);
            assert!(o.len() >= 4);
            // every outline point lies on the shape's boundary
            for q in &o {
                let d = s.signed_distance(&Point2::new(q.0, q.1));
                assert!(d.abs() < 1e-9, "{s:?}: {q:?} at {d}");
            }
        }
    }

    #[test]
    fn a_panel_figure_is_written_and_bad_input_is_an_error() {
        let dir = std::env::temp_dir().join(format!("wbmpc-figures-{}", std::process::id()));
        let path = dir.join("paths.png");
        let panel = Panel {
            title: "paths".into(),
            x_desc: "x (m)".into(),
            y_desc: "y (m)".into(),
            curves: vec![Curve {
                name: "run 0".into(),
                points: vec![(0.0, 0.0), (1.0, 0.5), (2.0, f64::NAN)],
                ..Default::default()
            }],
            outlines: vec![Outline {
                points: shape_outline(&Shape2::Circle {
                    center: Point2::new(1.0, 0.0),
                    radius: 0.2,
                }),
                filled: true,
            }],
            field: Some(Field {
                x: (0.0, 2.0),
                y: (-1.0, 1.0),
                nx: 2,
                ny: 2,
                values: vec![0.0, 0.1, 0.5, 1.0],
                saturate: 0.5,
            }),
            markers: vec![("start".into(), (0.0, 0.0))],
            equal_aspect: true,
            view: None,
        };
        let time = Panel {
            equal_aspect: false,
            field: None,
            ..panel.clone()
        };
        plot_panels(&path, PlotFormat::Png, (900, 400), &[time, panel.clone()]).unwrap();
        assert!(std::fs::metadata(&path).unwrap().len() > 1000);
        let svg = dir.join("paths.svg");
        plot_panels(&svg, PlotFormat::Svg, (600, 400), &[panel]).unwrap();
        assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
        assert!(plot_panels(&path, PlotFormat::Png, (600, 400), &[]).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
