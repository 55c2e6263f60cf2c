//! The command line (SPEC §6): `run`, `ab` (two versions of a graph
//! compared), `validate`, `nodes`, and `pin`, which writes a
//! full-resolution automatic vanishing point into the graph.
//!
//! Exit codes: 0 success; 1 the evaluation failed or outputs could not be
//! written; 2 the command line or the graph is invalid. Errors go to stderr
//! as one sentence each, naming the file, node and parameter; no partial
//! output file is ever left behind.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Duration;

use clap::{Parser, Subcommand};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::engine::{Engine, EngineConfig, Event, Request};
use crate::graph::{self, Graph, GraphError, PortRef, params::from_cli_text, split_target};
use crate::output::{Written, write_atomic, write_outputs};
use crate::report;
use rilievo_nodes::ParamValue;

/// rilievo: turn the photograph of a painting into a tactile bas-relief.
#[derive(Parser, Debug)]
#[command(name = "rilievo", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Evaluate a graph and write its outputs.
    Run(RunArgs),
    /// Compare two versions of a graph (variants and --set values) on one
    /// height port: a sheet of both shaded and their difference, and metrics.
    Ab(AbArgs),
    /// Check a graph file without evaluating it.
    Validate {
        /// The graph file (.ron).
        graph: PathBuf,
        /// Rewrite the file in canonical form (sorted nodes and parameters,
        /// the layout the editor saves) when it is valid and not already so.
        #[arg(long)]
        canonical: bool,
    },
    /// Estimate a vanishing_point node's V at full resolution and write it
    /// into the graph file as a manual point, so that every preview scale
    /// uses the point the full run finds (the file is rewritten in canonical
    /// form).
    Pin(PinArgs),
    /// List the node kinds with their ports and parameters.
    Nodes {
        /// As Markdown tables (the README's node table).
        #[arg(long, conflicts_with = "json")]
        markdown: bool,
        /// As JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    /// The graph file (.ron).
    graph: PathBuf,
    /// Bind a graph input to a file: NAME=PATH (PATH relative to the current folder).
    #[arg(long = "input", value_name = "NAME=PATH")]
    inputs: Vec<String>,
    /// Set a parameter: NODE.PARAM=VALUE, VALUE in RON (strings may be bare words).
    #[arg(long = "set", value_name = "NODE.PARAM=VALUE")]
    sets: Vec<String>,
    /// Apply one of the graph's variants before any --set.
    #[arg(long)]
    variant: Option<String>,
    /// Preview scale in (0, 1]: 0.25 evaluates at a quarter of each side.
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Output folder (default: out/<graph name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write a JSON report of per-node timings, cache hits and stats.
    #[arg(long, value_name = "FILE.json")]
    report: Option<PathBuf>,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
    /// Worker threads (default, or 0: all cores). Results are identical for any count.
    #[arg(long)]
    threads: Option<usize>,
    /// Cache budget in MiB (default: a quarter of physical memory).
    #[arg(long, value_name = "MIB")]
    cache_mb: Option<usize>,
    /// Largest image accepted, in megapixels.
    #[arg(long, default_value_t = 200.0)]
    max_megapixels: f64,
}

#[derive(clap::Args, Debug)]
struct AbArgs {
    /// The graph file (.ron).
    graph: PathBuf,
    /// Version A: a variant name or NODE.PARAM=VALUE, repeatable (variants first, in order).
    #[arg(long = "a", value_name = "VARIANT|NODE.PARAM=VALUE")]
    a: Vec<String>,
    /// Version B, like --a.
    #[arg(long = "b", value_name = "VARIANT|NODE.PARAM=VALUE")]
    b: Vec<String>,
    /// The height port compared (default: the relief node's `height`).
    #[arg(long, value_name = "NODE.PORT")]
    port: Option<String>,
    /// Bind a graph input to a file: NAME=PATH (PATH relative to the current folder).
    #[arg(long = "input", value_name = "NAME=PATH")]
    inputs: Vec<String>,
    /// Preview scale in (0, 1].
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Output folder for ab.png and ab.json (default: out/<graph name>-ab).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
}

#[derive(clap::Args, Debug)]
struct PinArgs {
    /// The graph file (.ron).
    graph: PathBuf,
    /// The vanishing_point node to pin (default: the graph's only one).
    #[arg(long)]
    node: Option<String>,
    /// Bind a graph input to a file: NAME=PATH (PATH relative to the current folder).
    #[arg(long = "input", value_name = "NAME=PATH")]
    inputs: Vec<String>,
    /// Set a parameter for the estimate only: NODE.PARAM=VALUE (not written to the file).
    #[arg(long = "set", value_name = "NODE.PARAM=VALUE")]
    sets: Vec<String>,
    /// Print the point without rewriting the file.
    #[arg(long)]
    dry_run: bool,
    /// Pin the N-th of the other candidates a flagged estimate lists at full
    /// resolution (1 is the first listed; `--dry-run` prints the list, and a
    /// full-scale scene_overlay numbers them) instead of the estimate itself.
    #[arg(long, value_name = "N")]
    candidate: Option<usize>,
    /// Largest image accepted, in megapixels.
    #[arg(long, default_value_t = 200.0)]
    max_megapixels: f64,
}

/// An error for the user, with its exit code.
#[derive(Debug)]
pub struct CliError {
    code: u8,
    message: String,
}

impl CliError {
    fn usage(message: impl Into<String>) -> Self {
        Self {
            code: 2,
            message: message.into(),
        }
    }
    fn failed(message: impl Into<String>) -> Self {
        Self {
            code: 1,
            message: message.into(),
        }
    }
}

impl From<GraphError> for CliError {
    fn from(e: GraphError) -> Self {
        Self::usage(e.to_string())
    }
}

/// Parses the command line, runs it, prints errors once; the process exit code.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            for line in e.message.lines() {
                eprintln!("error: {line}");
            }
            ExitCode::from(e.code)
        }
    }
}

