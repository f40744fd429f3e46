//! The standard figures of a run, drawn with plotters from `RunData` (in memory after a run, or read back
//! from a recording): EE and base tracking per axis, W over time with stage bands, base speed,
//! manipulability and a solve-time histogram. PNG (encoded with the png crate) or SVG.
use crate::data::{RunData, StageSpan};
use crate::RecordError;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PlotFormat {
    #[default]
    Png,
    Svg,
}

impl PlotFormat {
    pub fn extension(self) -> &'static str {
        match self {
            PlotFormat::Png => "png",
            PlotFormat::Svg => "svg",
        }
    }
}

const SIZE: (u32, u32) = (1000, 720);
const SMALL: (u32, u32) = (1000, 420);
pub(crate) const FONT: &str = "sans-serif";
const FONT_PATHS: [&str; 5] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation/LiberationSans-Regular.ttf",
];

/// Register a TrueType font for the labels once per process: $WBMPC_FONT, else the first of FONT_PATHS.
pub(crate) fn ensure_font() -> Result<(), String> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        let env = std::env::var("WBMPC_FONT").ok();
        let candidates: Vec<String> = env
            .iter()
            .cloned()
            .chain(FONT_PATHS.iter().map(|s| s.to_string()))
            .collect();
        for p in &candidates {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(FONT, FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
        }
        Err(format!(
            "no TrueType font for the figure labels (looked at {}); set WBMPC_FONT=/path/to/font.ttf",
            candidates.join(", ")
        ))
    })
    .clone()
}

/// Render every figure of `data` into `dir` (created if missing); returns the files written.
pub fn plot_run(
    data: &RunData,
    dir: &Path,
    format: PlotFormat,
) -> Result<Vec<PathBuf>, RecordError> {
    let perr = |path: &Path, message: String| RecordError::Plot {
        path: path.to_path_buf(),
        message,
    };
    if data.ticks.is_empty() {
        return Err(perr(dir, "the run has no ticks to plot".into()));
    }
    std::fs::create_dir_all(dir).map_err(|e| perr(dir, e.to_string()))?;
    ensure_font().map_err(|m| perr(dir, m))?;
    let figures: [(&str, (u32, u32), Figure); 7] = [
        ("ee_tracking", SIZE, Figure::EeTracking),
        ("base_tracking", SIZE, Figure::BaseTracking),
        ("paths_xy", SIZE, Figure::PathsXy),
        ("weights", SMALL, Figure::Weights),
        ("base_speed", SMALL, Figure::BaseSpeed),
        ("manipulability", SMALL, Figure::Manipulability),
        ("solve_time_hist", SMALL, Figure::SolveHistogram),
    ];
    let stages = data.stages();
    let mut out = Vec::new();
    for (name, size, fig) in figures {
        let path = dir.join(format!("{name}.{}", format.extension()));
        render(&path, format, size, fig, data, &stages).map_err(|m| perr(&path, m))?;
        out.push(path);
    }
    Ok(out)
}

#[derive(Clone, Copy)]
enum Figure {
    EeTracking,
    BaseTracking,
    /// the EE and base paths seen from above, with their references
    PathsXy,
    Weights,
    BaseSpeed,
    Manipulability,
    SolveHistogram,
}

fn render(
    path: &Path,
    format: PlotFormat,
    size: (u32, u32),
    fig: Figure,
    data: &RunData,
    stages: &[StageSpan],
) -> Result<(), String> {
    match format {
        PlotFormat::Svg => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            fig.draw(&root, data, stages)?;
            root.present().map_err(|e| e.to_string())
        }
        PlotFormat::Png => {
            let mut buf = vec![0u8; (size.0 * size.1 * 3) as usize];
            {
                let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
                fig.draw(&root, data, stages)?;
                root.present().map_err(|e| e.to_string())?;
            }
            write_png(path, size, &buf)
        }
    }
}

