//! The `rilievo` binary: everything happens in [`rilievo::cli::main`].

/// mimalloc keeps freed large buffers for reuse: a node's output raster does
/// not page-fault anew on every evaluation (docs/DECISIONS.md).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    rilievo::cli::main()
}