/// Whether `dir` is, or can become, a folder: it and its nearest existing
/// ancestor must be folders (nothing is created here).
fn check_out_dir(dir: &Path) -> Result<(), String> {
    for a in dir.ancestors().filter(|a| !a.as_os_str().is_empty()) {
        match std::fs::metadata(a) {
            Ok(m) if m.is_dir() => return Ok(()),
            Ok(_) if a == dir => {
                return Err(format!(
                    "--out {}: is a file, not a folder; give a folder for the outputs",
                    dir.display()
                ));
            }
            Ok(_) => {
                return Err(format!(
                    "--out {}: {} is a file, so the folder cannot be created there",
                    dir.display(),
                    a.display()
                ));
            }
            Err(_) => {}
        }
    }
    Ok(())
}

fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Run(args) => run_graph(args),
        Command::Pin(args) => pin(args),
        Command::Ab(args) => ab(args),
        Command::Validate { graph, canonical } => {
            let g = graph::file::load(&graph)?;
            if canonical {
                let text = graph::file::to_string(&g);
                if std::fs::read_to_string(&graph).ok().as_deref() != Some(text.as_str()) {
                    crate::output::write_atomic(&graph, text.as_bytes())
                        .map_err(CliError::failed)?;
                    println!("{}: rewritten in canonical form", graph.display());
                }
            }
            let unbound: Vec<&str> = g
                .inputs
                .iter()
                .filter(|(_, v)| v.is_empty())
                .map(|(k, _)| k.as_str())
                .collect();
            println!(
                "{}: valid ({} nodes, {} links, {} outputs, {} variants)",
                graph.display(),
                g.nodes.len(),
                g.links.len(),
                g.outputs.len(),
                g.variants.len()
            );
            if !unbound.is_empty() {
                println!("inputs to bind with --input: {}", unbound.join(", "));
            }
            Ok(())
        }
        Command::Nodes { markdown, json } => {
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&crate::catalog::json()).unwrap_or_default()
                );
            } else if markdown {
                print!("{}", crate::catalog::markdown());
            } else {
                print!("{}", crate::catalog::text());
            }
            Ok(())
        }
    }
}