pub(crate) fn write_png(path: &Path, (w, h): (u32, u32), rgb: &[u8]) -> Result<(), String> {
    let file = std::fs::File::create(path).map_err(|e| e.to_string())?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    // the default level leaves flat plots ~10x larger than zlib's best (0.85 MB vs 85 kB for door_runs.png)
    enc.set_compression(png::Compression::Best);
    let mut writer = enc.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(rgb).map_err(|e| e.to_string())?;
    writer.finish().map_err(|e| e.to_string())
}

/// A named line of a time plot.
struct Line {
    name: String,
    color: RGBColor,
    dashed: bool,
    points: Vec<(f64, f64)>,
}

pub(crate) const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];
const BANDS: [RGBColor; 4] = [
    RGBColor(235, 242, 250),
    RGBColor(250, 240, 228),
    RGBColor(234, 247, 234),
    RGBColor(245, 235, 247),
];

/// The angle in (-pi, pi].
fn wrap_angle(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    a - tau * ((a + std::f64::consts::PI) / tau).ceil() + tau
}

/// Add to each point the value of `base` at the same time (both sorted by time); points without one
/// are dropped.
fn add_at_same_times(points: &mut Vec<(f64, f64)>, base: &[(f64, f64)]) {
    points.retain_mut(|p| match base.binary_search_by(|b| b.0.total_cmp(&p.0)) {
        Ok(i) => {
            p.1 += base[i].1;
            true
        }
        Err(_) => false,
    });
}

/// Remove the 2 pi jumps of a wrapped angle series.
fn unwrap_angles(points: &mut [(f64, f64)]) {
    let tau = std::f64::consts::TAU;
    let mut offset = 0.0;
    let mut prev: Option<f64> = None;
    for p in points.iter_mut() {
        let raw = p.1;
        if let Some(q) = prev {
            let d = raw - q;
            offset -= tau * (d / tau).round();
        }
        prev = Some(raw);
        p.1 = raw + offset;
    }
}

/// (lo, hi) of the finite values, padded by 5 % (and widened when flat).
pub(crate) fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let scale = hi.abs().max(lo.abs());
    let pad = if hi - lo > 1e-9 * scale.max(1e-12) {
        (hi - lo) * 0.05
    } else {
        // flat: show the value in the middle of a readable range
        (scale * 0.1).max(1e-3)
    };
    (lo - pad, hi + pad)
}

fn time_range(data: &RunData) -> (f64, f64) {
    let t0 = data.ticks.first().map_or(0.0, |t| t.t);
    let t1 = data.ticks.last().map_or(1.0, |t| t.t);
    if t1 > t0 {
        (t0, t1)
    } else {
        (t0, t0 + 1.0)
    }
}

pub(crate) fn e<E: std::fmt::Display>(err: E) -> String {
    err.to_string()
}

/// One time plot with stage bands behind the lines.
fn time_plot<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    y_desc: &str,
    t_range: (f64, f64),
    stages: &[StageSpan],
    lines: &[Line],
    from_zero: bool,
) -> Result<(), String> {
    let (y0, y1) = range(lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)));
    // weights, speeds and manipulability are read against zero
    let y0 = if from_zero && y0 > 0.0 { 0.0 } else { y0 };
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 18))
        .margin(10)
        .x_label_area_size(32)
        .y_label_area_size(64)
        .build_cartesian_2d(t_range.0..t_range.1, y0..y1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(y_desc)
        .label_style((FONT, 12))
        .light_line_style(RGBColor(238, 238, 238))
        .draw()
        .map_err(e)?;
    if stages.len() > 1 || stages.first().is_some_and(|s| !s.name.is_empty()) {
        chart
            .draw_series(stages.iter().enumerate().map(|(i, s)| {
                Rectangle::new(
                    [(s.start_s, y0), (s.end_s.min(t_range.1), y1)],
                    BANDS[i % BANDS.len()].filled(),
                )
            }))
            .map_err(e)?;
        chart
            .draw_series(stages.iter().map(|s| {
                Text::new(
                    s.name.clone(),
                    (s.start_s, y1),
                    (FONT, 12).into_font().color(&RGBColor(90, 90, 90)),
                )
            }))
            .map_err(e)?;
    }
    draw_lines(&mut chart, lines)?;
    draw_legend(&mut chart)
}

