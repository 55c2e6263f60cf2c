//! Engine properties (SPEC §3): incremental evaluation equals a fresh one,
//! exactly the edited node and its descendants recompute, reverting an edit
//! recomputes nothing, failures block only descendants, cancellation stops
//! within one progress step and leaves the cache consistent, and results do
//! not depend on the thread count.
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use std::collections::{BTreeSet, HashSet};
use std::sync::Mutex;
use std::sync::atomic::Ordering;

use common::*;
use proptest::prelude::*;
use rilievo::engine::{CacheKey, Engine, EngineConfig, Evaluation, Event, Request, Status};
use rilievo::graph::{Graph, PortRef};
use rilievo::nodes::{ParamValue, Value};

fn all_ports(g: &Graph) -> Vec<PortRef> {
    g.nodes
        .keys()
        .map(|id| PortRef {
            node: id.clone(),
            port: "out".into(),
        })
        .collect()
}

fn eval(engine: &Engine, g: &Graph) -> Evaluation {
    let mut req = Request::new(g);
    req.targets = all_ports(g);
    engine.evaluate(&req).unwrap()
}

fn scalars(g: &Graph, e: &Evaluation) -> Vec<(String, u64)> {
    all_ports(g)
        .iter()
        .map(|p| match e.value(g, p) {
            Some(Value::Scalar(v)) => (p.node.clone(), v.to_bits()),
            other => panic!("{p}: {other:?}"),
        })
        .collect()
}

/// Node ids downstream of `id`, including it.
fn descendants(g: &Graph, id: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut stack = vec![id.to_string()];
    while let Some(n) = stack.pop() {
        if out.insert(n.clone()) {
            for l in g.links.iter().filter(|l| l.from.node == n) {
                stack.push(l.to.node.clone());
            }
        }
    }
    out
}

fn node_id(i: usize) -> String {
    format!("n{i:02}")
}

/// A random DAG: node i may take inputs from nodes before it.
fn build(spec: &[(f64, [Option<usize>; 3])]) -> Graph {
    let mut g = test_graph();
    for (i, (bias, ins)) in spec.iter().enumerate() {
        add(&mut g, &node_id(i), "t_sum");
        g.set_param(&node_id(i), "bias", ParamValue::Float(*bias))
            .unwrap();
        for (port, src) in ["a", "b", "c"].iter().zip(ins) {
            if let Some(s) = src.filter(|s| s < &i) {
                g.connect(
                    &format!("{}.out", node_id(s)),
                    &format!("{}.{port}", node_id(i)),
                )
                .unwrap();
            }
        }
    }
    g
}

#[derive(Clone, Debug)]
enum Edit {
    /// Set node's bias to a value never used before.
    Fresh(usize, f64),
    /// Rewire one input of a node to another earlier node (or disconnect it).
    Rewire(usize, usize, Option<usize>),
    /// Undo the previous edit.
    Revert,
}

fn edit_strategy() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (0usize..12, -1e6f64..1e6).prop_map(|(n, v)| Edit::Fresh(n, v)),
        (0usize..12, 0usize..3, proptest::option::of(0usize..12))
            .prop_map(|(n, p, s)| Edit::Rewire(n, p, s)),
        Just(Edit::Revert),
    ]
}

