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

impl Ports {
    pub fn create(prefix: &str) -> Result<Self, IpcError> {
        set_log_level(LogLevel::Error);
        let node = NodeBuilder::new().create::<ipc::Service>().map_err(iox("create node"))?;
        // Stale shared memory of crashed runs (dead nodes) is removed before we add our own.
        let _ = node.try_cleanup_dead_nodes();
        let name = |channel: &str| -> Result<ServiceName, IpcError> {
            service_name(prefix, channel).as_str().try_into().map_err(iox("service name"))
        };
        let commands = node
            .service_builder(&name("command")?)
            .publish_subscribe::<JointCommand>()
            .subscriber_max_buffer_size(4)
            .open_or_create()
            .map_err(iox("command service"))?
            .publisher_builder()
            .create()
            .map_err(iox("command publisher"))?;
        let states = node
            .service_builder(&name("state")?)
            .publish_subscribe::<RobotState>()
            .subscriber_max_buffer_size(4)
            .open_or_create()
            .map_err(iox("state service"))?
            .subscriber_builder()
            .create()
            .map_err(iox("state subscriber"))?;
        let frames = node
            .service_builder(&name("camera")?)
            .publish_subscribe::<CameraFrame>()
            .subscriber_max_buffer_size(2)
            .open_or_create()
            .map_err(iox("camera service"))?
            .subscriber_builder()
            .create()
            .map_err(iox("camera subscriber"))?;
        let privileged = node
            .service_builder(&name("privileged")?)
            .publish_subscribe::<PrivilegedState>()
            .subscriber_max_buffer_size(2)
            .open_or_create()
            .map_err(iox("privileged service"))?
            .subscriber_builder()
            .create()
            .map_err(iox("privileged subscriber"))?;
        let scene = node
            .service_builder(&name("scene")?)
            .publish_subscribe::<SceneCommand>()
            .subscriber_max_buffer_size(8)
            .open_or_create()
            .map_err(iox("scene service"))?
            .publisher_builder()
            .create()
            .map_err(iox("scene publisher"))?;
        Ok(Self { prefix: prefix.to_string(), commands, states, frames, scene, privileged, _node: node })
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
