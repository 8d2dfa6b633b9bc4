//! iceoryx2 services of one session, named under a prefix unique to this runtime instance.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

pub use crate::messages::service_name;
use crate::messages::{channel, CameraFrame, Detections, JointCommand, PrivilegedState, RobotState, SceneCommand};

pub type CommandPublisher = Publisher<ipc::Service, JointCommand, ()>;
pub type StateSubscriber = Subscriber<ipc::Service, RobotState, ()>;
pub type FrameSubscriber = Subscriber<ipc::Service, CameraFrame, ()>;
pub type FrameSample = Sample<ipc::Service, CameraFrame, ()>;
pub type PrivilegedSubscriber = Subscriber<ipc::Service, PrivilegedState, ()>;

#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("iceoryx2: {what}: {detail}")]
    Iceoryx { what: &'static str, detail: String },
    #[error("doorbell (shared wake-up page): {0}")]
    Doorbell(#[from] std::io::Error),
}

fn iox<E: core::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> IpcError {
    move |e| IpcError::Iceoryx { what, detail: format!("{e:?}") }
}

/// A prefix no other session on this machine uses: `ec/<pid>-<session number>-<nanoseconds>`.
pub fn unique_prefix() -> String {
    // The clock alone is not enough: two workers starting their sidecars at once read the same
    // time where the clock is coarse, and then talk to each other's sidecar. The counter is.
    static SESSIONS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = SESSIONS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or_default();
    format!("ec/{}-{n}-{:x}", std::process::id(), nanos & 0xffff_ffff_ffff)
}

/// The runtime's ports. Created before the sidecar starts, so its first state cannot be missed.
pub struct Ports {
    pub prefix: String,
    pub commands: CommandPublisher,
    pub states: StateSubscriber,
    pub frames: FrameSubscriber,
    pub scene: Publisher<ipc::Service, SceneCommand, ()>,
    /// Simulator truth, kept apart from the robot state (see `PrivilegedState`).
    pub privileged: PrivilegedSubscriber,
    /// The detector's answers to detect requests.
    pub detections: Subscriber<ipc::Service, Detections, ()>,
    /// Wake-ups in both directions; the sidecar inherits it (`--doorbell-fd`).
    pub bell: Doorbell,
    // Declared last: ports must drop before their node.
    _node: Node<ipc::Service>,
}

/// The services of one session as one side sees them: the node its ports hang on, the prefix.
pub struct Session<'a> {
    pub node: &'a Node<ipc::Service>,
    pub prefix: &'a str,
}

/// What travels on a channel.
pub trait Message: core::fmt::Debug + ZeroCopySend + 'static {}

impl<T: core::fmt::Debug + ZeroCopySend + 'static> Message for T {}

type PortFactory<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
pub type Sender<T> = Publisher<ipc::Service, T, ()>;
pub type Receiver<T> = Subscriber<ipc::Service, T, ()>;

impl Session<'_> {
    /// The publish-subscribe service `<prefix>/<channel>` carrying `T`, opened or created; the
    /// creator's `buffer` sets how many samples each subscriber queues.
    fn service<T: Message>(&self, channel: &str, buffer: Option<usize>) -> Result<PortFactory<T>, IpcError> {
        let name: ServiceName = service_name(self.prefix, channel).as_str().try_into().map_err(iox("service name"))?;
        let builder = self.node.service_builder(&name).publish_subscribe::<T>();
        let builder = match buffer {
            Some(n) => builder.subscriber_max_buffer_size(n),
            None => builder,
        };
        builder.open_or_create().map_err(iox("open service"))
    }

    pub fn publisher<T: Message>(&self, channel: &str, buffer: Option<usize>) -> Result<Sender<T>, IpcError> {
        self.service::<T>(channel, buffer)?.publisher_builder().create().map_err(iox("create publisher"))
    }

    pub fn subscriber<T: Message>(&self, channel: &str, buffer: Option<usize>) -> Result<Receiver<T>, IpcError> {
        self.service::<T>(channel, buffer)?.subscriber_builder().create().map_err(iox("create subscriber"))
    }
}

impl Ports {
    pub fn create(prefix: &str) -> Result<Self, IpcError> {
        set_log_level(LogLevel::Error);
        let node = NodeBuilder::new().create::<ipc::Service>().map_err(iox("create node"))?;
        // Stale shared memory of crashed runs (dead nodes) is removed before we add our own.
        let _ = node.try_cleanup_dead_nodes();
        let session = Session { node: &node, prefix };
        let commands = session.publisher::<JointCommand>(channel::COMMAND, Some(4))?;
        let states = session.subscriber::<RobotState>(channel::STATE, Some(4))?;
        let frames = session.subscriber::<CameraFrame>(channel::CAMERA, Some(2))?;
        let scene = session.publisher::<SceneCommand>(channel::SCENE, Some(8))?;
        let privileged = session.subscriber::<PrivilegedState>(channel::PRIVILEGED, Some(2))?;
        let detections = session.subscriber::<Detections>(channel::DETECTIONS, Some(2))?;
        Ok(Self { prefix: prefix.to_string(), commands, states, frames, scene, privileged, detections, bell: Doorbell::create()?, _node: node })
    }

