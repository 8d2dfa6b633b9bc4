//! `ec`: the command-line entry point. One file per subcommand under `cli/`.

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = cli::Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_env("EC_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(if args.verbose { "debug" } else { "warn" }));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
    match cli::run(args) {
        Ok(code) => code,
        Err(err) => {
            // One line, the whole cause chain: "error: context: cause".
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
