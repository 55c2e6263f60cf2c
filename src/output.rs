//! Writing outputs: all or nothing, each file through a temporary name in
//! the same folder and a rename, so an interrupted or failed run never
//! leaves a partial file and never replaces a good one.

use std::path::{Path, PathBuf};

use rilievo_nodes::Value;

use crate::engine::Evaluation;
use crate::graph::Graph;

/// A file written by [`write_outputs`].
#[derive(Clone, Debug)]
pub struct Written {
    /// The output's name in the graph.
    pub name: String,
    /// Where it was written.
    pub path: PathBuf,
    /// Its size in bytes.
    pub bytes: u64,
    /// What it holds.
    pub summary: String,
}

fn same_extension(name: &str, ext: &str) -> bool {
    let got = Path::new(name)
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match got.as_deref() {
        Some(g) => g == ext || (ext == "tif" && g == "tiff") || (ext == "jpg" && g == "jpeg"),
        None => false,
    }
}

/// Writes `bytes` to `path` atomically (temporary file + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .map_err(|e| format!("cannot create the folder {} ({e})", parent.display()))?;
    }
    let tmp = temp_path(path);
    std::fs::write(&tmp, bytes).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        format!("cannot write {} ({e})", path.display())
    })?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        format!("cannot move the new file into {} ({e})", path.display())
    })
}

fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("output");
    path.with_file_name(format!(".{name}.rilievo-tmp-{}", std::process::id()))
}

/// Writes every output of `graph` found in `eval` into `dir`. Nothing is
/// written unless every output is available and every temporary file was
/// written; then all are renamed into place.
pub fn write_outputs(graph: &Graph, eval: &Evaluation, dir: &Path) -> Result<Vec<Written>, String> {
    let mut staged: Vec<(String, PathBuf, &rilievo_nodes::value::FileBlob)> = Vec::new();
    for (name, port) in &graph.outputs {
        match eval.value(graph, port) {
            Some(Value::File(blob)) => {
                if !same_extension(name, blob.extension) {
                    return Err(format!(
                        "output `{name}` receives a .{} file from `{port}`: name it with the \
                         .{} extension or change the node's format",
                        blob.extension, blob.extension
                    ));
                }
                staged.push((name.clone(), dir.join(name), blob));
            }
            _ => {
                return Err(format!(
                    "output `{name}` was not produced because node `{}` did not finish",
                    port.node
                ));
            }
        }
    }
    let mut temps: Vec<(PathBuf, PathBuf)> = Vec::new();
    let cleanup = |temps: &[(PathBuf, PathBuf)]| {
        for (t, _) in temps {
            let _ = std::fs::remove_file(t);
        }
    };
    for (_, path, blob) in &staged {
        if let Some(parent) = path.parent()
            && let Err(e) = std::fs::create_dir_all(parent)
        {
            cleanup(&temps);
            return Err(format!(
                "cannot create the folder {} ({e})",
                parent.display()
            ));
        }
        let tmp = temp_path(path);
        if let Err(e) = std::fs::write(&tmp, &blob.bytes) {
            let _ = std::fs::remove_file(&tmp);
            cleanup(&temps);
            return Err(format!("cannot write {} ({e})", path.display()));
        }
        temps.push((tmp, path.clone()));
    }
    for (tmp, path) in &temps {
        if let Err(e) = std::fs::rename(tmp, path) {
            cleanup(&temps);
            return Err(format!(
                "cannot move the new file into {} ({e})",
                path.display()
            ));
        }
    }
    Ok(staged
        .into_iter()
        .map(|(name, path, blob)| Written {
            name,
            path,
            bytes: blob.bytes.len() as u64,
            summary: blob.summary.clone(),
        })
        .collect())
}