/// Each non-empty line of `lines`, solid or dashed, with its legend entry.
fn draw_lines<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    lines: &[Line],
) -> Result<(), String> {
    for l in lines.iter().filter(|l| !l.points.is_empty()) {
        let color = l.color;
        let style = color.stroke_width(2);
        let series = if l.dashed {
            chart.draw_series(DashedLineSeries::new(l.points.iter().copied(), 6, 4, style))
        } else {
            chart.draw_series(LineSeries::new(l.points.iter().copied(), style))
        };
        series
            .map_err(e)?
            .label(l.name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
    }
    Ok(())
}

/// The paths of `lines` in the floor plane (x right, y up, equal scales), one start marker each.
fn xy_plot<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    lines: &[Line],
) -> Result<(), String> {
    let (x0, x1) = range(lines.iter().flat_map(|l| l.points.iter().map(|p| p.0)));
    let (y0, y1) = range(lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)));
    // equal scales: widen the shorter side about its centre to the area's aspect ratio
    let (w, h) = area.dim_in_pixel();
    let aspect = f64::from(w.max(1)) / f64::from(h.max(1));
    let (cx, cy, mut sx, mut sy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1), x1 - x0, y1 - y0);
    if sx < sy * aspect {
        sx = sy * aspect;
    } else {
        sy = sx / aspect;
    }
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 18))
        .margin(10)
        .x_label_area_size(32)
        .y_label_area_size(64)
        .build_cartesian_2d(
            cx - 0.55 * sx..cx + 0.55 * sx,
            cy - 0.55 * sy..cy + 0.55 * sy,
        )
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style((FONT, 12))
        .light_line_style(RGBColor(238, 238, 238))
        .draw()
        .map_err(e)?;
    draw_lines(&mut chart, lines)?;
    for l in lines.iter().filter(|l| !l.points.is_empty()) {
        chart
            .draw_series(std::iter::once(Circle::new(
                l.points[0],
                4,
                l.color.filled(),
            )))
            .map_err(e)?;
    }
    draw_legend(&mut chart)
}

/// The legend of the labelled series, in the upper right corner (every figure's style).
pub(crate) fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .label_font((FONT, 12))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(e)
}