    /// Sends a command and wakes the sidecar if it sleeps.
    pub fn send(&self, command: JointCommand) -> Result<(), IpcError> {
        self.commands.send_copy(command).map_err(iox("send command"))?;
        self.bell.ring(Side::Sidecar);
        Ok(())
    }

    pub fn try_state(&self) -> Result<Option<RobotState>, IpcError> {
        Ok(self.states.receive().map_err(iox("receive state"))?.map(|s| *s))
    }

    /// Waits up to `slice` for the state answering `seq` (older states are dropped): spins for
    /// `spin`, then sleeps on the doorbell. `Ok(None)` when the slice passed without it.
    pub fn wait_state(&self, seq: u64, spin: std::time::Duration, slice: std::time::Duration) -> Result<Option<RobotState>, IpcError> {
        self.bell.wait(Side::Runtime, spin, slice, || {
            while let Some(state) = self.try_state()? {
                if state.seq == seq {
                    return Ok(Some(state));
                }
            }
            Ok(None)
        })
    }

    /// The newest privileged state waiting, if any.
    pub fn latest_privileged(&self) -> Result<Option<PrivilegedState>, IpcError> {
        let mut latest = None;
        while let Some(sample) = self.privileged.receive().map_err(iox("receive privileged"))? {
            latest = Some(*sample);
        }
        Ok(latest)
    }

    /// The newest detections waiting, if any.
    pub fn latest_detections(&self) -> Result<Option<Detections>, IpcError> {
        let mut latest = None;
        while let Some(sample) = self.detections.receive().map_err(iox("receive detections"))? {
            latest = Some(*sample);
        }
        Ok(latest)
    }

    /// Drops every frame, truth and detections waiting (a new scene starts with none).
    pub fn drain(&self) -> Result<(), IpcError> {
        self.latest_frame()?;
        self.latest_privileged()?;
        self.latest_detections()?;
        Ok(())
    }

    /// The newest camera frame waiting, if any (older ones are dropped).
    pub fn latest_frame(&self) -> Result<Option<FrameSample>, IpcError> {
        let mut latest = None;
        while let Some(sample) = self.frames.receive().map_err(iox("receive frame"))? {
            latest = Some(sample);
        }
        Ok(latest)
    }
}

/// Which side of the lockstep loop waits on a [`Doorbell`] word.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The runtime, waiting for a state (the sidecar rings it after publishing one).
    Runtime = 0,
    /// The sidecar, waiting for a command (the runtime rings it after sending one).
    Sidecar = 1,
}

/// Byte offset of each side's futex word in the doorbell page (one cache line apart).
pub const DOORBELL_OFFSETS: [usize; 2] = [0, 64];
/// Byte offset of each side's CPU hint: 1 + the CPU it last started waiting on, 0 = unknown.
pub const DOORBELL_CPU_OFFSETS: [usize; 2] = [128, 192];
const DOORBELL_BYTES: usize = 4096;
/// How long a waiter that shares its CPU with the other side yields to it before sleeping.
const YIELD_HANDOFF: std::time::Duration = std::time::Duration::from_millis(2);

/// Spin briefly, then block (DESIGN §9): wake-ups between the runtime and its sidecar.
///
/// One shared page (a memfd the sidecar inherits) holds one futex word per waiting side. A waiter
/// polls its iceoryx2 subscriber for `spin`, then sets its word to 1, polls once more and sleeps in
/// `futex_wait`; the other side, after publishing, clears a set word and wakes it. While the loop
/// runs at full speed nobody sleeps and ringing costs one fence and one load; on a loaded machine
/// a waiter gives its core away instead of spinning on it. Every sleep is bounded (the caller's
/// slice), so a lost wake-up costs latency, never a hang.
///
/// Spinning only helps while the other side runs on another core. Each side notes the CPU it
/// waits on; a waiter that finds the other side last waited on its own CPU (the scheduler put both
/// on one core, as when other processes hold the rest) sleeps at once: the other side cannot
/// answer before it gets the core, and two spinners taking turns cost 2 × `spin` per round trip.
pub struct Doorbell {
    page: *mut u8,
    fd: std::os::fd::OwnedFd,
}

