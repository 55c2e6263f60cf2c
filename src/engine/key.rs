//! Content keys (SPEC §3, STYLE 5): a blake3 hash of everything that can
//! change a node's outputs — kind, implementation version, canonical
//! parameters in spec order, the keys of its inputs (Merkle style), the
//! evaluation settings (preview scale, limits) and, for source nodes, the
//! bytes of the files they read. Nothing else goes in, so unchanged branches
//! keep their keys and reverting an edit finds the old entry.

use rilievo_nodes::{Limits, Node, ParamValue};

/// A 256-bit content key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CacheKey(pub [u8; 32]);

impl CacheKey {
    /// Lower-case hex of the whole key.
    pub fn hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// Settings of an evaluation that change results.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Preview scale in (0, 1].
    pub scale: f64,
    /// Decoder limits.
    pub limits: Limits,
    /// The graph's point frame (what the point parameters' pixels refer to).
    pub point_frame: Option<[f64; 2]>,
}

impl Settings {
    fn feed(&self, h: &mut blake3::Hasher) {
        h.update(&self.scale.to_bits().to_le_bytes());
        h.update(&self.limits.max_pixels.to_le_bytes());
        h.update(&self.limits.max_alloc_bytes.to_le_bytes());
        // Only when set, so graphs without one keep their keys.
        if let Some([w, h2]) = self.point_frame {
            h.update(b"point_frame\0");
            h.update(&w.to_bits().to_le_bytes());
            h.update(&h2.to_bits().to_le_bytes());
        }
    }
}

/// What feeds one input port: the upstream node's key and its output index.
pub type InputKey = Option<(CacheKey, u32)>;

/// The key of one node evaluation.
pub fn node_key(
    def: &dyn Node,
    params: &[ParamValue],
    inputs: &[InputKey],
    files: &[(&str, [u8; 32])],
    settings: &Settings,
) -> CacheKey {
    let mut h = blake3::Hasher::new();
    h.update(b"rilievo-node-key-v1\0");
    h.update(def.kind().as_bytes());
    h.update(&[0]);
    h.update(&def.version().to_le_bytes());
    let mut buf = Vec::with_capacity(64);
    for (spec, value) in def.params().iter().zip(params) {
        buf.clear();
        buf.extend_from_slice(spec.name.as_bytes());
        buf.push(0);
        value.canonical_bytes(&mut buf);
        h.update(&buf);
    }
    for (spec, input) in def.inputs().iter().zip(inputs) {
        h.update(spec.name.as_bytes());
        match input {
            Some((key, port)) => {
                h.update(&[1]);
                h.update(&key.0);
                h.update(&port.to_le_bytes());
            }
            None => {
                h.update(&[0]);
            }
        }
    }
    for (name, file_hash) in files {
        h.update(name.as_bytes());
        h.update(file_hash);
    }
    settings.feed(&mut h);
    CacheKey(*h.finalize().as_bytes())
}

/// The hash of a parameter value alone, to tell which parameter changed.
pub fn param_hash(value: &ParamValue) -> [u8; 32] {
    let mut buf = Vec::new();
    value.canonical_bytes(&mut buf);
    *blake3::hash(&buf).as_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rilievo_nodes::find;

    fn settings() -> Settings {
        Settings {
            scale: 1.0,
            point_frame: None,
            limits: Limits::default(),
        }
    }

    #[test]
    fn key_depends_on_params_inputs_and_scale_only() {
        let def = find("relief").unwrap();
        let params: Vec<ParamValue> = def
            .params()
            .iter()
            .map(|p| p.kind.default_value())
            .collect();
        let up = CacheKey([7; 32]);
        let k = node_key(def, &params, &[Some((up, 0))], &[], &settings());
        assert_eq!(
            k,
            node_key(def, &params, &[Some((up, 0))], &[], &settings())
        );
        let mut p2 = params.clone();
        p2[0] = ParamValue::Float(123.0);
        assert_ne!(k, node_key(def, &p2, &[Some((up, 0))], &[], &settings()));
        assert_ne!(
            k,
            node_key(
                def,
                &params,
                &[Some((CacheKey([8; 32]), 0))],
                &[],
                &settings()
            )
        );
        let half = Settings {
            scale: 0.5,
            ..settings()
        };
        assert_ne!(k, node_key(def, &params, &[Some((up, 0))], &[], &half));
        let framed = Settings {
            point_frame: Some([2112.0, 1080.0]),
            ..settings()
        };
        assert_ne!(k, node_key(def, &params, &[Some((up, 0))], &[], &framed));
    }

    #[test]
    fn negative_zero_is_folded() {
        assert_eq!(
            param_hash(&ParamValue::Float(0.0)),
            param_hash(&ParamValue::Float(-0.0))
        );
    }
}
