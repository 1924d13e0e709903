//! Log set-up shared by every VCA-rs binary that joins the bus.

/// Installs a `tracing` subscriber writing to stderr (stdout stays free for figures), filtered
/// by `RUST_LOG` when set, else `info` with zenoh's own logs at `warn`.
pub fn init() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
}
