//! QP dump and replay: an `OcpQp` (with the status and solution a backend gave) as a JSON file, loaded
//! back and re-solved offline with any `QpBackend`. Also a seeded generator of synthetic OCP QPs shaped
//! like the controller's (the QP set for tests and benchmarks when no recorded QPs are at hand).
//!
//! Matrices are stored column-major with their shape; non-finite numbers (infinite bounds, or the NaN
//! of a failed tick) are stored as the strings "inf", "-inf" and "nan", since JSON has no such numbers.
use super::{OcpDims, OcpQp, OcpQpSolution, QpBackend, QpStatus};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Format tag and version written into every dump.
pub const DUMP_FORMAT: &str = "wbmpc-ocp-qp";
pub const DUMP_VERSION: u32 = 1;

/// A number in a dump: finite numbers as JSON numbers, the rest as strings.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(untagged)]
enum JNum {
    Num(f64),
    Str(String),
}

fn to_j(v: &[f64]) -> Vec<JNum> {
    v.iter()
        .map(|&x| {
            if x.is_finite() {
                JNum::Num(x)
            } else if x.is_nan() {
                JNum::Str("nan".into())
            } else if x > 0.0 {
                JNum::Str("inf".into())
            } else {
                JNum::Str("-inf".into())
            }
        })
        .collect()
}