// SAFETY: the page is only accessed through atomics.
unsafe impl Send for Doorbell {}
unsafe impl Sync for Doorbell {}

impl Doorbell {
    /// A new page (the runtime side). Its fd is close-on-exec: pass it with [`Doorbell::inherit`].
    pub fn create() -> std::io::Result<Self> {
        use std::os::fd::FromRawFd;
        // SAFETY: plain syscalls; the fd is owned from here on.
        let fd = unsafe { libc::memfd_create(c"ec-doorbell".as_ptr(), libc::MFD_CLOEXEC) };
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let fd = unsafe { std::os::fd::OwnedFd::from_raw_fd(fd) };
        std::fs::File::from(fd.try_clone()?).set_len(DOORBELL_BYTES as u64)?;
        Self::map(fd)
    }

    /// Maps the page behind an inherited fd (the sidecar side); takes ownership of `fd`.
    pub fn from_fd(fd: i32) -> std::io::Result<Self> {
        use std::os::fd::FromRawFd;
        // SAFETY: fstat on a caller-given fd; ownership is taken only if it is a file of the
        // right size.
        let mut st: libc::stat = unsafe { std::mem::zeroed() };
        if fd < 0 || unsafe { libc::fstat(fd, &mut st) } != 0 {
            return Err(std::io::Error::other(format!("doorbell fd {fd} is not open")));
        }
        if (st.st_size as usize) < DOORBELL_BYTES {
            return Err(std::io::Error::other(format!("doorbell fd {fd} has {} bytes, expected {DOORBELL_BYTES}", st.st_size)));
        }
        Self::map(unsafe { std::os::fd::OwnedFd::from_raw_fd(fd) })
    }

    fn map(fd: std::os::fd::OwnedFd) -> std::io::Result<Self> {
        use std::os::fd::AsRawFd;
        // SAFETY: a shared mapping of a file we hold open; unmapped in Drop.
        let page = unsafe { libc::mmap(std::ptr::null_mut(), DOORBELL_BYTES, libc::PROT_READ | libc::PROT_WRITE, libc::MAP_SHARED, fd.as_raw_fd(), 0) };
        if page == libc::MAP_FAILED {
            return Err(std::io::Error::last_os_error());
        }
        Ok(Self { page: page as *mut u8, fd })
    }

    /// The fd number, for the sidecar's `--doorbell-fd`.
    pub fn raw_fd(&self) -> i32 {
        use std::os::fd::AsRawFd;
        self.fd.as_raw_fd()
    }