fn dag_strategy() -> impl Strategy<Value = Vec<(f64, [Option<usize>; 3])>> {
    proptest::collection::vec(
        (
            -100.0f64..100.0,
            [
                proptest::option::of(0usize..12),
                proptest::option::of(0usize..12),
                proptest::option::of(0usize..12),
            ],
        ),
        2..12,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn incremental_matches_fresh_and_recomputes_exactly_the_affected(
        spec in dag_strategy(),
        edits in proptest::collection::vec(edit_strategy(), 1..10),
    ) {
        let n = spec.len();
        let engine = Engine::new(EngineConfig::default());
        let mut g = build(&spec);
        let first = eval(&engine, &g);
        prop_assert_eq!(first.computed().len(), n);
        let mut seen: HashSet<CacheKey> = first.nodes.values().filter_map(|r| r.key).collect();
        let mut history: Vec<Graph> = vec![g.clone()];
        for edit in edits {
            let (affected, is_fresh): (BTreeSet<String>, bool) = match edit {
                Edit::Fresh(node, v) => {
                    let id = node_id(node % n);
                    g.set_param(&id, "bias", ParamValue::Float(v + 0.123_456_789)).unwrap();
                    (descendants(&g, &id), true)
                }
                Edit::Rewire(node, port, src) => {
                    let node = node % n;
                    let id = node_id(node);
                    let port = ["a", "b", "c"][port];
                    let to = PortRef { node: id.clone(), port: port.into() };
                    g.links.retain(|l| l.to != to);
                    if let Some(s) = src.map(|s| s % n).filter(|s| *s < node) {
                        g.connect(&format!("{}.out", node_id(s)), &format!("{id}.{port}")).unwrap();
                    }
                    (descendants(&g, &id), false)
                }
                Edit::Revert => {
                    if history.len() < 2 { continue; }
                    history.pop();
                    g = history.last().unwrap().clone();
                    let e = eval(&engine, &g);
                    prop_assert!(e.computed().is_empty(), "revert recomputed {:?}", e.computed());
                    continue;
                }
            };
            history.push(g.clone());
            let inc = eval(&engine, &g);
            let fresh = eval(&Engine::new(EngineConfig::default()), &g);
            prop_assert_eq!(scalars(&g, &inc), scalars(&g, &fresh));
            let computed: BTreeSet<String> = inc.computed().iter().map(|s| s.to_string()).collect();
            let new_keys: BTreeSet<String> = inc
                .nodes
                .iter()
                .filter(|(_, r)| !seen.contains(&r.key.unwrap()))
                .map(|(id, _)| id.clone())
                .collect();
            prop_assert_eq!(&computed, &new_keys, "recomputed exactly the nodes with new keys");
            prop_assert!(computed.is_subset(&affected), "{:?} ⊄ {:?}", computed, affected);
            if is_fresh {
                prop_assert_eq!(&computed, &affected, "a fresh value recomputes the node and its descendants");
            }
            seen.extend(inc.nodes.values().filter_map(|r| r.key));
        }
    }

    #[test]
    fn thread_count_does_not_change_results(spec in dag_strategy()) {
        let g = build(&spec);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| scalars(&g, &eval(&Engine::new(EngineConfig::default()), &g)))
        };
        prop_assert_eq!(run(1), run(2));
        prop_assert_eq!(run(1), run(4));
    }
}

#[test]
fn a_failing_node_blocks_only_its_descendants() {
    let mut g = test_graph();
    add(&mut g, "src", "t_sum");
    add(&mut g, "bad", "t_fail");
    add(&mut g, "after_bad", "t_sum");
    add(&mut g, "far_after", "t_sum");
    add(&mut g, "sibling", "t_sum");
    g.set_param("bad", "fail", ParamValue::Bool(true)).unwrap();
    g.connect("src.out", "bad.a").unwrap();
    g.connect("bad.out", "after_bad.a").unwrap();
    g.connect("after_bad.out", "far_after.a").unwrap();
    g.connect("src.out", "sibling.a").unwrap();
    let e = eval(&Engine::new(EngineConfig::default()), &g);
    assert_eq!(e.nodes["src"].status, Status::Computed);
    assert_eq!(e.nodes["sibling"].status, Status::Computed);
    assert!(matches!(e.nodes["bad"].status, Status::Failed(_)));
    assert_eq!(e.nodes["after_bad"].status, Status::Blocked("bad".into()));
    assert_eq!(
        e.nodes["far_after"].status,
        Status::Blocked("after_bad".into())
    );
    let errors = e.errors();
    assert_eq!(errors.len(), 1);
    assert_eq!(
        errors[0].to_string(),
        "node `bad` (t_fail): failing on purpose"
    );
    assert!(!e.ok());
}

