//! iceoryx2 services of one session, named under a prefix unique to this runtime instance.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

use crate::messages::{CameraFrame, JointCommand, PrivilegedState, RobotState, SceneCommand};

pub type CommandPublisher = Publisher<ipc::Service, JointCommand, ()>;
pub type StateSubscriber = Subscriber<ipc::Service, RobotState, ()>;
pub type FrameSubscriber = Subscriber<ipc::Service, CameraFrame, ()>;
pub type FrameSample = Sample<ipc::Service, CameraFrame, ()>;
pub type PrivilegedSubscriber = Subscriber<ipc::Service, PrivilegedState, ()>;

#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("iceoryx2: {what}: {detail}")]
    Iceoryx { what: &'static str, detail: String },
}

fn iox<E: core::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> IpcError {
    move |e| IpcError::Iceoryx { what, detail: format!("{e:?}") }
}

/// Service names of one session (must match `service_names()` in `messages.py`).
pub fn service_name(prefix: &str, channel: &str) -> String {
    format!("{prefix}/{channel}")
}

/// A prefix no other run on this machine uses: `ec/<pid>-<nanoseconds>`.
pub fn unique_prefix() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or_default();
    format!("ec/{}-{:x}", std::process::id(), nanos & 0xffff_ffff_ffff)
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
    // Declared last: ports must drop before their node.
    _node: Node<ipc::Service>,
}

/// The publish-subscribe service `<prefix>/<channel>` carrying `T`, opened or created; the
/// creator's `buffer` sets how many samples each subscriber queues.
fn service<T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    prefix: &str,
    channel: &str,
    buffer: Option<usize>,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>, IpcError> {
    let name: ServiceName = service_name(prefix, channel).as_str().try_into().map_err(iox("service name"))?;
    let builder = node.service_builder(&name).publish_subscribe::<T>();
    let builder = match buffer {
        Some(n) => builder.subscriber_max_buffer_size(n),
        None => builder,
    };
    builder.open_or_create().map_err(iox("open service"))
}

/// A publisher on `<prefix>/<channel>`.
pub fn publisher<T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    prefix: &str,
    channel: &str,
    buffer: Option<usize>,
) -> Result<Publisher<ipc::Service, T, ()>, IpcError> {
    service::<T>(node, prefix, channel, buffer)?.publisher_builder().create().map_err(iox("create publisher"))
}

/// A subscriber on `<prefix>/<channel>`.
pub fn subscriber<T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    prefix: &str,
    channel: &str,
    buffer: Option<usize>,
) -> Result<Subscriber<ipc::Service, T, ()>, IpcError> {
    service::<T>(node, prefix, channel, buffer)?.subscriber_builder().create().map_err(iox("create subscriber"))
}

impl Ports {
    pub fn create(prefix: &str) -> Result<Self, IpcError> {
        set_log_level(LogLevel::Error);
        let node = NodeBuilder::new().create::<ipc::Service>().map_err(iox("create node"))?;
        // Stale shared memory of crashed runs (dead nodes) is removed before we add our own.
        let _ = node.try_cleanup_dead_nodes();
        Ok(Self {
            prefix: prefix.to_string(),
            commands: publisher::<JointCommand>(&node, prefix, "command", Some(4))?,
            states: subscriber::<RobotState>(&node, prefix, "state", Some(4))?,
            frames: subscriber::<CameraFrame>(&node, prefix, "camera", Some(2))?,
            scene: publisher::<SceneCommand>(&node, prefix, "scene", Some(8))?,
            privileged: subscriber::<PrivilegedState>(&node, prefix, "privileged", Some(2))?,
            _node: node,
        })
    }

    pub fn send(&self, command: JointCommand) -> Result<(), IpcError> {
        self.commands.send_copy(command).map_err(iox("send command"))?;
        Ok(())
    }

    pub fn try_state(&self) -> Result<Option<RobotState>, IpcError> {
        Ok(self.states.receive().map_err(iox("receive state"))?.map(|s| *s))
    }

    /// The newest privileged state waiting, if any.
    pub fn latest_privileged(&self) -> Result<Option<PrivilegedState>, IpcError> {
        let mut latest = None;
        while let Some(sample) = self.privileged.receive().map_err(iox("receive privileged"))? {
            latest = Some(*sample);
        }
        Ok(latest)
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
