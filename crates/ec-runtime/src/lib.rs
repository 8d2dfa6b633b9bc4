//! ec-runtime: the `ec` binary's library. Message types and iceoryx2 services, the sidecar's
//! lifecycle and the [`ec_control::Plant`] over IPC, MCAP recording, sessions and benchmarks.
//! Algorithms live in ec-control and ec-augment; this crate wires them to processes and files.

pub mod augment;
pub mod bench;
pub mod demo;
pub mod model_card;
pub mod plot;
pub mod reproduce;
pub mod trials;

/// An error and its causes on one line, "context: cause: …", each cause once: an error type that
/// names its source in its own message (`cannot read X: {source}`) would otherwise print the OS
/// error twice.
pub fn error_line(error: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in error.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_cause_already_in_the_message_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file or directory (os error 2)");
        #[derive(Debug, thiserror::Error)]
        #[error("cannot read x.mcap: {source}")]
        struct Read {
            source: std::io::Error,
        }
        let e = anyhow::Error::new(Read { source: io }).context("--demo");
        assert_eq!(super::error_line(&e), "--demo: cannot read x.mcap: No such file or directory (os error 2)");
    }
}