/// Applies `--set NODE.PARAM=VALUE` items to `g`.
pub fn apply_sets(g: &mut Graph, sets: &[String]) -> Result<(), CliError> {
    for s in sets {
        let (target, value) = s.split_once('=').ok_or_else(|| {
            CliError::usage(format!("--set `{s}` is not of the form NODE.PARAM=VALUE"))
        })?;
        let (node, param) = split_target(target)
            .map_err(|e| CliError::usage(format!("--set `{s}`: {}", e.message)))?;
        let inst = g.nodes.get(node).ok_or_else(|| {
            let known: Vec<&str> = g.nodes.keys().map(String::as_str).collect();
            CliError::usage(format!(
                "--set `{s}`: there is no node `{node}` in the graph (nodes: {})",
                known.join(", ")
            ))
        })?;
        let def = g
            .registry
            .find(&inst.kind)
            .ok_or_else(|| CliError::usage(graph::unknown_kind(&inst.kind)))?;
        let spec = def
            .params()
            .iter()
            .find(|p| p.name == param)
            .ok_or_else(|| {
                CliError::usage(format!(
                    "--set `{s}`: node `{node}`: {}",
                    graph::unknown_param(def, param)
                ))
            })?;
        let v = from_cli_text(&spec.kind, value).map_err(|m| {
            CliError::usage(format!(
                "--set `{s}`: node `{node}`: parameter `{param}` {m}"
            ))
        })?;
        g.set_param(node, param, v)?;
    }
    Ok(())
}

fn parse_bindings(g: &Graph, items: &[String]) -> Result<BTreeMap<String, PathBuf>, CliError> {
    let mut out = BTreeMap::new();
    for item in items {
        let (name, path) = item.split_once('=').ok_or_else(|| {
            CliError::usage(format!("--input `{item}` is not of the form NAME=PATH"))
        })?;
        if !g.inputs.contains_key(name) {
            let known: Vec<&str> = g.inputs.keys().map(String::as_str).collect();
            return Err(CliError::usage(format!(
                "--input `{item}`: the graph has no input `{name}` (inputs: {})",
                if known.is_empty() {
                    "none".to_string()
                } else {
                    known.join(", ")
                }
            )));
        }
        out.insert(name.to_string(), PathBuf::from(path));
    }
    Ok(out)
}

struct Progress {
    multi: MultiProgress,
    total: ProgressBar,
    bars: Mutex<HashMap<String, ProgressBar>>,
    kinds: HashMap<String, String>,
}