fn from_j(v: &[JNum], what: &str) -> Result<Vec<f64>, QpDumpError> {
    v.iter()
        .map(|j| match j {
            JNum::Num(x) => Ok(*x),
            JNum::Str(s) => match s.as_str() {
                "inf" => Ok(f64::INFINITY),
                "-inf" => Ok(f64::NEG_INFINITY),
                "nan" => Ok(f64::NAN),
                other => Err(QpDumpError::Format(format!(
                    "'{what}': '{other}' is not a number"
                ))),
            },
        })
        .collect()
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct JMat {
    rows: usize,
    cols: usize,
    /// column-major
    data: Vec<JNum>,
}

fn mats_to_j(v: &[DMatrix<f64>]) -> Vec<JMat> {
    v.iter()
        .map(|m| JMat {
            rows: m.nrows(),
            cols: m.ncols(),
            data: to_j(m.as_slice()),
        })
        .collect()
}

fn vecs_to_j(v: &[DVector<f64>]) -> Vec<Vec<JNum>> {
    v.iter().map(|e| to_j(e.as_slice())).collect()
}

fn mats_from_j(v: &[JMat], what: &str) -> Result<Vec<DMatrix<f64>>, QpDumpError> {
    v.iter()
        .enumerate()
        .map(|(k, m)| {
            let data = from_j(&m.data, what)?;
            if data.len() != m.rows * m.cols {
                return Err(QpDumpError::Format(format!(
                    "'{what}' at knot {k}: {} numbers for a {}x{} matrix",
                    data.len(),
                    m.rows,
                    m.cols
                )));
            }
            Ok(DMatrix::from_vec(m.rows, m.cols, data))
        })
        .collect()
}

fn vecs_from_j(v: &[Vec<JNum>], what: &str) -> Result<Vec<DVector<f64>>, QpDumpError> {
    v.iter()
        .map(|e| Ok(DVector::from_vec(from_j(e, what)?)))
        .collect()
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct JDims {
    n: usize,
    nx: usize,
    nu: usize,
    ng: Vec<usize>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct JQp {
    q_mat: Vec<JMat>,
    s_mat: Vec<JMat>,
    r_mat: Vec<JMat>,
    q_vec: Vec<Vec<JNum>>,
    r_vec: Vec<Vec<JNum>>,
    a: Vec<JMat>,
    b: Vec<JMat>,
    c: Vec<Vec<JNum>>,
    x0: Vec<JNum>,
    x_lb: Vec<Vec<JNum>>,
    x_ub: Vec<Vec<JNum>>,
    u_lb: Vec<Vec<JNum>>,
    u_ub: Vec<Vec<JNum>>,
    c_mat: Vec<JMat>,
    d_mat: Vec<JMat>,
    g_lb: Vec<Vec<JNum>>,
    g_ub: Vec<Vec<JNum>>,
    /// absent in dumps written before soft rows: every row hard
    #[serde(default)]
    g_penalty: Option<Vec<Vec<JNum>>>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct JSolution {
    x: Vec<Vec<JNum>>,
    u: Vec<Vec<JNum>>,
    pi: Vec<Vec<JNum>>,
    lam_x: Vec<Vec<JNum>>,
    lam_u: Vec<Vec<JNum>>,
    lam_g: Vec<Vec<JNum>>,
    iterations: usize,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct JDump {
    format: String,
    version: u32,
    /// free text: where the QP came from (scenario, tick)
    #[serde(default)]
    label: String,
    #[serde(default)]
    backend: Option<String>,
    #[serde(default)]
    status: Option<QpStatus>,
    dims: JDims,
    qp: JQp,
    #[serde(default)]
    solution: Option<JSolution>,
}

/// Failure to write or read a dump.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum QpDumpError {
    #[error("cannot access qp dump '{path}': {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("qp dump '{path}' is not valid json: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("qp dump is malformed: {0}")]
    Format(String),
    #[error("qp dump '{path}' is malformed: {what}")]
    FormatAt { path: PathBuf, what: String },
}

/// One QP as dumped: the problem, an optional label, and what a backend said about it.
#[derive(Clone, Debug)]
pub struct QpDump {
    pub label: String,
    pub qp: OcpQp,
    /// name of the backend that produced `status` and `solution`
    pub backend: Option<String>,
    pub status: Option<QpStatus>,
    pub solution: Option<OcpQpSolution>,
}

impl QpDump {
    pub fn new(label: impl Into<String>, qp: OcpQp) -> Self {
        QpDump {
            label: label.into(),
            qp,
            backend: None,
            status: None,
            solution: None,
        }
    }

    /// Attach the outcome of `backend` on this QP.
    pub fn with_result(
        mut self,
        backend: &str,
        status: QpStatus,
        solution: Option<OcpQpSolution>,
    ) -> Self {
        self.backend = Some(backend.to_string());
        self.status = Some(status);
        self.solution = solution;
        self
    }

    pub fn to_json(&self) -> String {
        let q = &self.qp;
        let j = JDump {
            format: DUMP_FORMAT.into(),
            version: DUMP_VERSION,
            label: self.label.clone(),
            backend: self.backend.clone(),
            status: self.status,
            dims: JDims {
                n: q.dims.n,
                nx: q.dims.nx,
                nu: q.dims.nu,
                ng: q.dims.ng.clone(),
            },
            qp: JQp {
                q_mat: mats_to_j(&q.q_mat),
                s_mat: mats_to_j(&q.s_mat),
                r_mat: mats_to_j(&q.r_mat),
                q_vec: vecs_to_j(&q.q_vec),
                r_vec: vecs_to_j(&q.r_vec),
                a: mats_to_j(&q.a),
                b: mats_to_j(&q.b),
                c: vecs_to_j(&q.c),
                x0: to_j(q.x0.as_slice()),
                x_lb: vecs_to_j(&q.x_lb),
                x_ub: vecs_to_j(&q.x_ub),
                u_lb: vecs_to_j(&q.u_lb),
                u_ub: vecs_to_j(&q.u_ub),
                c_mat: mats_to_j(&q.c_mat),
                d_mat: mats_to_j(&q.d_mat),
                g_lb: vecs_to_j(&q.g_lb),
                g_ub: vecs_to_j(&q.g_ub),
                g_penalty: Some(vecs_to_j(&q.g_penalty)),
            },
            solution: self.solution.as_ref().map(|s| JSolution {
                x: vecs_to_j(&s.x),
                u: vecs_to_j(&s.u),
                pi: vecs_to_j(&s.pi),
                lam_x: vecs_to_j(&s.lam_x),
                lam_u: vecs_to_j(&s.lam_u),
                lam_g: vecs_to_j(&s.lam_g),
                iterations: s.iterations,
            }),
        };
        serde_json::to_string(&j).expect("a dump always serialises")
    }

    /// Parse a dump; shapes are checked against the dims (numbers may be anything, NaN included).
    pub fn from_json(text: &str) -> Result<QpDump, QpDumpError> {
        let j: JDump = serde_json::from_str(text)
            .map_err(|e| QpDumpError::Format(format!("invalid json: {e}")))?;
        if j.format != DUMP_FORMAT {
            return Err(QpDumpError::Format(format!(
                "format is '{}', expected '{DUMP_FORMAT}'",
                j.format
            )));
        }
        if j.version != DUMP_VERSION {
            return Err(QpDumpError::Format(format!(
                "version {} is not supported (expected {DUMP_VERSION})",
                j.version
            )));
        }
        let dims = OcpDims {
            n: j.dims.n,
            nx: j.dims.nx,
            nu: j.dims.nu,
            ng: j.dims.ng.clone(),
        };
        let x0 = from_j(&j.qp.x0, "x0")?;
        let qp = OcpQp {
            dims,
            q_mat: mats_from_j(&j.qp.q_mat, "q_mat")?,
            s_mat: mats_from_j(&j.qp.s_mat, "s_mat")?,
            r_mat: mats_from_j(&j.qp.r_mat, "r_mat")?,
            q_vec: vecs_from_j(&j.qp.q_vec, "q_vec")?,
            r_vec: vecs_from_j(&j.qp.r_vec, "r_vec")?,
            a: mats_from_j(&j.qp.a, "a")?,
            b: mats_from_j(&j.qp.b, "b")?,
            c: vecs_from_j(&j.qp.c, "c")?,
            x0: DVector::from_vec(x0),
            x_lb: vecs_from_j(&j.qp.x_lb, "x_lb")?,
            x_ub: vecs_from_j(&j.qp.x_ub, "x_ub")?,
            u_lb: vecs_from_j(&j.qp.u_lb, "u_lb")?,
            u_ub: vecs_from_j(&j.qp.u_ub, "u_ub")?,
            c_mat: mats_from_j(&j.qp.c_mat, "c_mat")?,
            d_mat: mats_from_j(&j.qp.d_mat, "d_mat")?,
            g_lb: vecs_from_j(&j.qp.g_lb, "g_lb")?,
            g_ub: vecs_from_j(&j.qp.g_ub, "g_ub")?,
            g_penalty: match &j.qp.g_penalty {
                Some(p) => vecs_from_j(p, "g_penalty")?,
                None => j.dims.ng.iter().map(|&g| DVector::zeros(g)).collect(),
            },
            sparsity: Default::default(),
        };
        // shapes must match the dims; non-finite numbers are kept (a dump of a NaN tick must load)
        if let Err(e) = qp.validate() {
            if !e.is_non_finite() {
                return Err(QpDumpError::Format(e.to_string()));
            }
        }
        let solution = match j.solution {
            None => None,
            Some(s) => {
                let sol = OcpQpSolution {
                    x: vecs_from_j(&s.x, "solution.x")?,
                    u: vecs_from_j(&s.u, "solution.u")?,
                    pi: vecs_from_j(&s.pi, "solution.pi")?,
                    lam_x: vecs_from_j(&s.lam_x, "solution.lam_x")?,
                    lam_u: vecs_from_j(&s.lam_u, "solution.lam_u")?,
                    lam_g: vecs_from_j(&s.lam_g, "solution.lam_g")?,
                    iterations: s.iterations,
                };
                if !sol.matches(&qp.dims) {
                    return Err(QpDumpError::Format(
                        "solution shapes do not match the dims".into(),
                    ));
                }
                Some(sol)
            }
        };
        Ok(QpDump {
            label: j.label,
            qp,
            backend: j.backend,
            status: j.status,
            solution,
        })
    }

    pub fn save(&self, path: &Path) -> Result<(), QpDumpError> {
        std::fs::write(path, self.to_json()).map_err(|source| QpDumpError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    pub fn load(path: &Path) -> Result<QpDump, QpDumpError> {
        let text = std::fs::read_to_string(path).map_err(|source| QpDumpError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        QpDump::from_json(&text).map_err(|e| match e {
            QpDumpError::Format(what) => QpDumpError::FormatAt {
                path: path.to_path_buf(),
                what,
            },
            other => other,
        })
    }
}

/// The outcome of re-solving a dump.
#[derive(Clone, Debug)]
pub struct Replay {
    pub backend: &'static str,
    pub status: QpStatus,
    pub solution: OcpQpSolution,
    pub solve_time_s: f64,
    /// largest |difference| of x and u against the dumped solution, when the dump has one and both
    /// statuses are usable
    pub max_primal_diff: Option<f64>,
    /// whether the status class equals the dumped one (None if the dump has no status)
    pub same_status_class: Option<bool>,
}

/// Re-solve a dump with `backend` (cold: the solution buffer starts at zero) and compare with what the
/// dump recorded.
pub fn replay(dump: &QpDump, backend: &mut dyn QpBackend) -> Replay {
    let mut sol = OcpQpSolution::zeros(&dump.qp.dims);
    let t0 = std::time::Instant::now();
    let status = backend.solve(&dump.qp, &mut sol);
    let solve_time_s = t0.elapsed().as_secs_f64();
    let max_primal_diff = match (&dump.solution, dump.status) {
        (Some(old), Some(s)) if s.is_usable() && status.is_usable() => {
            Some(max_primal_diff(old, &sol))
        }
        _ => None,
    };
    Replay {
        backend: backend.name(),
        status,
        solution: sol,
        solve_time_s,
        max_primal_diff,
        same_status_class: dump.status.map(|s| s.class() == status.class()),
    }
}

/// Largest absolute difference between the primal trajectories (x and u) of two solutions.
pub fn max_primal_diff(a: &OcpQpSolution, b: &OcpQpSolution) -> f64 {
    let d = |p: &[DVector<f64>], q: &[DVector<f64>]| {
        p.iter()
            .zip(q)
            .map(|(u, v)| (u - v).amax())
            .fold(0.0, f64::max)
    };
    d(&a.x, &b.x).max(d(&a.u, &b.u))
}

/// Shape of a synthetic OCP QP (see `synthetic_qp`).
#[derive(Clone, Debug)]
pub struct SyntheticSpec {
    pub n: usize,
    pub nx: usize,
    pub nu: usize,
    /// state components with box bounds (the others are free)
    pub x_bounded: std::ops::Range<usize>,
    /// general rows per knot for k >= 1 (none at k = 0)
    pub ng: usize,
    /// scale of the cost gradient: larger pushes more bounds active
    pub gradient_scale: f64,
}

impl SyntheticSpec {
    /// The reference problem of the solver issue: N = 20, nx = 10, nu = 9, bounds on every u and on
    /// x[3..10], two general (collision-like) rows per knot k >= 1.
    pub fn reference(n: usize) -> Self {
        SyntheticSpec {
            n,
            nx: 10,
            nu: 9,
            x_bounded: 3..10,
            ng: 2,
            gradient_scale: 3.0,
        }
    }
}

/// splitmix64: the seeded generator of the synthetic QPs. Kept although core depends on rand now: the
/// tests' and benchmarks' QPs are the ones these draws make (a ChaCha8 stream gives other QPs, and two
/// of them hit the Riccati interior point's known reduced-accuracy stop at tol 1e-10).
struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// uniform in [-1, 1)
    fn sym(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
    /// uniform in [lo, hi)
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * 0.5 * (self.sym() + 1.0)
    }
}

/// A seeded, feasible, strictly convex OCP QP shaped like the RTI QP of a mobile manipulator: dynamics
/// near the identity (dt = 0.1), a PSD stage Hessian with a positive definite control block, box
/// bounds around a feasible reference trajectory (so the QP is feasible by construction, with margins
/// between 0.02 and 0.5) and a gradient large enough that a good share of the bounds is active.
pub fn synthetic_qp(spec: &SyntheticSpec, seed: u64) -> OcpQp {
    let (n, nx, nu) = (spec.n, spec.nx, spec.nu);
    let mut rng = Rng(seed ^ 0x5EED_0CB0_0000_0000);
    let mut ng = vec![spec.ng; n + 1];
    ng[0] = 0;
    let dims = OcpDims { n, nx, nu, ng };
    let mut qp = OcpQp::zeros(dims);
    let dt = 0.1;
    let nz = nx + nu;
    for k in 0..=n {
        // stage Hessian G^T G + eps, G of nz rows; terminal block from the x part
        let g = DMatrix::from_fn(nz, nz, |_, _| rng.sym() * 0.7);
        let mut h = g.transpose() * &g;
        for i in 0..nz {
            h[(i, i)] += if i < nx { 1e-3 } else { 1e-2 };
        }
        let w = if k == n { 10.0 } else { 1.0 };
        qp.q_mat[k] = h.view((0, 0), (nx, nx)) * w;
        qp.q_vec[k] = DVector::from_fn(nx, |_, _| rng.sym() * spec.gradient_scale);
        if k < n {
            qp.s_mat[k] = h.view((nx, 0), (nu, nx)).into_owned();
            qp.r_mat[k] = h.view((nx, nx), (nu, nu)).into_owned();
            qp.r_vec[k] = DVector::from_fn(nu, |_, _| rng.sym() * spec.gradient_scale);
            qp.a[k] = DMatrix::from_fn(nx, nx, |i, j| {
                f64::from(u8::from(i == j)) + dt * 0.3 * rng.sym()
            });
            qp.b[k] = DMatrix::from_fn(nx, nu, |_, _| dt * rng.sym());
            qp.c[k] = DVector::from_fn(nx, |_, _| 0.01 * rng.sym());
        }
    }
    // a feasible reference trajectory, and bounds around it
    qp.x0 = DVector::from_fn(nx, |_, _| 0.2 * rng.sym());
    let mut x = qp.x0.clone();
    for k in 0..=n {
        if k >= 1 {
            for i in spec.x_bounded.clone() {
                qp.x_lb[k][i] = x[i] - rng.range(0.02, 0.5);
                qp.x_ub[k][i] = x[i] + rng.range(0.02, 0.5);
            }
        }
        let u = DVector::from_fn(nu, |_, _| 0.3 * rng.sym());
        if k < n {
            for i in 0..nu {
                qp.u_lb[k][i] = u[i] - rng.range(0.05, 0.5);
                qp.u_ub[k][i] = u[i] + rng.range(0.05, 0.5);
            }
        }
        let ngk = qp.dims.ng[k];
        if ngk > 0 {
            // collision-like rows: a unit direction in the base position (x[0], x[1])
            let mut cm = DMatrix::zeros(ngk, nx);
            for r in 0..ngk {
                let th = rng.range(0.0, std::f64::consts::TAU);
                cm[(r, 0)] = th.cos();
                cm[(r, 1.min(nx - 1))] = th.sin();
            }
            let gv = &cm * &x;
            for r in 0..ngk {
                qp.g_ub[k][r] = gv[r] + rng.range(0.02, 0.3);
            }
            qp.c_mat[k] = cm;
        }
        if k < n {
            x = &qp.a[k] * &x + &qp.b[k] * &u + &qp.c[k];
        }
    }
    qp
}

/// The next RTI tick's QP after `qp`: gradients and x0 moved by about `eps` (seeded), as when the
/// linearisation point moves; for warm-start tests and benchmarks.
pub fn synthetic_next_tick(qp: &OcpQp, seed: u64, eps: f64) -> OcpQp {
    let mut q = qp.clone();
    let mut st = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut r = || {
        st ^= st << 13;
        st ^= st >> 7;
        st ^= st << 17;
        (st >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    for v in q.q_vec.iter_mut().chain(q.r_vec.iter_mut()) {
        for x in v.iter_mut() {
            *x += eps * 3.0 * r();
        }
    }
    for x in q.x0.iter_mut() {
        *x += eps * 0.2 * r();
    }
    q
}
