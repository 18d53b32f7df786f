use std::process::ExitCode;

use clap::Parser;

/// burn allocates a fresh buffer for nearly every tensor op; mimalloc serves those faster than
/// glibc's malloc (about +10% learner throughput, `cargo bench --bench learner`).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            // The GPU runtimes log each autotuned kernel and every adapter probe at info; a
            // user sees their warnings and errors unless RUST_LOG asks for more.
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info,cubecl_runtime=warn,cubecl_wgpu=warn,wgpu_core=warn,wgpu_hal=warn,naga=warn".into()),
        )
        // Standard error, clearing a person's status line before each log line.
        .with_writer(|| pact::person::status::LogWriter)
        // Colour only for a person at a terminal, and never under NO_COLOR (no-color.org).
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()) && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty()))
        .init();
    match pact::cli::run(pact::cli::Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) if error.is::<pact::commands::Interrupted>() => {
            eprintln!("{error:#}");
            ExitCode::from(pact::cli::EXIT_INTERRUPTED)
        }
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
