//! A sweep spec (`wbmpc sweep --spec SWEEP.toml`): a grid over robots, worlds and behaviour
//! constants (every combination), and constants sampled per run from its seed. With the command
//! line's `--seeds N` it expands into the list of runs (`Point`s x seeds).
//! ```toml
//! seeds = 20                          # runs per grid point (the command line's --seeds wins)
//! [grid]                              # every combination of these
//! robot = ["panda-diffdrive"]
//! world = ["door", "my_worlds/door_wide.toml"]
//! set.CENTRE_W = [0.01, 0.02, 0.05]   # behaviour constants, as --set NAME=VALUE
//! [sample]                            # per run, uniform in [lo, hi], drawn from the run's seed
//! set.FAR = [0.7, 0.8]
//! ```
use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    pub seeds: Option<u64>,
    #[serde(default)]
    grid: Grid,
    #[serde(default)]
    sample: Sample,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Grid {
    #[serde(default)]
    robot: Vec<String>,
    #[serde(default)]
    world: Vec<String>,
    #[serde(default)]
    set: BTreeMap<String, Vec<toml::Value>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Sample {
    #[serde(default)]
    set: BTreeMap<String, [f64; 2]>,
}

/// One combination of the grid: robot and world (None: the command line's), and constants.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Point {
    pub robot: Option<String>,
    pub world: Option<String>,
    pub set: Vec<(String, String)>,
}

impl SweepSpec {
    pub fn load(path: &Path) -> Result<SweepSpec> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the sweep spec {}", path.display()))?;
        let spec: SweepSpec = toml::from_str(&text).map_err(|e| {
            anyhow::anyhow!("sweep spec {}: {}", path.display(), e.to_string().trim())
        })?;
        for (name, values) in &spec.grid.set {
            crate::commands::run::parse_set(&format!("{name}=0"))
                .map_err(|e| anyhow::anyhow!("sweep spec {}: grid.set: {e}", path.display()))?;
            if values.is_empty() {
                bail!(
                    "sweep spec {}: grid.set.{name} has no values",
                    path.display()
                );
            }
            if let Some(v) = values.iter().find(|v| scalar_text(v).is_none()) {
                bail!(
                    "sweep spec {}: grid.set.{name}: {v} is not a number, bool or string",
                    path.display()
                );
            }
        }
        for (name, [lo, hi]) in &spec.sample.set {
            if spec.grid.set.contains_key(name) {
                bail!(
                    "sweep spec {}: {name} is both in [grid] and in [sample]",
                    path.display()
                );
            }
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                bail!(
                    "sweep spec {}: sample.set.{name} = [{lo}, {hi}] must be finite with lo <= hi",
                    path.display()
                );
            }
        }
        Ok(spec)
    }

    /// Every combination of the grid, in a fixed order (robot, world, then constants by name).
    pub fn points(&self) -> Vec<Point> {
        let mut points = vec![Point::default()];
        let options = |v: &[String]| -> Vec<Option<String>> {
            if v.is_empty() {
                vec![None]
            } else {
                v.iter().cloned().map(Some).collect()
            }
        };
        points = points
            .into_iter()
            .flat_map(|p| {
                options(&self.grid.robot).into_iter().map(move |r| Point {
                    robot: r,
                    ..p.clone()
                })
            })
            .collect();
        points = points
            .into_iter()
            .flat_map(|p| {
                options(&self.grid.world).into_iter().map(move |w| Point {
                    world: w,
                    ..p.clone()
                })
            })
            .collect();
        for (name, values) in &self.grid.set {
            points = points
                .into_iter()
                .flat_map(|p| {
                    values.iter().filter_map(scalar_text).map(move |v| {
                        let mut q = p.clone();
                        q.set.push((name.clone(), v));
                        q
                    })
                })
                .collect();
        }
        points
    }

    /// The sampled constants of the run with `seed` (uniform in their ranges; a ChaCha8 stream of
    /// the seed, kept apart from the world's perturbation stream by a fixed offset).
    pub fn sampled(&self, seed: u64) -> Vec<(String, String)> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_5a3b_1e00_0000);
        self.sample
            .set
            .iter()
            .map(|(name, [lo, hi])| {
                let v = if hi > lo {
                    rng.gen_range(*lo..*hi)
                } else {
                    *lo
                };
                (name.clone(), v.to_string())
            })
            .collect()
    }
}

fn scalar_text(v: &toml::Value) -> Option<String> {
    match v {
        toml::Value::Float(f) => Some(f.to_string()),
        toml::Value::Integer(i) => Some(i.to_string()),
        toml::Value::Boolean(b) => Some(b.to_string()),
        toml::Value::String(s) => Some(s.clone()),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> Result<SweepSpec> {
        let path = std::env::temp_dir().join(format!(
            "wbmpc-spec-{}-{}.toml",
            std::process::id(),
            text.len()
        ));
        std::fs::write(&path, text).unwrap();
        SweepSpec::load(&path)
    }

    #[test]
    fn a_grid_expands_to_every_combination() {
        let s = spec("seeds = 3\n[grid]\nworld = [\"door\", \"empty\"]\nset.A = [1, 2.5]\nset.B = [true]\n[sample]\nset.C = [0.0, 1.0]\n").unwrap();
        let p = s.points();
        assert_eq!(p.len(), 4);
        assert_eq!(p[1].world.as_deref(), Some("door"));
        assert_eq!(
            p[1].set,
            [
                ("A".to_string(), "2.5".to_string()),
                ("B".into(), "true".into())
            ]
        );
        assert_eq!(s.seeds, Some(3));
        let c: f64 = s.sampled(4)[0].1.parse().unwrap();
        assert!((0.0..1.0).contains(&c));
        assert_eq!(s.sampled(4), s.sampled(4));
    }

    #[test]
    fn bad_specs_are_named() {
        let e = spec("[grid]\nset.A = []\n").unwrap_err().to_string();
        assert!(e.contains("grid.set.A has no values"), "{e}");
        let e = spec("[sample]\nset.A = [2.0, 1.0]\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("lo <= hi"), "{e}");
        let e = spec("[grid]\nrobots = [\"x\"]\n").unwrap_err().to_string();
        assert!(e.contains("unknown field"), "{e}");
    }
}