impl Figure {
    fn draw<DB: DrawingBackend>(
        self,
        root: &DrawingArea<DB, Shift>,
        data: &RunData,
        stages: &[StageSpan],
    ) -> Result<(), String> {
        root.fill(&WHITE).map_err(e)?;
        let tr = time_range(data);
        let series = |f: &dyn Fn(&crate::TickRecord) -> Option<f64>| -> Vec<(f64, f64)> {
            data.ticks
                .iter()
                .filter_map(|t| f(t).filter(|v| v.is_finite()).map(|v| (t.t, v)))
                .collect()
        };
        match self {
            Figure::EeTracking => {
                let rows = root.split_evenly((3, 1));
                for (a, area) in rows.iter().enumerate() {
                    let axis = ["x", "y", "z"][a];
                    let lines = vec![
                        Line {
                            name: format!("EE {axis}"),
                            color: PALETTE[0],
                            dashed: false,
                            points: series(&|t| Some(t.ee_position[a])),
                        },
                        Line {
                            name: format!("reference {axis}"),
                            color: PALETTE[1],
                            dashed: true,
                            points: series(&|t| t.ee_reference.map(|r| r[a])),
                        },
                    ];
                    time_plot(
                        area,
                        &format!("end effector {axis} (world)"),
                        &format!("{axis} (m)"),
                        tr,
                        stages,
                        &lines,
                        false,
                    )?;
                }
            }
            Figure::BaseTracking => {
                let rows = root.split_evenly((3, 1));
                let nx = data.info.state_names.len().max(3);
                for (a, area) in rows.iter().enumerate() {
                    let (axis, unit) = [("x", "m"), ("y", "m"), ("theta", "rad")][a];
                    let lines = vec![
                        Line {
                            name: format!("base {axis}"),
                            color: PALETTE[0],
                            dashed: false,
                            points: series(&|t| t.x.get(a).copied()),
                        },
                        Line {
                            name: format!("reference {axis}"),
                            color: PALETTE[1],
                            dashed: true,
                            points: series(&|t| t.base_reference.and_then(|b| b.get(a).copied())),
                        },
                        Line {
                            name: format!("predicted {axis} at the horizon's end"),
                            color: PALETTE[2],
                            dashed: true,
                            points: series(&|t| {
                                let n = t.predicted_x.len() / nx;
                                let end = (n > 0).then(|| t.predicted_x[(n - 1) * nx + a])?;
                                // the predicted heading is continuous but on its own 2 pi branch:
                                // keep it as the offset from the measured heading of its tick
                                Some(if a == 2 {
                                    wrap_angle(end - t.x.get(2)?)
                                } else {
                                    end
                                })
                            }),
                        },
                    ];
                    let mut lines = lines;
                    if a == 2 {
                        // measured headings come wrapped to (-pi, pi]; plot them continuous, and the
                        // prediction on the measured heading's branch
                        unwrap_angles(&mut lines[0].points);
                        unwrap_angles(&mut lines[1].points);
                        let measured = lines[0].points.clone();
                        add_at_same_times(&mut lines[2].points, &measured);
                    }
                    time_plot(
                        area,
                        &format!("base {axis} (world)"),
                        &format!("{axis} ({unit})"),
                        tr,
                        stages,
                        &lines,
                        false,
                    )?;
                }
            }
            Figure::PathsXy => {
                let path =
                    |f: &dyn Fn(&crate::TickRecord) -> Option<(f64, f64)>| -> Vec<(f64, f64)> {
                        data.ticks
                            .iter()
                            .filter_map(f)
                            .filter(|p| p.0.is_finite() && p.1.is_finite())
                            .collect()
                    };
                let lines = vec![
                    Line {
                        name: "EE".into(),
                        color: PALETTE[0],
                        dashed: false,
                        points: path(&|t| Some((t.ee_position[0], t.ee_position[1]))),
                    },
                    Line {
                        name: "EE reference".into(),
                        color: PALETTE[1],
                        dashed: true,
                        points: path(&|t| t.ee_reference.map(|r| (r[0], r[1]))),
                    },
                    Line {
                        name: "base".into(),
                        color: PALETTE[2],
                        dashed: false,
                        points: path(&|t| Some((*t.x.first()?, *t.x.get(1)?))),
                    },
                    Line {
                        name: "base reference".into(),
                        color: PALETTE[3],
                        dashed: true,
                        points: path(&|t| t.base_reference.map(|b| (b[0], b[1]))),
                    },
                ];
                xy_plot(root, "paths from above (world x-y; dots: start)", &lines)?;
            }
            Figure::Weights => {
                let nk = data.info.n_knots;
                let lines: Vec<Line> = data
                    .info
                    .task_names
                    .iter()
                    .enumerate()
                    .map(|(i, name)| Line {
                        name: format!("W[{name}, 0]"),
                        color: PALETTE[i % PALETTE.len()],
                        dashed: false,
                        points: series(&|t| {
                            (nk > 0).then(|| t.weights.get(i * nk)).flatten().copied()
                        }),
                    })
                    .collect();
                time_plot(
                    root,
                    "task weights at knot 0, with stages",
                    "W",
                    tr,
                    stages,
                    &lines,
                    true,
                )?;
            }
            Figure::BaseSpeed => {
                let lines = vec![Line {
                    name: "base speed".into(),
                    color: PALETTE[0],
                    dashed: false,
                    points: series(&|t| Some(t.base_speed_mps)),
                }];
                time_plot(root, "base speed", "speed (m/s)", tr, stages, &lines, true)?;
            }
            Figure::Manipulability => {
                let lines = vec![Line {
                    name: "manipulability".into(),
                    color: PALETTE[4],
                    dashed: false,
                    points: series(&|t| Some(t.manipulability)),
                }];
                time_plot(root, "arm manipulability", "m", tr, stages, &lines, true)?;
            }
            Figure::SolveHistogram => histogram(root, data)?,
        }
        Ok(())
    }
}

