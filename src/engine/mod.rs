//! The evaluator (SPEC §3): content-keyed caching, parallel independent
//! branches, events, cancellation, and failures that block only their
//! descendants.
//!
//! An evaluation has two phases. First, in topological order, every needed
//! node gets its [`CacheKey`] from its kind, version, resolved parameters,
//! its inputs' keys, the settings and (for source nodes) the hashes of the
//! files it reads. Then the nodes run on the rayon pool as soon as their
//! inputs are done: a cached key is a pointer copy, a missing one is
//! computed and stored. The CLI and the editor use the same engine.

pub mod cache;
pub mod key;

use std::collections::{BTreeMap, HashMap};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant, SystemTime};

use rilievo_nodes::value::Stats;
use rilievo_nodes::{
    CancelToken, EvalCtx, Inputs, Limits, Node, NodeError, ParamKind, ParamValue, Params, Role,
    SourceFile, Value,
};

use crate::graph::{Graph, GraphError, PortRef, topo_order};
use cache::{Cache, CacheStats, CachedOutputs};
pub use key::{CacheKey, Settings};
use key::{InputKey, node_key, param_hash};

/// Something that happened during an evaluation, for progress bars and badges.
#[derive(Clone, Debug)]
pub enum Event {
    /// A node started computing.
    Started {
        /// Node id.
        node: String,
    },
    /// A long node reported progress in [0, 1].
    Progress {
        /// Node id.
        node: String,
        /// Fraction done.
        fraction: f32,
    },
    /// A node finished.
    Finished {
        /// Node id.
        node: String,
        /// Time spent (near zero for a cache hit).
        duration: Duration,
        /// Whether the outputs came from the cache.
        cache_hit: bool,
    },
    /// A node failed, was blocked by a failed input, or was cancelled.
    Failed {
        /// Node id.
        node: String,
        /// What went wrong.
        error: String,
    },
}

/// How a node fared in one evaluation.
#[derive(Clone, Debug, PartialEq)]
pub enum Status {
    /// Computed now.
    Computed,
    /// Taken from the cache.
    Cached,
    /// Its evaluation failed.
    Failed(NodeError),
    /// Not run because an input failed (the id of the failed ancestor's direct input node).
    Blocked(String),
    /// Not run, or stopped, because the evaluation was cancelled.
    Cancelled,
}

/// One node's part of an [`Evaluation`].
#[derive(Clone, Debug)]
pub struct NodeReport {
    /// The node kind.
    pub kind: String,
    /// What happened.
    pub status: Status,
    /// Time spent in this evaluation.
    pub duration: Duration,
    /// Why it recomputed (only for `Computed`).
    pub reason: Option<String>,
    /// The node's statistics (also for cache hits).
    pub stats: Stats,
    /// Its content key, when it could be computed.
    pub key: Option<CacheKey>,
}

/// A node failure with the node it happened in.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("node `{node}` ({kind}): {error}")]
pub struct EvalError {
    /// Node id.
    pub node: String,
    /// Node kind.
    pub kind: String,
    /// The error.
    pub error: NodeError,
}

/// The result of [`Engine::evaluate`].
pub struct Evaluation {
    /// Every needed node, by id.
    pub nodes: BTreeMap<String, NodeReport>,
    outputs: HashMap<String, Arc<CachedOutputs>>,
    order: Vec<String>,
    /// Wall time of the whole evaluation.
    pub total: Duration,
}

impl Evaluation {
    /// The value on output port `port`, if its node succeeded.
    pub fn value(&self, graph: &Graph, port: &PortRef) -> Option<&Value> {
        let def = graph.def(&port.node)?;
        let i = def.outputs().iter().position(|p| p.name == port.port)?;
        self.outputs.get(&port.node)?.values.get(i)
    }

    /// True when every needed node succeeded.
    pub fn ok(&self) -> bool {
        self.nodes
            .values()
            .all(|r| matches!(r.status, Status::Computed | Status::Cached))
    }

