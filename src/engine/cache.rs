//! The output cache: content key → a node's outputs, with a byte budget and
//! least-recently-used eviction. An entry still held by someone (an
//! evaluation in progress, the editor's viewer) is never evicted: the cache
//! only drops entries whose `Arc` it holds alone.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

use rilievo_nodes::Value;
use rilievo_nodes::value::Stats;

use super::key::CacheKey;

/// One node's cached outputs.
#[derive(Debug)]
pub struct CachedOutputs {
    /// One value per output port.
    pub values: Vec<Value>,
    /// The node's statistics.
    pub stats: Stats,
    /// How long computing it took.
    pub compute_time: Duration,
}

impl CachedOutputs {
    /// Bytes held.
    pub fn byte_size(&self) -> usize {
        self.values.iter().map(Value::byte_size).sum::<usize>() + 256
    }
}

struct Entry {
    outputs: Arc<CachedOutputs>,
    bytes: usize,
    last_used: u64,
}

/// Memory use of the cache.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CacheStats {
    /// Entries held.
    pub entries: usize,
    /// Bytes held.
    pub bytes: usize,
    /// The budget.
    pub budget: usize,
}

/// A byte-budgeted LRU cache of node outputs.
pub struct Cache {
    entries: HashMap<CacheKey, Entry>,
    budget: usize,
    used: usize,
    tick: u64,
}

impl Cache {
    /// An empty cache holding at most `budget` bytes.
    pub fn new(budget: usize) -> Self {
        Self {
            entries: HashMap::new(),
            budget,
            used: 0,
            tick: 0,
        }
    }

    /// The outputs under `key`, marking them recently used.
    pub fn get(&mut self, key: &CacheKey) -> Option<Arc<CachedOutputs>> {
        self.tick += 1;
        let tick = self.tick;
        self.entries.get_mut(key).map(|e| {
            e.last_used = tick;
            e.outputs.clone()
        })
    }

    /// True when `key` is cached (without touching its recency).
    pub fn contains(&self, key: &CacheKey) -> bool {
        self.entries.contains_key(key)
    }

    /// Stores outputs; entries larger than the whole budget are not kept.
    pub fn insert(&mut self, key: CacheKey, outputs: Arc<CachedOutputs>) {
        let bytes = outputs.byte_size();
        if bytes > self.budget {
            return;
        }
        self.tick += 1;
        if let Some(old) = self.entries.insert(
            key,
            Entry {
                outputs,
                bytes,
                last_used: self.tick,
            },
        ) {
            self.used -= old.bytes;
        }
        self.used += bytes;
        self.evict(Some(key));
    }

    /// Drops least-recently-used entries that nobody else holds until within budget.
    fn evict(&mut self, keep: Option<CacheKey>) {
        if self.used <= self.budget {
            return;
        }
        let mut order: Vec<(u64, CacheKey)> = self
            .entries
            .iter()
            .filter(|(k, e)| Some(**k) != keep && Arc::strong_count(&e.outputs) == 1)
            .map(|(k, e)| (e.last_used, *k))
            .collect();
        order.sort_unstable();
        for (_, k) in order {
            if self.used <= self.budget {
                break;
            }
            if let Some(e) = self.entries.remove(&k) {
                self.used -= e.bytes;
            }
        }
    }

    /// Changes the budget, evicting as needed.
    pub fn set_budget(&mut self, budget: usize) {
        self.budget = budget;
        self.evict(None);
    }

    /// Drops every entry nobody else holds.
    pub fn purge(&mut self) {
        self.entries
            .retain(|_, e| Arc::strong_count(&e.outputs) > 1);
        self.used = self.entries.values().map(|e| e.bytes).sum();
    }

    /// Memory use.
    pub fn stats(&self) -> CacheStats {
        CacheStats {
            entries: self.entries.len(),
            bytes: self.used,
            budget: self.budget,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rilievo_nodes::Raster;

    fn outputs(n: usize) -> Arc<CachedOutputs> {
        Arc::new(CachedOutputs {
            values: vec![Value::Gray(Arc::new(Raster::filled(n, 1, 0.0)))],
            stats: Stats::new(),
            compute_time: Duration::ZERO,
        })
    }

    #[test]
    fn evicts_least_recently_used_first() {
        let one = outputs(1000).byte_size();
        let mut c = Cache::new(one * 2 + 10);
        c.insert(CacheKey([1; 32]), outputs(1000));
        c.insert(CacheKey([2; 32]), outputs(1000));
        assert!(c.get(&CacheKey([1; 32])).is_some());
        c.insert(CacheKey([3; 32]), outputs(1000));
        assert!(c.contains(&CacheKey([1; 32])));
        assert!(!c.contains(&CacheKey([2; 32])), "2 was least recently used");
        assert!(c.contains(&CacheKey([3; 32])));
        assert!(c.stats().bytes <= c.stats().budget);
    }

    #[test]
    fn never_evicts_entries_in_use() {
        let one = outputs(1000).byte_size();
        let mut c = Cache::new(one + 10);
        c.insert(CacheKey([1; 32]), outputs(1000));
        let held = c.get(&CacheKey([1; 32])).unwrap();
        c.insert(CacheKey([2; 32]), outputs(1000));
        assert!(c.contains(&CacheKey([1; 32])), "held entry was evicted");
        drop(held);
        c.purge();
        assert_eq!(c.stats().entries, 0);
    }

    #[test]
    fn oversized_entries_are_not_kept() {
        let mut c = Cache::new(10);
        c.insert(CacheKey([1; 32]), outputs(1000));
        assert_eq!(c.stats().entries, 0);
    }
}