impl Progress {
    fn new(g: &Graph, quiet: bool) -> Self {
        let multi = MultiProgress::with_draw_target(if quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        });
        let total = multi.add(ProgressBar::new(g.nodes.len() as u64));
        total.set_style(
            ProgressStyle::with_template("{prefix:>8} [{bar:30}] {pos}/{len} nodes {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        total.set_prefix("rilievo");
        Self {
            multi,
            total,
            bars: Mutex::new(HashMap::new()),
            kinds: g
                .nodes
                .iter()
                .map(|(k, v)| (k.clone(), v.kind.clone()))
                .collect(),
        }
    }

    fn on(&self, e: &Event) {
        let mut bars = self
            .bars
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        match e {
            Event::Started { node } => {
                let bar = self.multi.add(ProgressBar::new(1000));
                bar.set_style(
                    ProgressStyle::with_template("{prefix:>8} [{bar:30}] {percent:>3}% {msg}")
                        .unwrap_or_else(|_| ProgressStyle::default_bar())
                        .progress_chars("=> "),
                );
                bar.set_message(format!(
                    "{node} ({})",
                    self.kinds.get(node).map_or("", String::as_str)
                ));
                bar.enable_steady_tick(Duration::from_millis(200));
                bars.insert(node.clone(), bar);
            }
            Event::Progress { node, fraction } => {
                if let Some(b) = bars.get(node) {
                    b.set_position((fraction * 1000.0) as u64);
                }
            }
            Event::Finished { node, .. } | Event::Failed { node, .. } => {
                if let Some(b) = bars.remove(node) {
                    b.finish_and_clear();
                    self.multi.remove(&b);
                }
                self.total.inc(1);
            }
        }
    }

    fn finish(&self) {
        self.total.finish_and_clear();
        let _ = self.multi.clear();
    }
}

/// `out/<graph file stem><suffix>`, the default output folder.
fn default_out(graph: &Path, suffix: &str) -> PathBuf {
    let stem = graph
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("graph");
    Path::new("out").join(format!("{stem}{suffix}"))
}

/// `--scale` must lie in (0, 1].
fn check_scale(scale: f64) -> Result<(), CliError> {
    if scale > 0.0 && scale <= 1.0 {
        Ok(())
    } else {
        Err(CliError::usage(format!(
            "--scale must be in (0, 1], got {scale}"
        )))
    }
}

/// The engine's configuration with `--max-megapixels`, which must be positive.
fn engine_config(max_megapixels: f64) -> Result<EngineConfig, CliError> {
    if max_megapixels.is_nan() || max_megapixels <= 0.0 {
        return Err(CliError::usage("--max-megapixels must be positive"));
    }
    let mut config = EngineConfig::default();
    config.limits.max_pixels = (max_megapixels * 1e6) as u64;
    Ok(config)
}

/// The evaluation's node errors, one line each.
fn error_lines(eval: &crate::engine::Evaluation) -> Vec<String> {
    eval.errors()
        .iter()
        .map(|e| crate::graph::one_line(&e.to_string()).into_owned())
        .collect()
}

fn run_graph(args: RunArgs) -> Result<(), CliError> {
    let mut g = graph::file::load(&args.graph)?;
    if let Some(v) = &args.variant {
        g.apply_variant(v)?;
    }
    apply_sets(&mut g, &args.sets)?;
    g.validate()?;
    let bindings = parse_bindings(&g, &args.inputs)?;
    check_scale(args.scale)?;
    let mut config = engine_config(args.max_megapixels)?;
    if g.outputs.is_empty() {
        return Err(CliError::usage(format!(
            "{}: the graph declares no outputs, so there is nothing to write",
            args.graph.display()
        )));
    }
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| default_out(&args.graph, ""));
    // Before the evaluation, which may take minutes: a folder that cannot
    // hold the outputs is a usage error now, not a failure after the work.
    check_out_dir(&out_dir).map_err(CliError::usage)?;
    if let Some(mb) = args.cache_mb {
        config.cache_budget = mb << 20;
    }
    let engine = Engine::new(config);
    let progress = Progress::new(&g, args.quiet);
    let on_event = |e: &Event| progress.on(e);
    let request = Request {
        graph: &g,
        targets: Vec::new(),
        scale: args.scale,
        bindings,
        cancel: Default::default(),
        events: Some(&on_event),
    };
    let eval = match args.threads {
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .thread_name(|i| format!("rilievo-worker-{i}"))
                .build()
                .map_err(|e| CliError::usage(format!("cannot start {n} threads ({e})")))?;
            pool.install(|| engine.evaluate(&request))
        }
        None => engine.evaluate(&request),
    }?;
    progress.finish();

    let graph_name = args.graph.display().to_string();
    let result = if eval.ok() {
        write_outputs(&g, &eval, &out_dir).map_err(CliError::failed)
    } else {
        let msgs = error_lines(&eval);
        Err(CliError::failed(if msgs.is_empty() {
            "the evaluation was cancelled".to_string()
        } else {
            format!("{}\nno output was written", msgs.join("\n"))
        }))
    };
    let written: Vec<Written> = result.as_ref().map(Clone::clone).unwrap_or_default();
    if let Some(path) = &args.report {
        let err = result.as_ref().err().map(|e| e.message.as_str());
        let json = report::json_report(
            &graph_name,
            args.variant.as_deref(),
            args.scale,
            &eval,
            &written,
            err,
        );
        let text = serde_json::to_string_pretty(&json).unwrap_or_default();
        write_atomic(path, text.as_bytes()).map_err(CliError::failed)?;
    }
    // Nodes that succeeded but want a look (stat `warning`), even when quiet.
    for (id, n) in &eval.nodes {
        if let Some(w) = n.stats.get(rilievo_nodes::value::WARNING_STAT) {
            eprintln!("warning: node `{id}` ({}): {w}", n.kind);
        }
    }
    if !args.quiet {
        print!("{}", report::timings_table(&eval));
        for w in &written {
            println!(
                "wrote {} ({} bytes): {}",
                w.path.display(),
                w.bytes,
                w.summary
            );
        }
    }
    result.map(|_| ())
}

