//! The `rilievo` binary: everything happens in [`rilievo::cli::main`].

fn main() -> std::process::ExitCode {
    rilievo::cli::main()
}
