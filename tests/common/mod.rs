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

/// Reads a binary STL back (stl_io merges equal positions into shared
/// vertices) and checks it with the nodes crate's independent mesh validator:
/// closed, 2-manifold, outward, Euler characteristic 2. Returns the triangle
/// count and the bounding box.
pub fn check_watertight_stl(bytes: &[u8]) -> (usize, [f32; 3], [f32; 3]) {
    let stl = stl_io::read_stl(&mut std::io::Cursor::new(bytes)).unwrap();
    let mesh = rilievo::nodes::value::Mesh {
        vertices: stl.vertices.iter().map(|v| v.0).collect(),
        triangles: stl
            .faces
            .iter()
            .map(|f| f.vertices.map(|i| i as u32))
            .collect(),
    };
    let r = rilievo::nodes::mesh::validate(&mesh).unwrap_or_else(|e| panic!("STL: {e}"));
    (r.triangles, r.min, r.max)
}
