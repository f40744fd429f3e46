//! A sweep's summary, built from its run folders (so it is the same after a local pool, GNU parallel,
//! a Slurm array or Ray): `summary.csv` (one row a run), `summary.md` (the success rate with its 95 %
//! Wilson interval, every failure's cause, the figures) and the figures: success against each
//! parameter (`success_vs_<parameter>.png`) and the duration histogram (`durations.png`).
use super::pool::{Attempts, ATTEMPTS, METRICS};
use anyhow::{Context, Result};
use serde_json::Value;
use std::collections::BTreeSet;
use std::fmt::Write;
use std::path::{Path, PathBuf};
use wbmpc_record::figures::{plot_panels, Curve, Panel};
use wbmpc_record::PlotFormat;

/// What the summary knows of a run before reading its folder.
#[derive(Clone, Debug)]
pub struct Planned {
    pub id: String,
    pub seed: u64,
    pub robot: String,
    pub world: String,
    /// constants set for it (grid and samples), as given
    pub set: Vec<(String, String)>,
    pub dir: PathBuf,
}

/// One row of summary.csv.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub id: String,
    pub seed: u64,
    pub robot: String,
    pub world: String,
    /// (column, value): `set.NAME` and `perturb.FIELD` (the drawn offset)
    pub parameters: Vec<(String, String)>,
    /// None: the run has no metrics.json (not run yet, or it failed before writing them)
    pub success: Option<bool>,
    pub duration_s: f64,
    pub failed_solves: Option<u64>,
    pub solve_median_ms: f64,
    pub solve_p95_ms: f64,
    pub unintended_contacts: Option<u64>,
    pub min_clearance_m: f64,
    pub end_reason: String,
    /// why it failed, in words (empty for a success)
    pub cause: String,
}

/// The 95 % Wilson score interval of k successes in n runs.
pub fn wilson_95(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n, z) = (k as f64, n as f64, 1.959_963_984_540_054);
    let p = k / n;
    let d = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / d;
    let half = z / d * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// The row of `run` from its folder.
pub fn row_of(run: &Planned) -> Row {
    let metrics: Option<Value> = std::fs::read_to_string(run.dir.join(METRICS))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let attempts: Option<Attempts> = std::fs::read_to_string(run.dir.join(ATTEMPTS))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let mut parameters: Vec<(String, String)> = run
        .set
        .iter()
        .map(|(n, v)| (format!("set.{n}"), v.clone()))
        .collect();
    let num = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    let Some(m) = metrics else {
        let cause = match &attempts {
            Some(a) => format!(
                "no metrics.json after {} attempt(s){}: {}",
                a.attempts,
                if a.timed_out { ", timed out" } else { "" },
                a.error.as_deref().unwrap_or("?")
            ),
            None => "not run".to_string(),
        };
        return Row {
            id: run.id.clone(),
            seed: run.seed,
            robot: run.robot.clone(),
            world: run.world.clone(),
            parameters,
            success: None,
            duration_s: f64::NAN,
            failed_solves: None,
            solve_median_ms: f64::NAN,
            solve_p95_ms: f64::NAN,
            unintended_contacts: None,
            min_clearance_m: f64::NAN,
            end_reason: if attempts.is_some() {
                "error".into()
            } else {
                "not run".into()
            },
            cause,
        };
    };
    if let Some(offsets) = m["perturbation"]["offsets"].as_object() {
        for (field, v) in offsets {
            parameters.push((format!("perturb.{field}"), format!("{}", num(v))));
        }
    }
    let success = m["success"].as_bool().unwrap_or(false);
    let door = &m["door"];
    let timed_out = attempts.as_ref().is_some_and(|a| a.timed_out);
    let end_reason = m["end_reason"].as_str().unwrap_or("?").to_string();
    let mut causes = Vec::new();
    if timed_out {
        causes.push("sweep timeout".to_string());
    }
    if !success {
        causes.push(format!("end: {end_reason}"));
        if door.is_object() {
            for check in [
                "far_side",
                "closed_after",
                "joint_limits_ok",
                "within_time",
                "behaviour_finished",
            ] {
                if door[check].as_bool() == Some(false) {
                    causes.push(format!("door.{check} false"));
                }
            }
            if let Some(c) = door["unintended_contacts"]
                .as_array()
                .filter(|c| !c.is_empty())
            {
                let names: BTreeSet<String> = c
                    .iter()
                    .map(|s| {
                        s.as_object()
                            .map(|o| {
                                o.iter()
                                    .filter(|(k, _)| !k.ends_with("_s"))
                                    .map(|(_, v)| v.as_str().map_or(v.to_string(), String::from))
                                    .collect::<Vec<_>>()
                                    .join("/")
                            })
                            .unwrap_or_default()
                    })
                    .collect();
                causes.push(format!(
                    "{} unintended contact(s): {}",
                    c.len(),
                    names.into_iter().collect::<Vec<_>>().join(", ")
                ));
            }
        }
        let failures = m["solver_failures"].as_u64().unwrap_or(0);
        if failures > 0 {
            causes.push(format!("{failures} failed solves"));
        }
    }
    Row {
        id: run.id.clone(),
        seed: run.seed,
        robot: run.robot.clone(),
        world: run.world.clone(),
        parameters,
        success: Some(success && !timed_out),
        duration_s: num(&m["duration_s"]),
        failed_solves: m["solver_failures"].as_u64(),
        solve_median_ms: num(&m["solve_ms"]["median"]),
        solve_p95_ms: num(&m["solve_ms"]["p95"]),
        unintended_contacts: door["unintended_contacts"]
            .as_array()
            .map(|a| a.len() as u64),
        min_clearance_m: num(&m["collision_clearance_min_m"]),
        end_reason,
        cause: if success && !timed_out {
            String::new()
        } else {
            causes.join("; ")
        },
    }
}