    /// Node failures, in evaluation order (blocked and cancelled nodes excluded).
    pub fn errors(&self) -> Vec<EvalError> {
        self.order
            .iter()
            .filter_map(|id| {
                let r = &self.nodes[id];
                match &r.status {
                    Status::Failed(e) => Some(EvalError {
                        node: id.clone(),
                        kind: r.kind.clone(),
                        error: e.clone(),
                    }),
                    _ => None,
                }
            })
            .collect()
    }

    /// True when any node was cancelled.
    pub fn cancelled(&self) -> bool {
        self.nodes.values().any(|r| r.status == Status::Cancelled)
    }

    /// Node ids in evaluation order.
    pub fn order(&self) -> &[String] {
        &self.order
    }

    /// The ids of nodes computed (not cached) in this evaluation, sorted.
    pub fn computed(&self) -> Vec<&str> {
        self.nodes
            .iter()
            .filter(|(_, r)| r.status == Status::Computed)
            .map(|(id, _)| id.as_str())
            .collect()
    }
}

/// What to evaluate.
pub struct Request<'a> {
    /// The (validated) graph.
    pub graph: &'a Graph,
    /// Ports wanted; their ancestors are evaluated. Empty: every graph output.
    pub targets: Vec<PortRef>,
    /// Preview scale in (0, 1].
    pub scale: f64,
    /// Graph input name → file, overriding the graph's defaults.
    pub bindings: BTreeMap<String, PathBuf>,
    /// Cancels the evaluation when triggered.
    pub cancel: CancelToken,
    /// Receives events (from any thread).
    pub events: Option<&'a (dyn Fn(&Event) + Sync)>,
}

impl<'a> Request<'a> {
    /// Every output of `graph` at full scale, without events.
    pub fn new(graph: &'a Graph) -> Self {
        Self {
            graph,
            targets: Vec::new(),
            scale: 1.0,
            bindings: BTreeMap::new(),
            cancel: CancelToken::new(),
            events: None,
        }
    }
}

/// Engine configuration.
#[derive(Clone, Copy, Debug)]
pub struct EngineConfig {
    /// Cache budget in bytes.
    pub cache_budget: usize,
    /// Decoder limits.
    pub limits: Limits,
}

impl Default for EngineConfig {
    fn default() -> Self {
        Self {
            cache_budget: default_cache_budget(),
            limits: Limits::default(),
        }
    }
}

/// A quarter of physical memory (1 GiB when it cannot be read).
pub fn default_cache_budget() -> usize {
    let total = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|m| {
            m.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<usize>().ok())
        })
        .map_or(4 << 30, |kb| kb * 1024);
    total / 4
}

