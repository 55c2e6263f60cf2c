//! Shared test support: small test-only node kinds for engine properties,
//! and helpers to run the CLI in a temporary folder.
#![allow(dead_code, missing_docs, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

use rilievo::graph::{Graph, NodeInstance, Registry};
use rilievo::nodes::value::Stat;
use rilievo::nodes::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec, PortType,
    Value,
};

/// `t_sum`: out = bias + a + b + c (unconnected inputs count 0).
pub struct TestSum;
const SUM_IN: &[PortSpec] = &[
    PortSpec::optional("a", PortType::Scalar, "first addend"),
    PortSpec::optional("b", PortType::Scalar, "second addend"),
    PortSpec::optional("c", PortType::Scalar, "third addend"),
];
const OUT: &[PortSpec] = &[PortSpec::new("out", PortType::Scalar, "the result")];
const SUM_PARAMS: &[ParamSpec] = &[ParamSpec {
    name: "bias",
    kind: ParamKind::Float {
        default: 0.0,
        min: -1e12,
        max: 1e12,
        unit: "",
    },
    doc: "added to the sum",
}];
impl Node for TestSum {
    fn kind(&self) -> &'static str {
        "t_sum"
    }
    fn label(&self) -> &'static str {
        "Test sum"
    }
    fn category(&self) -> &'static str {
        "Test"
    }
    fn doc(&self) -> &'static str {
        "test node"
    }
    fn inputs(&self) -> &'static [PortSpec] {
        SUM_IN
    }
    fn outputs(&self) -> &'static [PortSpec] {
        OUT
    }
    fn params(&self) -> &'static [ParamSpec] {
        SUM_PARAMS
    }
    fn eval(&self, i: &Inputs<'_>, p: &Params<'_>, _: &EvalCtx<'_>) -> Result<Outputs, NodeError> {
        let mut v = p.float("bias")?;
        for port in ["a", "b", "c"] {
            v += i.scalar_opt(port)?.copied().unwrap_or(0.0);
        }
        Ok(Outputs::new(vec![Value::Scalar(v)]))
    }
}

/// `t_fail`: passes `a` through, or fails when `fail` is set.
pub struct TestFail;
const FAIL_IN: &[PortSpec] = &[PortSpec::optional("a", PortType::Scalar, "input")];
const FAIL_PARAMS: &[ParamSpec] = &[ParamSpec {
    name: "fail",
    kind: ParamKind::Bool { default: false },
    doc: "fail on purpose",
}];
impl Node for TestFail {
    fn kind(&self) -> &'static str {
        "t_fail"
    }
    fn label(&self) -> &'static str {
        "Test fail"
    }
    fn category(&self) -> &'static str {
        "Test"
    }
    fn doc(&self) -> &'static str {
        "test node"
    }
    fn inputs(&self) -> &'static [PortSpec] {
        FAIL_IN
    }
    fn outputs(&self) -> &'static [PortSpec] {
        OUT
    }
    fn params(&self) -> &'static [ParamSpec] {
        FAIL_PARAMS
    }
    fn eval(&self, i: &Inputs<'_>, p: &Params<'_>, _: &EvalCtx<'_>) -> Result<Outputs, NodeError> {
        if p.bool("fail")? {
            return Err(NodeError::Invalid("failing on purpose".into()));
        }
        Ok(Outputs::new(vec![Value::Scalar(
            i.scalar_opt("a")?.copied().unwrap_or(1.0),
        )]))
    }
}

/// Steps completed by `t_slow` nodes whose `count` parameter is set (tests
/// run in parallel, so only one test may set it).
pub static SLOW_STEPS: AtomicUsize = AtomicUsize::new(0);

