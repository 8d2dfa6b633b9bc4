//! Argument parsing shared by the subcommands: numbers, seeds, counts, durations, outputs.

/// Parses "a,b,c" into numbers, naming the option and the offending value on error.
pub fn parse_numbers(option: &str, text: &str) -> anyhow::Result<Vec<f64>> {
    text.split(',')
        .map(|part| {
            let part = part.trim();
            part.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| anyhow::anyhow!("{option}: '{part}' is not a number (expected comma-separated numbers, e.g. {option} 0.4,0,0.3)"))
        })
        .collect()
}

// Value parsers for numeric options. With `allow_negative_numbers = true` on the argument, a
// value like `-1` reaches them (instead of clap's "unexpected argument"), and the error names the
// option and the value: "invalid value '-1' for '--seed <SEED>': a seed is a whole number >= 0".

/// A seed: a whole number ≥ 0.
pub fn seed(text: &str) -> Result<u64, String> {
    text.trim().parse::<u64>().map_err(|_| "a seed is a whole number >= 0".to_string())
}

/// A mistake on the command line that only shows after parsing (a list of numbers, an unknown
/// scene): the binary exits 2 for it, as for clap's own errors, and 1 for every other error.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// `e` as a [`UsageError`], its whole cause chain in one line.
pub fn usage(e: anyhow::Error) -> anyhow::Error {
    UsageError(ec_runtime::error_line(&e)).into()
}

/// Whether `e` is a mistake in the arguments (exit 2).
pub fn is_usage(e: &anyhow::Error) -> bool {
    use ec_runtime::trials::TrialsError;
    e.chain().any(|c| {
        c.is::<UsageError>()
            || c.downcast_ref::<ec_rig::sidecar::SimError>().is_some_and(|s| s.is_bad_argument())
            || matches!(
                c.downcast_ref::<TrialsError>(),
                Some(TrialsError::NoTrials | TrialsError::NoWorkers | TrialsError::NoPolicies | TrialsError::UnknownScene { .. })
            )
    })
}

/// A positive count: a whole number ≥ 1.
pub fn positive_count(text: &str) -> Result<u64, String> {
    match text.trim().parse::<u64>() {
        Ok(v) if v >= 1 => Ok(v),
        _ => Err("expected a whole number >= 1".to_string()),
    }
}

/// A count: a whole number ≥ 0.
pub fn count(text: &str) -> Result<u64, String> {
    text.trim().parse::<u64>().map_err(|_| "expected a whole number >= 0".to_string())
}

/// Any finite number (no nan, no inf).
pub fn finite(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err("expected a finite number".to_string()),
        Err(_) => Err("not a number".to_string()),
    }
}

/// A positive number (finite, > 0).
pub fn positive(text: &str) -> Result<f64, String> {
    match finite(text) {
        Ok(v) if v > 0.0 => Ok(v),
        Ok(_) => Err("expected a number > 0".to_string()),
        Err(e) => Err(format!("{e} (expected a number > 0)")),
    }
}

/// A duration in seconds: finite and > 0.
pub fn positive_seconds(text: &str) -> Result<f64, String> {
    match finite(text) {
        Ok(v) if v > 0.0 => Ok(v),
        Ok(_) => Err("expected a positive number of seconds".to_string()),
        Err(e) => Err(format!("{e} (expected a positive number of seconds)")),
    }
}

/// Before writing `path`: refuse a directory, and an existing file unless `force`. The file is
/// not touched here: the writer replaces it by renaming a finished new one onto it, so a command
/// that fails or is interrupted leaves the old file as it was.
pub fn check_output(option: &str, path: &std::path::Path, force: bool) -> anyhow::Result<()> {
    match std::fs::symlink_metadata(path) {
        Err(_) => Ok(()),
        Ok(meta) if meta.is_dir() => anyhow::bail!("{option}: {} is a directory", path.display()),
        Ok(_) if !force => anyhow::bail!("{option}: {} exists; pass --force to overwrite it", path.display()),
        Ok(_) => Ok(()),
    }
}

/// Prints a command's summary: as JSON with `--json` (one object, for scripts), else the lines
/// `text` prints for people.
pub fn print_summary<T: serde::Serialize>(json: bool, summary: &T, text: impl FnOnce(&T)) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(summary)?);
    } else {
        text(summary);
    }
    Ok(())
}