/// The ids of `g`'s nodes of `kind`, in id order.
fn nodes_of_kind<'g>(g: &'g Graph, kind: &str) -> Vec<&'g String> {
    g.nodes
        .iter()
        .filter(|(_, n)| n.kind == kind)
        .map(|(id, _)| id)
        .collect()
}

/// The vanishing_point node `pin` works on: `wanted`, or the graph's only one.
fn pin_node(g: &Graph, wanted: Option<&str>) -> Result<String, CliError> {
    const KIND: &str = "vanishing_point";
    if let Some(id) = wanted {
        let inst = g.nodes.get(id).ok_or_else(|| {
            CliError::usage(format!("--node {id}: there is no node `{id}` in the graph"))
        })?;
        if inst.kind != KIND {
            return Err(CliError::usage(format!(
                "--node {id}: node `{id}` is a `{}`; only {KIND} nodes can be pinned",
                inst.kind
            )));
        }
        return Ok(id.to_string());
    }
    match nodes_of_kind(g, KIND).as_slice() {
        [one] => Ok((*one).clone()),
        [] => Err(CliError::usage(format!(
            "the graph has no {KIND} node, so there is nothing to pin"
        ))),
        many => Err(CliError::usage(format!(
            "the graph has {} {KIND} nodes ({}); choose one with --node",
            many.len(),
            many.iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ))),
    }
}

fn pin(args: PinArgs) -> Result<(), CliError> {
    let original = graph::file::load(&args.graph)?;
    let node = pin_node(&original, args.node.as_deref())?;
    // The estimate runs with --set applied; the file gets only the pin.
    let mut g = original.clone();
    apply_sets(&mut g, &args.sets)?;
    g.set_param(&node, "mode", ParamValue::Text("auto".into()))?;
    g.validate()?;
    let bindings = parse_bindings(&g, &args.inputs)?;
    let engine = Engine::new(engine_config(args.max_megapixels)?);
    let target = crate::graph::PortRef {
        node: node.clone(),
        port: "scene".into(),
    };
    let request = Request {
        graph: &g,
        targets: vec![target.clone()],
        scale: 1.0,
        bindings,
        cancel: Default::default(),
        events: None,
    };
    let eval = engine.evaluate(&request)?;
    let Some(rilievo_nodes::Value::Scene(scene)) = eval.value(&g, &target) else {
        let msgs = error_lines(&eval);
        return Err(CliError::failed(format!(
            "{}\nnothing was pinned",
            msgs.join("\n")
        )));
    };
    if scene.confidence <= 0.0 {
        // No estimate (the node falls back to the centre): nothing to pin.
        let why = scene.notes.first().map_or("", String::as_str);
        return Err(CliError::failed(format!(
            "node `{node}`: {why}; nothing was pinned"
        )));
    }
    // Points are in painting pixels: the graph's point frame when it has one.
    let k = g
        .point_frame
        .map_or(1.0, |[fw, _]| scene.size.0 as f64 / fw);
    let flagged = scene.confidence < rilievo_nodes::vanishing_point::CONFIDENT;
    let chosen = match args.candidate {
        None => scene.vanishing_point,
        Some(n) => match n.checked_sub(1).and_then(|i| scene.candidates.get(i)) {
            Some(&c) => c,
            None => {
                let listed = scene.candidates.len();
                let what = if listed == 0 {
                    format!(
                        "the estimate (confidence {:.2}) lists no other candidates; it lists \
                         them only when its confidence is below {}",
                        scene.confidence,
                        rilievo_nodes::vanishing_point::CONFIDENT
                    )
                } else {
                    format!("the estimate lists candidates 1 to {listed}")
                };
                return Err(CliError::usage(format!(
                    "--candidate {n}: {what}; nothing was pinned"
                )));
            }
        },
    };
    // In painting pixels, to 0.1 px.
    let to_painting = |p: [f64; 2]| p.map(|c| (c / k * 10.0).round() / 10.0);
    let [x, y] = to_painting(chosen);
    let mut pinned = original;
    pinned.set_param(&node, "mode", ParamValue::Text("manual".into()))?;
    pinned.set_param(&node, "point", ParamValue::Point([x, y]))?;
    if let Some(n) = args.candidate {
        let [ex, ey] = to_painting(scene.vanishing_point);
        println!(
            "node `{node}`: candidate {n} at ({x}, {y}) painting px (the estimate, at confidence \
             {:.2}, is at ({ex}, {ey}))",
            scene.confidence,
        );
    } else {
        println!(
            "node `{node}`: V at ({x}, {y}) painting px, confidence {:.2}{}",
            scene.confidence,
            if flagged {
                " (low: look at the scene's notes, or at a scene_overlay, before trusting it)"
            } else {
                ""
            }
        );
    }
    if flagged {
        for n in scene
            .notes
            .iter()
            .filter(|n| n.starts_with("low confidence") || n.starts_with("other candidates"))
        {
            println!("  {n}");
        }
    }
    if args.dry_run {
        return Ok(());
    }
    let text = graph::file::to_string(&pinned);
    write_atomic(&args.graph, text.as_bytes()).map_err(CliError::failed)?;
    println!(
        "{}: `{node}` set to mode \"manual\" at that point (rewritten in canonical form)",
        args.graph.display()
    );
    Ok(())
}

