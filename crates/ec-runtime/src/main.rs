//! `ec`: the command-line entry point. One file per subcommand under `cli/`.
//!
//! Exit status: 0 success; 1 an error (one line on stderr); 2 bad arguments (one line);
//! 130 / 143 interrupted by SIGINT / SIGTERM (open recordings are finished first, see
//! `ec_rig::interrupt`); 141 stdout closed early (`ec … | head`), quietly.

mod cli;

use std::io::Write;
use std::process::ExitCode;

use clap::Parser;
use ec_rig::interrupt;

/// The panic `println!` raises when stdout is a closed pipe.
fn is_broken_pipe(message: &str) -> bool {
    message.starts_with("failed printing to std") && (message.contains("Broken pipe") || message.contains("os error 32"))
}

/// clap's message as one line: its first paragraph (e.g. the missing arguments), with any
/// "tip:" folded in.
fn one_line_usage_error(err: &clap::Error) -> String {
    let text = err.render().to_string();
    let mut paragraphs = text.split("\n\n").map(|p| p.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" "));
    let first = paragraphs.next().unwrap_or_default();
    let first = if first.starts_with("error:") { first } else { format!("error: {first}") };
    let tips: Vec<String> = paragraphs.filter(|p| p.starts_with("tip:")).collect();
    if tips.is_empty() {
        format!("{first} (see --help)")
    } else {
        format!("{first} ({}; see --help)", tips.join("; "))
    }
}

fn main() -> ExitCode {
    let args = match cli::Cli::try_parse() {
        Ok(args) => args,
        Err(err) => {
            use clap::error::ErrorKind;
            if matches!(err.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand) {
                err.exit();
            }
            let _ = writeln!(std::io::stderr(), "{}", one_line_usage_error(&err));
            return ExitCode::from(2);
        }
    };
    let filter = tracing_subscriber::EnvFilter::try_from_env("EC_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(if args.verbose { "debug" } else { "warn" }));
    use std::io::IsTerminal;
    let ansi = std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none();
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(ansi).init();

    interrupt::install();
    // `ec … | head`: println! panics on the closed pipe; leave quietly instead (141 = 128 + SIGPIPE).
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !info.payload_as_str().is_some_and(is_broken_pipe) {
            default_hook(info);
        }
    }));
    let result = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| cli::run(args))) {
        Ok(result) => result,
        Err(payload) => {
            let message = payload.downcast_ref::<String>().map(String::as_str).or_else(|| payload.downcast_ref::<&str>().copied());
            if message.is_some_and(is_broken_pipe) {
                return ExitCode::from(141);
            }
            std::panic::resume_unwind(payload);
        }
    };

    let mut stderr = std::io::stderr();
    match (result, interrupt::signal()) {
        (Ok(code), None) => code,
        (Ok(_), Some(signal)) => {
            let _ = writeln!(stderr, "error: interrupted by {}", interrupt::signal_name(signal));
            ExitCode::from(interrupt::exit_code().unwrap_or(130))
        }
        (Err(err), Some(signal)) => {
            let text = ec_runtime::error_line(&err);
            let _ = if text.contains("interrupted by") {
                writeln!(stderr, "error: {text}")
            } else {
                writeln!(stderr, "error: interrupted by {} ({text})", interrupt::signal_name(signal))
            };
            ExitCode::from(interrupt::exit_code().unwrap_or(130))
        }
        (Err(err), None) => {
            // One line, the whole cause chain: "error: context: cause".
            let _ = writeln!(stderr, "error: {}", ec_runtime::error_line(&err));
            if cli::args::is_usage(&err) {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