fn histogram<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    data: &RunData,
) -> Result<(), String> {
    let ms: Vec<f64> = data
        .ticks
        .iter()
        .map(|t| t.solve_ms)
        .filter(|v| v.is_finite())
        .collect();
    let (lo, hi) = range(ms.iter().copied());
    let lo = lo.max(0.0);
    let bins = 40usize;
    let w = (hi - lo) / bins as f64;
    let mut counts = vec![0usize; bins];
    for v in &ms {
        let b = (((v - lo) / w).floor().max(0.0) as usize).min(bins - 1);
        counts[b] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64 * 1.1;
    let mut sorted = ms.clone();
    sorted.sort_by(f64::total_cmp);
    let pct = |p: f64| {
        sorted
            .get(((sorted.len() as f64 - 1.0) * p).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    let title = format!(
        "solve time per tick: median {:.2} ms, p95 {:.2} ms, max {:.2} ms ({} ticks)",
        pct(0.5),
        pct(0.95),
        sorted.last().copied().unwrap_or(f64::NAN),
        sorted.len()
    );
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FONT, 16))
        .margin(10)
        .x_label_area_size(32)
        .y_label_area_size(64)
        .build_cartesian_2d(lo..hi, 0.0..top)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("solve time (ms)")
        .y_desc("ticks")
        .label_style((FONT, 12))
        .light_line_style(RGBColor(238, 238, 238))
        .draw()
        .map_err(e)?;
    chart
        .draw_series(
            counts
                .iter()
                .enumerate()
                .filter(|(_, c)| **c > 0)
                .map(|(i, c)| {
                    let x0 = lo + i as f64 * w;
                    Rectangle::new([(x0, 0.0), (x0 + w * 0.92, *c as f64)], PALETTE[0].filled())
                }),
        )
        .map_err(e)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn predicted_headings_are_drawn_on_the_measured_branch() {
        let tau = std::f64::consts::TAU;
        // measured heading wrapped around pi; the prediction 0.1 rad ahead but two turns away
        let mut measured: Vec<(f64, f64)> = [3.0, 3.1, -3.1, -3.0]
            .iter()
            .enumerate()
            .map(|(i, v)| (i as f64, *v))
            .collect();
        let mut predicted: Vec<(f64, f64)> = measured
            .iter()
            .map(|&(t, v)| (t, super::wrap_angle(v + 0.1 + 2.0 * tau - v)))
            .collect();
        super::unwrap_angles(&mut measured);
        super::add_at_same_times(&mut predicted, &measured);
        for (p, m) in predicted.iter().zip(&measured) {
            assert!(
                (p.1 - m.1 - 0.1).abs() < 1e-9,
                "{predicted:?} vs {measured:?}"
            );
        }
        for a in [-4.0, -3.2, 0.0, 3.1, 3.2, 10.0] {
            let w = super::wrap_angle(a);
            assert!(
                w > -std::f64::consts::PI && w <= std::f64::consts::PI,
                "{a} -> {w}"
            );
            assert!(((a - w) / tau - ((a - w) / tau).round()).abs() < 1e-12);
        }
    }

    #[test]
    fn unwrapped_headings_are_continuous() {
        let mut p: Vec<(f64, f64)> = [3.0, 3.1, -3.1, -3.0, 3.1, 0.0]
            .iter()
            .enumerate()
            .map(|(i, v)| (i as f64, *v))
            .collect();
        super::unwrap_angles(&mut p);
        let tau = std::f64::consts::TAU;
        let want = [3.0, 3.1, -3.1 + tau, -3.0 + tau, 3.1, 0.0];
        for (got, w) in p.iter().zip(want) {
            assert!((got.1 - w).abs() < 1e-12, "{p:?}");
        }
    }
}