/// `t_slow`: `steps` steps of 2 ms, reporting progress after each.
pub struct TestSlow;
const SLOW_PARAMS: &[ParamSpec] = &[
    ParamSpec {
        name: "steps",
        kind: ParamKind::Int {
            default: 10,
            min: 1,
            max: 10_000,
            unit: "",
        },
        doc: "how many steps",
    },
    ParamSpec {
        name: "count",
        kind: ParamKind::Bool { default: false },
        doc: "count steps in SLOW_STEPS",
    },
];
impl Node for TestSlow {
    fn kind(&self) -> &'static str {
        "t_slow"
    }
    fn label(&self) -> &'static str {
        "Test slow"
    }
    fn category(&self) -> &'static str {
        "Test"
    }
    fn doc(&self) -> &'static str {
        "test node"
    }
    fn inputs(&self) -> &'static [PortSpec] {
        FAIL_IN
    }
    fn outputs(&self) -> &'static [PortSpec] {
        OUT
    }
    fn params(&self) -> &'static [ParamSpec] {
        SLOW_PARAMS
    }
    fn eval(
        &self,
        i: &Inputs<'_>,
        p: &Params<'_>,
        ctx: &EvalCtx<'_>,
    ) -> Result<Outputs, NodeError> {
        let n = p.int("steps")?;
        let count = p.bool("count")?;
        for k in 0..n {
            ctx.progress(k as f32 / n as f32)?;
            std::thread::sleep(std::time::Duration::from_millis(2));
            if count {
                SLOW_STEPS.fetch_add(1, Ordering::SeqCst);
            }
        }
        Ok(Outputs::new(vec![Value::Scalar(
            i.scalar_opt("a")?.copied().unwrap_or(0.0) + n as f64,
        )])
        .with_stat("steps", Stat::Int(n)))
    }
}

/// The standard registry plus the test kinds.
pub fn test_registry() -> Registry {
    Registry::with(&[&TestSum, &TestFail, &TestSlow])
}

/// An empty graph using the test registry.
pub fn test_graph() -> Graph {
    Graph {
        registry: test_registry(),
        ..Graph::default()
    }
}

/// Adds node `id` of `kind` with params.
pub fn add(g: &mut Graph, id: &str, kind: &str) {
    g.add_node(id, NodeInstance::new(kind));
}

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Runs the `rilievo` binary with `args` in `dir`.
pub fn rilievo(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rilievo"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the rilievo binary runs")
}

/// Stdout and stderr as text.
pub fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// All files under `dir` (recursively), sorted.
pub fn files_in(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(files_in(&p));
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// Checks a binary STL is a closed, consistently oriented 2-manifold with
/// positive volume (each directed edge once, its reverse once), returning
/// (triangles, bounding box min, max).
pub fn check_watertight_stl(bytes: &[u8]) -> (usize, [f32; 3], [f32; 3]) {
    use std::collections::HashMap;
    let mesh = stl_io::read_stl(&mut std::io::Cursor::new(bytes)).unwrap();
    let mut edges: HashMap<(usize, usize), u32> = HashMap::new();
    let mut volume = 0f64;
    for f in &mesh.faces {
        let v = f.vertices;
        assert!(
            v[0] != v[1] && v[1] != v[2] && v[0] != v[2],
            "degenerate face"
        );
        for k in 0..3 {
            *edges.entry((v[k], v[(k + 1) % 3])).or_default() += 1;
        }
        let p = v.map(|i| {
            let q = mesh.vertices[i];
            [q[0] as f64, q[1] as f64, q[2] as f64]
        });
        volume += (p[0][0] * (p[1][1] * p[2][2] - p[1][2] * p[2][1])
            - p[0][1] * (p[1][0] * p[2][2] - p[1][2] * p[2][0])
            + p[0][2] * (p[1][0] * p[2][1] - p[1][1] * p[2][0]))
            / 6.0;
    }
    for (&(a, b), &n) in &edges {
        assert_eq!(n, 1, "edge {a}->{b} is used {n} times");
        assert_eq!(
            edges.get(&(b, a)),
            Some(&1),
            "edge {a}->{b} has no opposite twin"
        );
    }
    let e = edges.len() / 2;
    assert_eq!(
        mesh.vertices.len() as i64 - e as i64 + mesh.faces.len() as i64,
        2,
        "Euler characteristic of a sphere"
    );
    assert!(volume > 0.0, "normals point inwards");
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for v in &mesh.vertices {
        for k in 0..3 {
            lo[k] = lo[k].min(v[k]);
            hi[k] = hi[k].max(v[k]);
        }
    }
    (mesh.faces.len(), lo, hi)
}