/// The simulated durations of the runs that have one, s.
fn durations(done: &[&Row]) -> Vec<f64> {
    done.iter()
        .map(|r| r.duration_s)
        .filter(|d| d.is_finite())
        .collect()
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn opt<T: ToString>(v: &Option<T>) -> String {
    v.as_ref().map_or(String::new(), T::to_string)
}

fn f(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        String::new()
    }
}

/// Every parameter column of `rows`, in first-seen order.
fn parameter_columns(rows: &[Row]) -> Vec<String> {
    let mut cols: Vec<String> = Vec::new();
    for r in rows {
        for (c, _) in &r.parameters {
            if !cols.contains(c) {
                cols.push(c.clone());
            }
        }
    }
    cols
}

/// summary.csv
pub fn csv(rows: &[Row]) -> String {
    let cols = parameter_columns(rows);
    let mut out = String::from("id,seed,robot,world");
    for c in &cols {
        out.push(',');
        out.push_str(&csv_field(c));
    }
    out.push_str(",success,duration_s,failed_solves,solve_median_ms,solve_p95_ms,unintended_contacts,min_clearance_m,end_reason,cause\n");
    for r in rows {
        let mut line = vec![
            csv_field(&r.id),
            r.seed.to_string(),
            csv_field(&r.robot),
            csv_field(&r.world),
        ];
        for c in &cols {
            let v = r
                .parameters
                .iter()
                .find(|(k, _)| k == c)
                .map_or("", |(_, v)| v);
            line.push(csv_field(v));
        }
        line.extend([
            opt(&r.success),
            f(r.duration_s),
            opt(&r.failed_solves),
            f(r.solve_median_ms),
            f(r.solve_p95_ms),
            opt(&r.unintended_contacts),
            f(r.min_clearance_m),
            csv_field(&r.end_reason),
            csv_field(&r.cause),
        ]);
        out.push_str(&line.join(","));
        out.push('\n');
    }
    out
}

/// Write summary.csv, the figures and summary.md into `dir`; returns the markdown.
pub fn write(dir: &Path, title: &str, rows: &[Row], wall_s: Option<f64>) -> Result<String> {
    std::fs::write(dir.join("summary.csv"), csv(rows))
        .with_context(|| format!("cannot write {}", dir.join("summary.csv").display()))?;
    let done: Vec<&Row> = rows.iter().filter(|r| r.success.is_some()).collect();
    let k = done.iter().filter(|r| r.success == Some(true)).count();
    let n = done.len();
    let (lo, hi) = wilson_95(k, n);
    let mut md = format!("# Sweep: {title}\n\n");
    writeln!(
        md,
        "**{k} of {n} runs succeeded ({:.1} %), 95 % Wilson interval {:.1}-{:.1} %**{}{}.\n",
        100.0 * k as f64 / n.max(1) as f64,
        100.0 * lo,
        100.0 * hi,
        if n < rows.len() {
            format!(
                "; {} of {} runs have no metrics.json",
                rows.len() - n,
                rows.len()
            )
        } else {
            String::new()
        },
        wall_s.map_or(String::new(), |w| format!(
            "; wall time of this invocation {w:.0} s"
        ))
    )?;
    let durations = durations(&done);
    if !durations.is_empty() {
        let s = wbmpc_runtime::metrics::summarize(&durations);
        writeln!(
            md,
            "Duration (simulated) median {:.2} s, min {:.2}, max {:.2}; solve median of the run medians {:.2} ms.\n",
            s.median,
            durations.iter().copied().fold(f64::INFINITY, f64::min),
            s.max,
            wbmpc_runtime::metrics::summarize(
                &done.iter().map(|r| r.solve_median_ms).filter(|v| v.is_finite()).collect::<Vec<_>>()
            )
            .median
        )?;
    }
    let failed: Vec<&Row> = rows.iter().filter(|r| r.success != Some(true)).collect();
    if failed.is_empty() {
        md.push_str("No failures.\n\n");
    } else {
        md.push_str(
            "## Failures\n\n| run | seed | duration [s] | end | cause |\n|---|---|---|---|---|\n",
        );
        for r in &failed {
            writeln!(
                md,
                "| {} | {} | {} | {} | {} |",
                r.id,
                r.seed,
                f(r.duration_s),
                r.end_reason,
                r.cause.replace('|', "/")
            )?;
        }
        md.push('\n');
    }
    md.push_str("## Figures\n\n");
    for p in figures(dir, rows)? {
        let name = p
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("?")
            .to_string();
        writeln!(md, "![{name}]({name})")?;
    }
    md.push_str("\nOne row a run: `summary.csv`; one command a run: `jobs.txt`.\n");
    std::fs::write(dir.join("summary.md"), &md)
        .with_context(|| format!("cannot write {}", dir.join("summary.md").display()))?;
    Ok(md)
}

