//! Ctrl-C and SIGTERM, process-wide: finish what is open, then leave with 130 / 143.
//!
//! The `ec` binary calls [`install`] once. From then on SIGINT and SIGTERM end the process at
//! once (exit status 128 + signal, as the default action would) — unless some code holds a
//! [`DeferGuard`] from [`defer`]: then the first signal only sets a flag that long loops poll
//! with [`requested`] / [`check`], so they can finish their files and return; a second signal
//! ends the process at once. An open [`crate::recorder::Recorder`] holds such a guard, and
//! refuses further writes once the flag is set (its writes return `RecordError::Interrupted`),
//! so a recording session ends at its next tick with a finished file.
//!
//! ```no_run
//! let _guard = ec_rig::interrupt::defer();
//! for trial in 0..50 {
//!     if ec_rig::interrupt::requested() {
//!         break; // leave what finished readable
//!     }
//!     // ... run trial ...
//! }
//! // main() exits with ec_rig::interrupt::exit_code() (130 / 143) if interrupted.
//! ```
//!
//! In a Python process nothing is installed (Python owns SIGINT); the module's `run_session`
//! polls Python's signals and calls [`request`] on a KeyboardInterrupt, then [`clear`].

use std::sync::atomic::{AtomicI32, AtomicUsize, Ordering};
use std::sync::Once;

pub use libc::{SIGINT, SIGTERM};

/// The first signal received (0: none).
static SIGNAL: AtomicI32 = AtomicI32::new(0);
/// Live [`DeferGuard`]s.
static DEFERRALS: AtomicUsize = AtomicUsize::new(0);
static INSTALL: Once = Once::new();

/// The interruption, as an error for `?` in loops that poll [`check`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("interrupted by {}", signal_name(*.0))]
pub struct Interrupted(pub i32);

extern "C" fn on_signal(signal: libc::c_int) {
    // Only async-signal-safe work here: atomics and _exit.
    let first = SIGNAL.compare_exchange(0, signal, Ordering::SeqCst, Ordering::SeqCst).is_ok();
    if !first || DEFERRALS.load(Ordering::SeqCst) == 0 {
        unsafe { libc::_exit(128 + signal) };
    }
}

/// Installs the SIGINT/SIGTERM handlers (once; later calls do nothing). For binaries only: a
/// library or a Python extension must not take the signals from its host.
pub fn install() {
    INSTALL.call_once(|| unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
        action.sa_flags = libc::SA_RESTART;
        libc::sigemptyset(&mut action.sa_mask);
        for signal in [SIGINT, SIGTERM] {
            libc::sigaction(signal, &action, std::ptr::null_mut());
        }
    });
}

/// While a guard lives, SIGINT/SIGTERM set the flag instead of ending the process.
#[must_use = "the deferral ends when the guard is dropped"]
#[derive(Debug)]
pub struct DeferGuard(());

impl Drop for DeferGuard {
    fn drop(&mut self) {
        DEFERRALS.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Defers SIGINT/SIGTERM to the flag until the guard is dropped (nestable).
pub fn defer() -> DeferGuard {
    DEFERRALS.fetch_add(1, Ordering::SeqCst);
    DeferGuard(())
}

/// Whether SIGINT/SIGTERM arrived (or [`request`] was called).
pub fn requested() -> bool {
    SIGNAL.load(Ordering::SeqCst) != 0
}

/// The signal that arrived first, if any.
pub fn signal() -> Option<i32> {
    Some(SIGNAL.load(Ordering::SeqCst)).filter(|&s| s != 0)
}

/// `Err(Interrupted)` once a signal arrived: `interrupt::check()?` in a loop.
pub fn check() -> Result<(), Interrupted> {
    signal().map_or(Ok(()), |s| Err(Interrupted(s)))
}

/// The conventional exit status after an interruption: 128 + signal (130 SIGINT, 143 SIGTERM).
pub fn exit_code() -> Option<u8> {
    signal().map(|s| (128 + s).clamp(0, 255) as u8)
}

/// Sets the flag as if `signal` had arrived (the Python module does this on KeyboardInterrupt).
pub fn request(signal: i32) {
    let _ = SIGNAL.compare_exchange(0, signal, Ordering::SeqCst, Ordering::SeqCst);
}

/// Clears the flag (after an interruption was handled, so the next session runs).
pub fn clear() {
    SIGNAL.store(0, Ordering::SeqCst);
}

pub fn signal_name(signal: i32) -> &'static str {
    match signal {
        SIGINT => "SIGINT",
        SIGTERM => "SIGTERM",
        libc::SIGHUP => "SIGHUP",
        _ => "a signal",
    }
}