/// `g` with one A/B side applied: its variant names, then its sets.
fn ab_side(g: &Graph, side: &[String], flag: &str) -> Result<Graph, CliError> {
    let mut g = g.clone();
    let (sets, variants): (Vec<String>, Vec<String>) =
        side.iter().cloned().partition(|s| s.contains('='));
    for v in &variants {
        g.apply_variant(v)
            .map_err(|e| CliError::usage(format!("{flag} {v}: {}", e.message)))?;
    }
    apply_sets(&mut g, &sets)?;
    g.validate()?;
    Ok(g)
}

/// The compared port: `--port`, or the graph's relief node's `height`
/// (with its `pitch_mm`, for renders true to the object).
fn ab_port(g: &Graph, port: Option<&str>) -> Result<(PortRef, Option<PortRef>), CliError> {
    let pitch_of = |node: &str| {
        g.def(node)
            .filter(|d| d.outputs().iter().any(|p| p.name == "pitch_mm"))
            .map(|_| PortRef {
                node: node.to_string(),
                port: "pitch_mm".into(),
            })
    };
    if let Some(text) = port {
        let p = PortRef::parse(text).ok_or_else(|| {
            CliError::usage(format!("--port {text}: give NODE.PORT, e.g. relief.height"))
        })?;
        let def = g.def(&p.node).ok_or_else(|| {
            CliError::usage(format!(
                "--port {text}: there is no node `{}` in the graph",
                p.node
            ))
        })?;
        let spec = def
            .outputs()
            .iter()
            .find(|o| o.name == p.port)
            .ok_or_else(|| {
                let names: Vec<&str> = def.outputs().iter().map(|o| o.name).collect();
                CliError::usage(format!(
                    "--port {text}: node `{}` has no output `{}` (outputs: {})",
                    p.node,
                    p.port,
                    names.join(", ")
                ))
            })?;
        if spec.ty != rilievo_nodes::PortType::Height {
            return Err(CliError::usage(format!(
                "--port {text}: is a {:?} output; ab compares Height outputs",
                spec.ty
            )));
        }
        let pitch = pitch_of(&p.node);
        return Ok((p, pitch));
    }
    let relief = nodes_of_kind(g, "relief");
    match relief.as_slice() {
        [one] => Ok((
            PortRef {
                node: (*one).clone(),
                port: "height".into(),
            },
            pitch_of(one),
        )),
        _ => Err(CliError::usage(format!(
            "the graph has {} relief nodes; choose the compared height with --port NODE.PORT",
            relief.len()
        ))),
    }
}