#[test]
fn cancellation_stops_within_one_progress_step_and_keeps_the_cache_consistent() {
    let mut g = test_graph();
    add(&mut g, "before", "t_sum");
    add(&mut g, "slow", "t_slow");
    add(&mut g, "after", "t_sum");
    g.set_param("slow", "steps", ParamValue::Int(500)).unwrap();
    g.set_param("slow", "count", ParamValue::Bool(true))
        .unwrap();
    g.connect("before.out", "slow.a").unwrap();
    g.connect("slow.out", "after.a").unwrap();
    let engine = Engine::new(EngineConfig::default());
    let mut req = Request::new(&g);
    req.targets = all_ports(&g);
    let cancel = req.cancel.clone();
    let cancelled_at = Mutex::new(None);
    let on_event = |e: &Event| {
        if let Event::Progress { node, fraction } = e
            && node == "slow"
            && *fraction >= 0.01
        {
            let mut at = cancelled_at.lock().unwrap();
            if at.is_none() {
                *at = Some(SLOW_STEPS.load(Ordering::SeqCst));
                cancel.cancel();
            }
        }
    };
    req.events = Some(&on_event);
    SLOW_STEPS.store(0, Ordering::SeqCst);
    let e = engine.evaluate(&req).unwrap();
    let at = cancelled_at.lock().unwrap().unwrap();
    let done = SLOW_STEPS.load(Ordering::SeqCst);
    assert!(
        done <= at + 1,
        "ran {done} steps after cancelling at step {at}"
    );
    assert_eq!(e.nodes["slow"].status, Status::Cancelled);
    assert_eq!(e.nodes["after"].status, Status::Cancelled);
    assert_eq!(e.nodes["before"].status, Status::Computed);
    assert!(e.cancelled());

    // A new evaluation reuses what finished and computes the rest correctly.
    g.set_param("slow", "steps", ParamValue::Int(3)).unwrap();
    let again = eval(&engine, &g);
    assert_eq!(again.nodes["before"].status, Status::Cached);
    assert_eq!(again.nodes["slow"].status, Status::Computed);
    let fresh = eval(&Engine::new(EngineConfig::default()), &g);
    assert_eq!(scalars(&g, &again), scalars(&g, &fresh));
}

#[test]
fn the_engine_says_why_a_node_recomputed() {
    let mut g = test_graph();
    add(&mut g, "a", "t_sum");
    add(&mut g, "b", "t_sum");
    g.connect("a.out", "b.a").unwrap();
    let engine = Engine::new(EngineConfig::default());
    let e = eval(&engine, &g);
    assert_eq!(e.nodes["a"].reason.as_deref(), Some("first evaluation"));
    g.set_param("a", "bias", ParamValue::Float(2.0)).unwrap();
    let e = eval(&engine, &g);
    assert_eq!(
        e.nodes["a"].reason.as_deref(),
        Some("parameter `bias` changed")
    );
    assert_eq!(e.nodes["b"].reason.as_deref(), Some("input `a` changed"));
}

#[test]
fn events_report_start_progress_and_finish() {
    let mut g = test_graph();
    add(&mut g, "slow", "t_slow");
    g.set_param("slow", "steps", ParamValue::Int(4)).unwrap();
    let engine = Engine::new(EngineConfig::default());
    let events = Mutex::new(Vec::new());
    let on_event = |e: &Event| events.lock().unwrap().push(e.clone());
    let mut req = Request::new(&g);
    req.targets = all_ports(&g);
    req.events = Some(&on_event);
    engine.evaluate(&req).unwrap();
    let ev = std::mem::take(&mut *events.lock().unwrap());
    assert!(matches!(ev.first(), Some(Event::Started { node }) if node == "slow"));
    assert_eq!(
        ev.iter()
            .filter(|e| matches!(e, Event::Progress { .. }))
            .count(),
        4
    );
    assert!(matches!(
        ev.last(),
        Some(Event::Finished {
            cache_hit: false,
            ..
        })
    ));
    // A second evaluation is one cache hit.
    engine.evaluate(&req).unwrap();
    let ev = std::mem::take(&mut *events.lock().unwrap());
    assert!(matches!(
        ev.as_slice(),
        [Event::Finished {
            cache_hit: true,
            ..
        }]
    ));
}