/// Success (0 / 1, and the rate in 5 bins) against each numeric parameter; the duration histogram.
fn figures(dir: &Path, rows: &[Row]) -> Result<Vec<PathBuf>> {
    let done: Vec<&Row> = rows.iter().filter(|r| r.success.is_some()).collect();
    let mut written = Vec::new();
    if done.is_empty() {
        return Ok(written);
    }
    for col in parameter_columns(rows) {
        let points: Vec<(f64, f64)> = done
            .iter()
            .filter_map(|r| {
                let v = r
                    .parameters
                    .iter()
                    .find(|(k, _)| *k == col)?
                    .1
                    .parse::<f64>()
                    .ok()?;
                Some((v, if r.success == Some(true) { 1.0 } else { 0.0 }))
            })
            .collect();
        if points.len() < 2 {
            continue;
        }
        let (lo, hi) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                (a.min(p.0), b.max(p.0))
            });
        let bins = 5usize;
        let w = ((hi - lo) / bins as f64).max(1e-12);
        let mut rate = Vec::new();
        for b in 0..bins {
            let inside: Vec<f64> = points
                .iter()
                .filter(|p| (((p.0 - lo) / w).floor() as usize).min(bins - 1) == b)
                .map(|p| p.1)
                .collect();
            if !inside.is_empty() {
                rate.push((
                    lo + (b as f64 + 0.5) * w,
                    inside.iter().sum::<f64>() / inside.len() as f64,
                ));
            }
        }
        let panel = Panel {
            title: format!("success against {col} ({} runs)", points.len()),
            x_desc: col.clone(),
            y_desc: "success (1) / failure (0); line: rate in 5 bins".into(),
            curves: vec![Curve {
                name: "success rate".into(),
                color: 0,
                dashed: false,
                points: rate,
            }],
            markers: points.iter().map(|p| (String::new(), *p)).collect(),
            view: Some((
                (lo - 0.05 * (hi - lo + 1e-9), hi + 0.05 * (hi - lo + 1e-9)),
                (-0.1, 1.1),
            )),
            ..Panel::default()
        };
        let safe: String = col
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '_' || c == '.' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        let path = dir.join(format!("success_vs_{safe}.png"));
        plot_panels(&path, PlotFormat::Png, (800, 420), &[panel])?;
        written.push(path);
    }
    let durations = durations(&done);
    if !durations.is_empty() {
        let (lo, hi) = durations
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), d| {
                (a.min(*d), b.max(*d))
            });
        let bins = 20usize;
        let w = ((hi - lo) / bins as f64).max(1e-3);
        let mut counts = vec![0usize; bins];
        for d in &durations {
            counts[(((d - lo) / w).floor() as usize).min(bins - 1)] += 1;
        }
        // the histogram as a step outline
        let mut steps = vec![(lo, 0.0)];
        for (b, c) in counts.iter().enumerate() {
            let x0 = lo + b as f64 * w;
            steps.push((x0, *c as f64));
            steps.push((x0 + w, *c as f64));
        }
        steps.push((lo + bins as f64 * w, 0.0));
        let top = counts.iter().copied().max().unwrap_or(1) as f64;
        let panel = Panel {
            title: format!("run duration ({} runs)", durations.len()),
            x_desc: "duration (simulated s)".into(),
            y_desc: "runs".into(),
            curves: vec![Curve {
                name: "runs per bin".into(),
                color: 0,
                dashed: false,
                points: steps,
            }],
            view: Some((
                (lo - w, lo + (bins as f64 + 1.0) * w),
                (0.0, top * 1.15 + 0.5),
            )),
            ..Panel::default()
        };
        let path = dir.join("durations.png");
        plot_panels(&path, PlotFormat::Png, (800, 420), &[panel])?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_the_formula_at_known_points() {
        // 95 of 100: 0.888-0.978 (the Wilson score interval, z = 1.96)
        let (lo, hi) = wilson_95(95, 100);
        assert!(
            (lo - 0.8883).abs() < 5e-4 && (hi - 0.9785).abs() < 5e-4,
            "{lo} {hi}"
        );
        // 5 of 5 does not claim certainty
        let (lo, hi) = wilson_95(5, 5);
        assert!((lo - 0.5655).abs() < 5e-4 && hi == 1.0, "{lo} {hi}");
        assert_eq!(wilson_95(0, 0), (0.0, 1.0));
    }

    #[test]
    fn csv_quotes_what_needs_it() {
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"x\""), "\"say \"\"x\"\"\"");
        assert_eq!(csv_field("plain"), "plain");
    }
}