/// What the engine remembers of a node id's last evaluation, to explain the next.
#[derive(Clone)]
struct Record {
    key: CacheKey,
    params: Vec<(&'static str, [u8; 32])>,
    inputs: Vec<(&'static str, InputKey)>,
    files: Vec<(String, [u8; 32])>,
    settings: Settings,
}

#[derive(Clone)]
struct FileStamp {
    len: u64,
    modified: Option<SystemTime>,
    hash: [u8; 32],
}

/// The evaluator with its cache.
pub struct Engine {
    config: EngineConfig,
    cache: Mutex<Cache>,
    history: Mutex<HashMap<String, Record>>,
    files: Mutex<HashMap<PathBuf, FileStamp>>,
}

/// A needed node, prepared for running.
struct Prepared<'g> {
    id: &'g str,
    def: &'static dyn Node,
    params: Vec<ParamValue>,
    /// For each input port: (index of upstream in `prepared`, output index).
    upstream: Vec<Option<(usize, usize)>>,
    /// Path parameter name → resolved file path.
    paths: Vec<(&'static str, PathBuf)>,
    key: Result<CacheKey, NodeError>,
    record: Option<Record>,
    dependents: Vec<usize>,
    pending: AtomicUsize,
}

enum Outcome {
    Done(Arc<CachedOutputs>, Status, Duration),
    Failed(Status, Duration),
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A panic while holding the lock leaves consistent data here (every
    // critical section is a single map operation), so poisoning is ignored.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Engine {
    /// An engine with an empty cache.
    pub fn new(config: EngineConfig) -> Self {
        Self {
            cache: Mutex::new(Cache::new(config.cache_budget)),
            config,
            history: Mutex::new(HashMap::new()),
            files: Mutex::new(HashMap::new()),
        }
    }

    /// The cache's memory use.
    pub fn cache_stats(&self) -> CacheStats {
        lock(&self.cache).stats()
    }

    /// Empties the cache (entries in use survive).
    pub fn purge_cache(&self) {
        lock(&self.cache).purge();
    }

    /// Hash of a file's bytes, re-read only when its size or mtime changed.
    fn file_hash(&self, path: &PathBuf) -> Result<[u8; 32], NodeError> {
        let meta = std::fs::metadata(path).map_err(|e| file_error(path, &e))?;
        let (len, modified) = (meta.len(), meta.modified().ok());
        if let Some(s) = lock(&self.files).get(path)
            && s.len == len
            && s.modified == modified
            && modified.is_some()
        {
            return Ok(s.hash);
        }
        let bytes = std::fs::read(path).map_err(|e| file_error(path, &e))?;
        let hash = *blake3::hash(&bytes).as_bytes();
        lock(&self.files).insert(
            path.clone(),
            FileStamp {
                len,
                modified,
                hash,
            },
        );
        Ok(hash)
    }

    /// Evaluates `req.targets` (or every output) of `req.graph`.
    pub fn evaluate(&self, req: &Request<'_>) -> Result<Evaluation, GraphError> {
        let start = Instant::now();
        let graph = req.graph;
        if !(req.scale > 0.0 && req.scale <= 1.0) {
            return Err(GraphError::new(
                None,
                format!("the preview scale must be in (0, 1], got {}", req.scale),
            ));
        }
        let targets: Vec<PortRef> = if req.targets.is_empty() {
            graph.outputs.values().cloned().collect()
        } else {
            req.targets.clone()
        };
        for t in &targets {
            graph.port_type(&t.node, &t.port, false)?;
        }
        let order = topo_order(graph)?;
        // Needed nodes: ancestors of the targets.
        let mut needed: HashMap<&str, bool> = HashMap::new();
        let mut stack: Vec<&str> = targets.iter().map(|t| t.node.as_str()).collect();
        while let Some(n) = stack.pop() {
            if needed.insert(n, true).is_none() {
                for l in graph.links.iter().filter(|l| l.to.node == n) {
                    stack.push(&l.from.node);
                }
            }
        }
        let order: Vec<&str> = order
            .iter()
            .map(String::as_str)
            .filter(|n| needed.contains_key(n))
            .collect();
        let position: HashMap<&str, usize> =
            order.iter().enumerate().map(|(i, n)| (*n, i)).collect();
        let settings = Settings {
            scale: req.scale,
            limits: self.config.limits,
            point_frame: graph.point_frame,
        };

        // Phase 1: keys, in topological order.
        let mut prepared: Vec<Prepared<'_>> = Vec::with_capacity(order.len());
        for &id in &order {
            let inst = &graph.nodes[id];
            let def = graph
                .def(id)
                .ok_or_else(|| GraphError::new(Some(id), crate::graph::unknown_kind(&inst.kind)))?;
            let params: Vec<ParamValue> = def
                .params()
                .iter()
                .map(|p| {
                    inst.params
                        .get(p.name)
                        .cloned()
                        .unwrap_or_else(|| p.kind.default_value())
                })
                .collect();
            let upstream: Vec<Option<(usize, usize)>> = def
                .inputs()
                .iter()
                .map(|p| {
                    let to = PortRef {
                        node: id.to_string(),
                        port: p.name.to_string(),
                    };
                    graph.link_into(&to).and_then(|l| {
                        let up = position.get(l.from.node.as_str())?;
                        let out = graph
                            .def(&l.from.node)?
                            .outputs()
                            .iter()
                            .position(|o| o.name == l.from.port)?;
                        Some((*up, out))
                    })
                })
                .collect();
            let mut paths = Vec::new();
            let mut key_error = None;
            for (spec, value) in def.params().iter().zip(&params) {
                if let (ParamKind::Path, ParamValue::Text(t)) = (&spec.kind, value) {
                    if t.is_empty() && def.role() != Role::Source {
                        continue;
                    }
                    match graph.resolve_path(t, &req.bindings) {
                        Ok(p) => paths.push((spec.name, p)),
                        Err(m) => {
                            key_error.get_or_insert(NodeError::Param {
                                param: spec.name.to_string(),
                                message: m,
                            });
                        }
                    }
                }
            }
            let mut file_hashes: Vec<(&str, [u8; 32])> = Vec::new();
            for (name, path) in &paths {
                match self.file_hash(path) {
                    Ok(h) => file_hashes.push((name, h)),
                    Err(e) => {
                        key_error.get_or_insert(e);
                    }
                }
            }
            let input_keys: Vec<InputKey> = upstream
                .iter()
                .map(|u| {
                    u.and_then(|(i, out)| prepared[i].key.as_ref().ok().map(|k| (*k, out as u32)))
                })
                .collect();
            let upstream_failed = upstream
                .iter()
                .any(|u| u.is_some_and(|(i, _)| prepared[i].key.is_err()));
            let key = match key_error {
                Some(e) => Err(e),
                None if upstream_failed => Err(NodeError::Invalid("an input has no key".into())),
                None => Ok(node_key(def, &params, &input_keys, &file_hashes, &settings)),
            };
            let record = key.as_ref().ok().map(|k| Record {
                key: *k,
                params: def
                    .params()
                    .iter()
                    .zip(&params)
                    .map(|(s, v)| (s.name, param_hash(v)))
                    .collect(),
                inputs: def
                    .inputs()
                    .iter()
                    .map(|p| p.name)
                    .zip(input_keys)
                    .collect(),
                files: file_hashes
                    .iter()
                    .map(|(n, h)| (n.to_string(), *h))
                    .collect(),
                settings,
            });
            let pending = upstream
                .iter()
                .flatten()
                .map(|(i, _)| *i)
                .collect::<std::collections::BTreeSet<_>>();
            let me = prepared.len();
            for &u in &pending {
                prepared[u].dependents.push(me);
            }
            prepared.push(Prepared {
                id,
                def,
                params,
                upstream,
                paths,
                key,
                record,
                dependents: Vec::new(),
                pending: AtomicUsize::new(pending.len()),
            });
        }

        // Phase 2: run, each node as soon as its inputs are done.
        let results: Vec<OnceLock<Outcome>> =
            (0..prepared.len()).map(|_| OnceLock::new()).collect();
        // The nodes without inputs to wait for are chosen before any of them
        // runs: a node that becomes ready while this loop is still going
        // (its inputs cache hits that finished in microseconds) would
        // otherwise be spawned a second time here, and its two runs would
        // count down its dependents twice, starting them before their other
        // inputs were done (seen as `Cancelled`).
        let ready: Vec<usize> = prepared
            .iter()
            .enumerate()
            .filter(|(_, p)| p.pending.load(Ordering::Acquire) == 0)
            .map(|(i, _)| i)
            .collect();
        rayon::scope(|s| {
            for i in ready {
                let (prepared, results) = (&prepared, &results);
                s.spawn(move |s| self.run_node(i, prepared, results, req, s));
            }
        });

        let mut nodes = BTreeMap::new();
        let mut outputs = HashMap::new();
        let mut hist = lock(&self.history);
        for (p, r) in prepared.iter().zip(results) {
            let outcome = r
                .into_inner()
                .unwrap_or(Outcome::Failed(Status::Cancelled, Duration::ZERO));
            let (status, duration, stats) = match outcome {
                Outcome::Done(out, status, d) => {
                    let stats = out.stats.clone();
                    outputs.insert(p.id.to_string(), out);
                    (status, d, stats)
                }
                Outcome::Failed(status, d) => (status, d, Stats::new()),
            };
            let reason =
                (status == Status::Computed).then(|| explain(hist.get(p.id), p.record.as_ref()));
            if let Some(rec) = &p.record
                && matches!(status, Status::Computed | Status::Cached)
            {
                hist.insert(p.id.to_string(), rec.clone());
            }
            nodes.insert(
                p.id.to_string(),
                NodeReport {
                    kind: p.def.kind().to_string(),
                    status,
                    duration,
                    reason,
                    stats,
                    key: p.key.as_ref().ok().copied(),
                },
            );
        }
        drop(hist);
        Ok(Evaluation {
            nodes,
            outputs,
            order: order.iter().map(|s| s.to_string()).collect(),
            total: start.elapsed(),
        })
    }

    fn run_node<'s>(
        &'s self,
        i: usize,
        prepared: &'s [Prepared<'_>],
        results: &'s [OnceLock<Outcome>],
        req: &'s Request<'_>,
        scope: &rayon::Scope<'s>,
    ) {
        let outcome = self.process(i, prepared, results, req);
        let _ = results[i].set(outcome);
        for &d in &prepared[i].dependents {
            if prepared[d].pending.fetch_sub(1, Ordering::AcqRel) == 1 {
                scope.spawn(move |s| self.run_node(d, prepared, results, req, s));
            }
        }
    }

    fn emit(&self, req: &Request<'_>, e: Event) {
        if let Some(f) = req.events {
            f(&e);
        }
    }

    fn process(
        &self,
        i: usize,
        prepared: &[Prepared<'_>],
        results: &[OnceLock<Outcome>],
        req: &Request<'_>,
    ) -> Outcome {
        let p = &prepared[i];
        let start = Instant::now();
        let fail = |status: Status| {
            let msg = match &status {
                Status::Failed(e) => e.to_string(),
                Status::Blocked(by) => format!("blocked: input node `{by}` failed"),
                _ => "cancelled".to_string(),
            };
            self.emit(
                req,
                Event::Failed {
                    node: p.id.to_string(),
                    error: msg,
                },
            );
            Outcome::Failed(status, start.elapsed())
        };
        // Inputs.
        let mut inputs: Vec<Option<Value>> = Vec::with_capacity(p.upstream.len());
        for u in &p.upstream {
            match u {
                None => inputs.push(None),
                Some((up, out)) => match results[*up].get() {
                    Some(Outcome::Done(o, _, _)) => inputs.push(o.values.get(*out).cloned()),
                    Some(Outcome::Failed(Status::Cancelled, _)) | None => {
                        return fail(Status::Cancelled);
                    }
                    Some(Outcome::Failed(_, _)) => {
                        return fail(Status::Blocked(prepared[*up].id.to_string()));
                    }
                },
            }
        }
        let key = match &p.key {
            Ok(k) => *k,
            Err(e) => return fail(Status::Failed(e.clone())),
        };
        if let Some(hit) = lock(&self.cache).get(&key) {
            let d = start.elapsed();
            self.emit(
                req,
                Event::Finished {
                    node: p.id.to_string(),
                    duration: d,
                    cache_hit: true,
                },
            );
            return Outcome::Done(hit, Status::Cached, d);
        }
        if req.cancel.is_cancelled() {
            return fail(Status::Cancelled);
        }
        self.emit(
            req,
            Event::Started {
                node: p.id.to_string(),
            },
        );
        // Files of source nodes, checked against the hashes in the key.
        let mut files = BTreeMap::new();
        for (name, path) in &p.paths {
            let bytes = match std::fs::read(path) {
                Ok(b) => b,
                Err(e) => return fail(Status::Failed(file_error(path, &e))),
            };
            let expected = p
                .record
                .as_ref()
                .and_then(|r| r.files.iter().find(|(n, _)| n == name).map(|(_, h)| *h));
            if expected.is_some_and(|h| h != *blake3::hash(&bytes).as_bytes()) {
                return fail(Status::Failed(NodeError::File {
                    path: path.clone(),
                    message: "changed while it was being read; run again".into(),
                }));
            }
            files.insert(
                name.to_string(),
                SourceFile {
                    path: path.clone(),
                    bytes: bytes.into(),
                },
            );
        }
        let node_id = p.id.to_string();
        let progress = |fraction: f32| {
            self.emit(
                req,
                Event::Progress {
                    node: node_id.clone(),
                    fraction,
                },
            );
        };
        // The node's own key hashes the whole upstream graph: export nodes write it
        // into their files (e.g. the STL header) for traceability.
        let ctx = EvalCtx::new(req.scale, self.config.limits, &req.cancel, &progress)
            .with_content_key(key.0)
            .with_point_frame(req.graph.point_frame);
        let def = p.def;
        let result = catch_unwind(AssertUnwindSafe(|| {
            def.eval(
                &Inputs::new(def.inputs(), &inputs),
                &Params::new(def.params(), &p.params, &files),
                &ctx,
            )
        }));
        let result = match result {
            Ok(r) => r,
            Err(panic) => {
                let msg = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown panic".into());
                Err(NodeError::Invalid(format!(
                    "internal error (please report it): the node panicked: {msg}"
                )))
            }
        };
        let out = match result {
            Ok(o) => o,
            Err(NodeError::Cancelled) => return fail(Status::Cancelled),
            Err(e) => return fail(Status::Failed(e)),
        };
        if out.values.len() != def.outputs().len()
            || out
                .values
                .iter()
                .zip(def.outputs())
                .any(|(v, s)| v.port_type() != s.ty)
        {
            return fail(Status::Failed(NodeError::Invalid(
                "internal error (please report it): outputs do not match the node's ports".into(),
            )));
        }
        let d = start.elapsed();
        let cached = Arc::new(CachedOutputs {
            values: out.values,
            stats: out.stats,
            compute_time: d,
        });
        if def.role() != Role::Export {
            lock(&self.cache).insert(key, cached.clone());
        }
        self.emit(
            req,
            Event::Finished {
                node: p.id.to_string(),
                duration: d,
                cache_hit: false,
            },
        );
        Outcome::Done(cached, Status::Computed, d)
    }
}

fn file_error(path: &std::path::Path, e: &std::io::Error) -> NodeError {
    let message = match e.kind() {
        std::io::ErrorKind::NotFound => "no such file".to_string(),
        std::io::ErrorKind::PermissionDenied => "permission denied".to_string(),
        _ => format!("cannot be read ({e})"),
    };
    NodeError::File {
        path: path.to_path_buf(),
        message,
    }
}

/// Why a node recomputed, comparing with its previous evaluation.
fn explain(prev: Option<&Record>, now: Option<&Record>) -> String {
    let (Some(prev), Some(now)) = (prev, now) else {
        return "first evaluation".to_string();
    };
    if prev.key == now.key {
        return "not in the cache (evicted, or an export)".to_string();
    }
    let mut why = Vec::new();
    for ((name, a), (_, b)) in prev.params.iter().zip(&now.params) {
        if a != b {
            why.push(format!("parameter `{name}` changed"));
        }
    }
    for ((name, a), (_, b)) in prev.inputs.iter().zip(&now.inputs) {
        if a != b {
            why.push(format!("input `{name}` changed"));
        }
    }
    if prev.files != now.files {
        why.push("its file changed".to_string());
    }
    if prev.settings != now.settings {
        why.push("the preview scale or limits changed".to_string());
    }
    if why.is_empty() {
        "the node implementation changed".to_string()
    } else {
        why.join(", ")
    }
}