#[test]
fn cache_budget_is_respected_and_evicted_entries_recompute() {
    let mut g = test_graph();
    for i in 0..5 {
        add(&mut g, &format!("n{i}"), "t_sum");
    }
    let engine = Engine::new(EngineConfig {
        cache_budget: 1,
        ..EngineConfig::default()
    });
    let e = eval(&engine, &g);
    assert_eq!(e.computed().len(), 5);
    assert_eq!(engine.cache_stats().entries, 0, "nothing fits in one byte");
    let e = eval(&engine, &g);
    assert_eq!(e.computed().len(), 5);
    assert_eq!(
        e.nodes["n0"].reason.as_deref(),
        Some("not in the cache (evicted, or an export)")
    );
}

/// Every node runs once per evaluation, however fast its inputs finish. The
/// engine once spawned the nodes whose inputs it found done while it was
/// still starting the sources: a node that became ready during that loop
/// (its input a cache hit) ran twice, counted its dependents down twice, and
/// a dependent then started before its other, slow input was done and was
/// reported `Cancelled`. It was seen in about one in three runs of the long
/// parameter-extremes test (a few hundred evaluations each), never here: this
/// test puts many fast pairs in that window (each `d` follows a cached
/// source `s` and feeds an `e` that also waits for `slow`) and checks the
/// invariant, but did not hit the race on the old code in the runs made.
#[test]
fn a_node_whose_inputs_finish_during_start_up_runs_once() {
    let mut g = test_graph();
    add(&mut g, "slow", "t_slow");
    g.set_param("slow", "steps", ParamValue::Int(2)).unwrap();
    let pairs = 600;
    for i in 0..pairs {
        let (s, d, e) = (format!("s{i:02}"), format!("d{i:02}"), format!("e{i:02}"));
        add(&mut g, &s, "t_sum");
        add(&mut g, &d, "t_sum");
        add(&mut g, &e, "t_sum");
        g.connect(&format!("{s}.out"), &format!("{d}.a")).unwrap();
        g.connect(&format!("{d}.out"), &format!("{e}.a")).unwrap();
        g.connect("slow.out", &format!("{e}.b")).unwrap();
    }
    let engine = Engine::new(EngineConfig::default());
    let finished = Mutex::new(Vec::new());
    let on_event = |e: &Event| {
        if let Event::Finished { node, .. } | Event::Failed { node, .. } = e {
            finished.lock().unwrap().push(node.clone());
        }
    };
    for round in 0..10 {
        // A fresh `slow` each round: `s` and `d` are cache hits, `e` waits.
        g.set_param("slow", "steps", ParamValue::Int(2 + round))
            .unwrap();
        let mut req = Request::new(&g);
        req.targets = all_ports(&g);
        req.events = Some(&on_event);
        let ev = engine.evaluate(&req).unwrap();
        let bad: Vec<_> = ev
            .nodes
            .iter()
            .filter(|(_, r)| !matches!(r.status, Status::Computed | Status::Cached))
            .map(|(id, r)| format!("{id}: {:?}", r.status))
            .collect();
        assert!(bad.is_empty(), "round {round}: {bad:?}");
        let mut seen = std::mem::take(&mut *finished.lock().unwrap());
        seen.sort();
        let n = seen.len();
        seen.dedup();
        assert_eq!(seen.len(), n, "round {round}: a node finished twice");
        assert_eq!(n, g.nodes.len(), "round {round}: every node finishes once");
    }
}