fn ab(args: AbArgs) -> Result<(), CliError> {
    let base = graph::file::load(&args.graph)?;
    if args.a.is_empty() && args.b.is_empty() {
        return Err(CliError::usage(
            "give --a or --b (a variant name or NODE.PARAM=VALUE); the other side is the graph as saved",
        ));
    }
    check_scale(args.scale)?;
    let ga = ab_side(&base, &args.a, "--a")?;
    let gb = ab_side(&base, &args.b, "--b")?;
    let (port, pitch_port) = ab_port(&base, args.port.as_deref())?;
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| default_out(&args.graph, "-ab"));
    check_out_dir(&out_dir).map_err(CliError::usage)?;
    let bindings = parse_bindings(&base, &args.inputs)?;
    // One engine: B reuses what A computed and its changes do not reach.
    let engine = Engine::new(EngineConfig::default());
    let mut targets = vec![port.clone()];
    targets.extend(pitch_port.clone());
    let eval = |g: &Graph| -> Result<crate::engine::Evaluation, CliError> {
        let request = Request {
            graph: g,
            targets: targets.clone(),
            scale: args.scale,
            bindings: bindings.clone(),
            cancel: Default::default(),
            events: None,
        };
        let e = engine.evaluate(&request)?;
        if !e.ok() {
            let msgs = error_lines(&e);
            return Err(CliError::failed(format!(
                "{}\nno comparison was written",
                msgs.join("\n")
            )));
        }
        Ok(e)
    };
    let (ea, eb) = (eval(&ga)?, eval(&gb)?);
    let height = |e: &crate::engine::Evaluation, g: &Graph, side: &str| match e.value(g, &port) {
        Some(rilievo_nodes::Value::Height(h)) => Ok(h.clone()),
        _ => Err(CliError::failed(format!("{side}: `{port}` gave no height"))),
    };
    let (ha, hb) = (height(&ea, &ga, "A")?, height(&eb, &gb, "B")?);
    if ha.size() != hb.size() {
        return Err(CliError::failed(format!(
            "A's `{port}` is {}x{} and B's is {}x{}: the difference needs one size (compare \
             versions of the same relief size)",
            ha.width(),
            ha.height(),
            hb.width(),
            hb.height()
        )));
    }
    let pitch = |e: &crate::engine::Evaluation, g: &Graph| {
        pitch_port.as_ref().and_then(|p| match e.value(g, p) {
            Some(rilievo_nodes::Value::Scalar(s)) if s.is_finite() && *s > 0.0 => Some(*s),
            _ => None,
        })
    };
    let (pa, pb) = (pitch(&ea, &ga), pitch(&eb, &gb));
    let sheet = crate::ab::sheet(&ha, &hb, if pa == pb { pa } else { None });
    let png = rilievo_nodes::scene_overlay::encode_rgb8(&sheet)
        .map_err(|e| CliError::failed(e.to_string()))?;
    let recomputed: Vec<&String> = eb
        .order()
        .iter()
        .filter(|id| matches!(eb.nodes[*id].status, crate::engine::Status::Computed))
        .collect();
    let mut m = crate::ab::metrics(&ha, &hb);
    m["graph"] = args.graph.display().to_string().into();
    m["port"] = port.to_string().into();
    m["scale"] = args.scale.into();
    m["unit"] = if pa.is_some() { "mm" } else { "" }.into();
    m["a"]["sides"] = serde_json::json!(args.a);
    m["b"]["sides"] = serde_json::json!(args.b);
    m["b"]["recomputed"] = serde_json::json!(recomputed);
    m["a"]["ms"] = (ea.total.as_secs_f64() * 1e3).into();
    m["b"]["ms"] = (eb.total.as_secs_f64() * 1e3).into();
    let text = serde_json::to_string_pretty(&m).unwrap_or_default();
    let (png_path, json_path) = (out_dir.join("ab.png"), out_dir.join("ab.json"));
    write_atomic(&png_path, &png).map_err(CliError::failed)?;
    write_atomic(&json_path, text.as_bytes()).map_err(CliError::failed)?;
    if !args.quiet {
        let d = &m["difference"];
        println!(
            "A/B on `{port}` ({}x{}): B − A max {:.4} {unit}, RMS {:.4}, {:.1} % of the samples \
             changed; B recomputed {} node(s)",
            ha.width(),
            ha.height(),
            d["max_abs"].as_f64().unwrap_or(0.0),
            d["rms"].as_f64().unwrap_or(0.0),
            100.0 * d["changed_fraction"].as_f64().unwrap_or(0.0),
            recomputed.len(),
            unit = if pa.is_some() { "mm" } else { "" },
        );
        println!("wrote {} and {}", png_path.display(), json_path.display());
    }
    Ok(())
}