    /// Lets a child started by `command` inherit the page under the same fd number.
    pub fn inherit(&self, command: &mut std::process::Command) {
        use std::os::unix::process::CommandExt;
        let fd = self.raw_fd();
        // SAFETY: fcntl is async-signal-safe; it only clears close-on-exec in the forked child.
        unsafe {
            command.pre_exec(move || {
                if libc::fcntl(fd, libc::F_SETFD, 0) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }

    fn word(&self, side: Side) -> &std::sync::atomic::AtomicU32 {
        self.at(DOORBELL_OFFSETS[side as usize])
    }

    fn cpu_hint(&self, side: Side) -> &std::sync::atomic::AtomicU32 {
        self.at(DOORBELL_CPU_OFFSETS[side as usize])
    }

    fn at(&self, offset: usize) -> &std::sync::atomic::AtomicU32 {
        // SAFETY: the offsets are aligned and inside the mapped page, which lives as long as self.
        unsafe { &*(self.page.add(offset) as *const std::sync::atomic::AtomicU32) }
    }

    /// Wakes `side` if it sleeps. Call after publishing what it waits for.
    #[inline]
    pub fn ring(&self, side: Side) {
        use std::sync::atomic::{fence, Ordering};
        // Pairs with the fence in `wait`: either we see its word set, or it sees our sample.
        fence(Ordering::SeqCst);
        let word = self.word(side);
        if word.load(Ordering::Relaxed) != 0 && word.swap(0, Ordering::SeqCst) != 0 {
            // SAFETY: FUTEX_WAKE on a word of our shared page (not FUTEX_PRIVATE: other process).
            unsafe {
                libc::syscall(libc::SYS_futex, word.as_ptr(), libc::FUTEX_WAKE, 1, std::ptr::null::<libc::timespec>(), 0usize, 0u32);
            }
        }
    }

    /// Polls `poll` for `spin`, then sleeps until rung, polling after every wake-up, for at most
    /// `slice` in all. `Ok(None)`: nothing arrived within the slice, or a signal interrupted the
    /// sleep (the caller checks liveness and signals, then waits again).
    pub fn wait<T, E>(
        &self,
        side: Side,
        spin: std::time::Duration,
        slice: std::time::Duration,
        mut poll: impl FnMut() -> Result<Option<T>, E>,
    ) -> Result<Option<T>, E> {
        use std::sync::atomic::{fence, Ordering};
        let start = std::time::Instant::now();
        // SAFETY: no preconditions (vDSO).
        let cpu = unsafe { libc::sched_getcpu() }.wrapping_add(1) as u32;
        self.cpu_hint(side).store(cpu, Ordering::Relaxed);
        let other = if side == Side::Runtime { Side::Sidecar } else { Side::Runtime };
        let same_cpu = cpu != 0 && self.cpu_hint(other).load(Ordering::Relaxed) == cpu;
        if same_cpu && crate::cpu::current_thread_is_pinned() {
            // Both sides on one CPU (pinned workers, crate::cpu): hand it over with sched_yield,
            // cheaper than a futex wake-up and sleep per step; sleep only on a long wait.
            while start.elapsed() < YIELD_HANDOFF {
                if let Some(x) = poll()? {
                    return Ok(Some(x));
                }
                // SAFETY: no preconditions.
                unsafe { libc::sched_yield() };
            }
        }
        let spin = if same_cpu { std::time::Duration::ZERO } else { spin };
        let mut polls: u32 = 0;
        loop {
            if let Some(x) = poll()? {
                return Ok(Some(x));
            }
            polls = polls.wrapping_add(1);
            if polls.is_multiple_of(16) && start.elapsed() >= spin {
                break;
            }
            std::hint::spin_loop();
        }
        let word = self.word(side);
        loop {
            word.store(1, Ordering::SeqCst);
            fence(Ordering::SeqCst);
            if let Some(x) = poll()? {
                word.store(0, Ordering::Relaxed);
                return Ok(Some(x));
            }
            let left = slice.saturating_sub(start.elapsed());
            if left.is_zero() {
                word.store(0, Ordering::Relaxed);
                return Ok(None);
            }
            let timeout = libc::timespec { tv_sec: left.as_secs() as libc::time_t, tv_nsec: left.subsec_nanos() as libc::c_long };
            // SAFETY: FUTEX_WAIT on our shared word while it holds 1, with a relative timeout.
            let rc = unsafe { libc::syscall(libc::SYS_futex, word.as_ptr(), libc::FUTEX_WAIT, 1, &timeout, 0usize, 0u32) };
            if rc != 0 && std::io::Error::last_os_error().raw_os_error() == Some(libc::EINTR) {
                word.store(0, Ordering::Relaxed);
                return poll();
            }
        }
    }
}

impl Drop for Doorbell {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, no longer referenced.
        unsafe {
            libc::munmap(self.page as *mut libc::c_void, DOORBELL_BYTES);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    use std::time::{Duration, Instant};

    #[test]
    fn a_ring_wakes_a_sleeping_waiter_long_before_its_slice_ends() {
        let bell = Arc::new(Doorbell::create().unwrap());
        let ready = Arc::new(AtomicBool::new(false));
        let waiter = {
            let (bell, ready) = (Arc::clone(&bell), Arc::clone(&ready));
            std::thread::spawn(move || {
                let t = Instant::now();
                let got =
                    bell.wait(Side::Runtime, Duration::from_micros(20), Duration::from_secs(5), || Ok::<_, ()>(ready.load(Ordering::SeqCst).then_some(())));
                (got, t.elapsed())
            })
        };
        std::thread::sleep(Duration::from_millis(50)); // the waiter is asleep by now
        ready.store(true, Ordering::SeqCst);
        bell.ring(Side::Runtime);
        let (got, waited) = waiter.join().unwrap();
        assert_eq!(got, Ok(Some(())));
        assert!(waited < Duration::from_millis(1000), "woke after {waited:?}");
    }

    #[test]
    fn a_wait_without_a_ring_ends_with_its_slice_and_the_page_is_shared_through_its_fd() {
        let bell = Doorbell::create().unwrap();
        let t = Instant::now();
        let got = bell.wait(Side::Sidecar, Duration::from_micros(20), Duration::from_millis(30), || Ok::<Option<()>, ()>(None));
        assert_eq!(got, Ok(None));
        assert!(t.elapsed() >= Duration::from_millis(30));
        // A second mapping of the same fd (as the sidecar maps it) sees the same words.
        let fd = unsafe { libc::dup(bell.raw_fd()) };
        let other = Doorbell::from_fd(fd).unwrap();
        other.word(Side::Sidecar).store(7, std::sync::atomic::Ordering::SeqCst);
        assert_eq!(bell.word(Side::Sidecar).load(std::sync::atomic::Ordering::SeqCst), 7);
        assert!(Doorbell::from_fd(-1).is_err());
    }
}
