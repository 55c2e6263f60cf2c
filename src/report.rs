//! Reports of an evaluation: the per-node timing table the CLI prints and
//! the machine-readable JSON report (`--report FILE.json`).

use std::fmt::Write as _;

use rilievo_nodes::value::Stat;
use serde_json::{Map, Value as Json, json};

use crate::engine::{Evaluation, Status};
use crate::output::Written;

/// A short word for a status.
pub fn status_word(s: &Status) -> &'static str {
    match s {
        Status::Computed => "computed",
        Status::Cached => "cached",
        Status::Failed(_) => "failed",
        Status::Blocked(_) => "blocked",
        Status::Cancelled => "cancelled",
    }
}

fn ms(d: std::time::Duration) -> f64 {
    (d.as_secs_f64() * 1e6).round() / 1e3
}

/// The per-node timing table, in evaluation order.
pub fn timings_table(eval: &Evaluation) -> String {
    let mut s = String::new();
    let idw = eval
        .order()
        .iter()
        .map(String::len)
        .max()
        .unwrap_or(4)
        .max(4);
    let kw = eval
        .nodes
        .values()
        .map(|r| r.kind.len())
        .max()
        .unwrap_or(4)
        .max(4);
    let _ = writeln!(
        s,
        "{:<idw$}  {:<kw$}  {:<9}  {:>10}  note",
        "node", "kind", "status", "time"
    );
    for id in eval.order() {
        let r = &eval.nodes[id];
        let note = match &r.status {
            Status::Computed => r.reason.clone().unwrap_or_default(),
            Status::Failed(e) => e.to_string(),
            Status::Blocked(by) => format!("input node `{by}` failed"),
            _ => String::new(),
        };
        let _ = writeln!(
            s,
            "{id:<idw$}  {:<kw$}  {:<9}  {:>7.1} ms  {note}",
            r.kind,
            status_word(&r.status),
            ms(r.duration)
        );
    }
    let _ = writeln!(s, "total {:.1} ms", ms(eval.total));
    s
}

fn stat_json(s: &Stat) -> Json {
    match s {
        Stat::Int(v) => json!(v),
        Stat::Float(v) => json!(v),
        Stat::Text(v) => json!(v),
    }
}

/// The JSON report.
pub fn json_report(
    graph_file: &str,
    variant: Option<&str>,
    scale: f64,
    eval: &Evaluation,
    written: &[Written],
    error: Option<&str>,
) -> Json {
    let nodes: Vec<Json> = eval
        .order()
        .iter()
        .map(|id| {
            let r = &eval.nodes[id];
            let mut stats = Map::new();
            for (k, v) in &r.stats {
                stats.insert(k.clone(), stat_json(v));
            }
            json!({
                "id": id,
                "kind": r.kind,
                "status": status_word(&r.status),
                "cache_hit": r.status == Status::Cached,
                "duration_ms": ms(r.duration),
                "reason": r.reason,
                "error": match &r.status {
                    Status::Failed(e) => Some(e.to_string()),
                    Status::Blocked(by) => Some(format!("input node `{by}` failed")),
                    _ => None,
                },
                "stats": stats,
                "key": r.key.map(|k| k.hex()),
            })
        })
        .collect();
    let outputs: Vec<Json> = written
        .iter()
        .map(|w| {
            json!({
                "name": w.name,
                "path": w.path.display().to_string(),
                "bytes": w.bytes,
                "summary": w.summary,
            })
        })
        .collect();
    json!({
        "rilievo": env!("CARGO_PKG_VERSION"),
        "graph": graph_file,
        "variant": variant,
        "scale": scale,
        "ok": error.is_none() && eval.ok(),
        "error": error,
        "total_ms": ms(eval.total),
        "nodes": nodes,
        "outputs": outputs,
    })
}
