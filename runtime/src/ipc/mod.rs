//! Zero-copy IPC over iceoryx2: the `excavator/plan`, `excavator/state` and
//! `excavator/status` services the onboard process publishes, and the
//! `excavator/command` service it listens to for operator commands.
//!
//! Every topic is an iceoryx2 publish-subscribe service carrying one
//! fixed-size `#[repr(C)]` payload ([`PlanPayload`], [`StatePayload`],
//! [`StatusPayload`], [`CommandPayload`]) plus an event service of the same name whose
//! notifications wake subscribers. Payload type names (`excavator::PlanPayload`,
//! ...) are set with `#[type_name]`, so any iceoryx2 client (C, C++, Python
//! ctypes) that declares the same layout and name connects; see README.md here
//! for the layouts and tools/monitor/monitor.py for a Python client.
//!
//! ```text
//! let ipc = Ipc::open("excavator")?;
//! let plans = ipc.plan_publisher()?;
//! plans.publish(&PlanPayload::default())?;
//! let sub = ipc.plan_subscriber()?;
//! if let Some(plan) = sub.receive()? {
//!     println!("plan {} skipped {}", plan.sequence, sub.skipped());
//! }
//! ```

// The `ipc` benchmark includes this module by path and uses part of it.
#![allow(dead_code, unused_imports)]

mod command;
mod error;
mod names;
mod plan;
mod port;
mod state;
mod status;
#[cfg(test)]
mod tests;

use core::fmt::Debug;
use core::time::Duration;

use iceoryx2::prelude::*;

pub use command::{operator, CommandPayload};
pub use error::IpcError;
pub use names::ServiceNames;
pub use plan::{
    mode, status as plan_status, PlanPayload, MAX_INTERVALS, MAX_KEYPOINTS, MAX_PATH_SAMPLES,
};
pub use port::{Publisher, Received, Subscriber};
pub use state::{supervisor, StatePayload};
pub use status::{e2e, jitter_bin, StatusPayload, E2E_COUNTERS, E2E_STREAMS, JITTER_BINS};

/// Default service-name prefix.
pub const DEFAULT_PREFIX: &str = "excavator";

/// Samples a subscriber buffers before the oldest is overwritten.
pub const SUBSCRIBER_BUFFER: usize = 16;
/// Samples a subscriber may hold at once: two while [`Subscriber::receive`]
/// drains the buffer, plus two the caller keeps.
pub const MAX_BORROWED: usize = 4;
/// Samples a late subscriber receives on connecting (the newest ones).
pub const HISTORY: usize = 1;

/// A payload that travels on one of the services.
pub trait Topic: Debug + Copy + ZeroCopySend + 'static {
    /// Samples a late subscriber receives on connecting.
    const HISTORY: usize = HISTORY;
    /// This topic's service name in `names`.
    fn service(names: &ServiceNames) -> &str;
    /// The publisher's sequence number stored in the payload.
    fn sequence(&self) -> u64;
}

/// One process's iceoryx2 node and the service names it uses. Open it once
/// and make every publisher and subscriber from it; ports are not `Send`,
/// so each thread opens its own `Ipc`.
#[derive(Debug)]
pub struct Ipc {
    node: Node<ipc::Service>,
    names: ServiceNames,
    dead_nodes_cleaned: u64,
}

/// iceoryx2's root directory (`/tmp/iceoryx2/` by default) if it exists
/// and this process may not list it: iceoryx2 creates it, and every file
/// under it and in `/dev/shm`, for its creator alone, so a second user's
/// node fails with an `InternalError` that does not say why.
fn denied_root() -> Option<String> {
    let root = iceoryx2::config::Config::global_config()
        .global
        .root_path()
        .to_string();
    match std::fs::read_dir(&root) {
        Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => Some(root),
        _ => None,
    }
}

impl Ipc {
    /// Opens a node using `<prefix>/plan`, `<prefix>/state`, `<prefix>/status`.
    pub fn open(prefix: &str) -> Result<Self, IpcError> {
        Self::with_names(ServiceNames::with_prefix(prefix))
    }

    /// Opens a node using explicit service names. Resources left behind by
    /// dead processes (a killed run) are cleaned up first so they cannot
    /// block the services.
    pub fn with_names(names: ServiceNames) -> Result<Self, IpcError> {
        // iceoryx2 warns on every start that no config file exists (its
        // defaults are what we use): errors only, unless IOX2_LOG_LEVEL
        // says otherwise.
        static QUIET: std::sync::Once = std::sync::Once::new();
        QUIET.call_once(|| {
            iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
        });
        let node_name = format!("excavator-{}", std::process::id());
        let name = NodeName::new(&node_name).map_err(|source| IpcError::InvalidName {
            name: node_name.clone(),
            source,
        })?;
        let node = NodeBuilder::new()
            .name(&name)
            .create::<ipc::Service>()
            .map_err(|source| IpcError::Node {
                service: node_name,
                source,
                denied_root: denied_root(),
            })?;
        let cleaned = node.try_cleanup_dead_nodes();
        Ok(Self {
            node,
            names,
            dead_nodes_cleaned: cleaned.cleanups,
        })
    }

    /// The service names in use.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// Dead nodes whose stale resources were removed when this node opened.
    pub fn dead_nodes_cleaned(&self) -> u64 {
        self.dead_nodes_cleaned
    }

    /// Publisher of [`PlanPayload`]s.
    pub fn plan_publisher(&self) -> Result<Publisher<PlanPayload>, IpcError> {
        self.publisher()
    }

    /// Publisher of [`StatePayload`]s.
    pub fn state_publisher(&self) -> Result<Publisher<StatePayload>, IpcError> {
        self.publisher()
    }

    /// Publisher of [`StatusPayload`]s.
    pub fn status_publisher(&self) -> Result<Publisher<StatusPayload>, IpcError> {
        self.publisher()
    }

    /// Subscriber of [`PlanPayload`]s.
    pub fn plan_subscriber(&self) -> Result<Subscriber<PlanPayload>, IpcError> {
        self.subscriber()
    }

    /// Subscriber of [`StatePayload`]s.
    pub fn state_subscriber(&self) -> Result<Subscriber<StatePayload>, IpcError> {
        self.subscriber()
    }

    /// Subscriber of [`StatusPayload`]s.
    pub fn status_subscriber(&self) -> Result<Subscriber<StatusPayload>, IpcError> {
        self.subscriber()
    }

    /// Publisher of operator [`CommandPayload`]s (`excavator command`).
    pub fn command_publisher(&self) -> Result<Publisher<CommandPayload>, IpcError> {
        self.publisher()
    }

    /// Subscriber of operator [`CommandPayload`]s (the streaming thread).
    pub fn command_subscriber(&self) -> Result<Subscriber<CommandPayload>, IpcError> {
        self.subscriber()
    }

    /// Publisher for any topic.
    pub fn publisher<T: Topic>(&self) -> Result<Publisher<T>, IpcError> {
        let (service, name) = self.service_name::<T>()?;
        let pubsub = self.pubsub::<T>(&service, &name)?;
        let event = self.event(&service, &name)?;
        Publisher::new(service, &pubsub, &event)
    }

    /// Subscriber for any topic.
    pub fn subscriber<T: Topic>(&self) -> Result<Subscriber<T>, IpcError> {
        let (service, name) = self.service_name::<T>()?;
        let pubsub = self.pubsub::<T>(&service, &name)?;
        let event = self.event(&service, &name)?;
        Subscriber::new(service, &pubsub, &event)
    }

    /// Sleeps for up to `timeout`, returning early on a termination signal
    /// (false then).
    pub fn wait(&self, timeout: Duration) -> bool {
        self.node.wait(timeout).is_ok()
    }

    fn service_name<T: Topic>(&self) -> Result<(String, ServiceName), IpcError> {
        let service = T::service(&self.names).to_string();
        let name = ServiceName::new(&service).map_err(|source| IpcError::InvalidServiceName {
            name: service.clone(),
            source,
        })?;
        Ok((service, name))
    }

    fn pubsub<T: Topic>(
        &self,
        service: &str,
        name: &ServiceName,
    ) -> Result<port::PubSubFactory<T>, IpcError> {
        self.node
            .service_builder(name)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .history_size(T::HISTORY)
            .subscriber_max_borrowed_samples(MAX_BORROWED)
            .open_or_create()
            .map_err(|source| IpcError::Service {
                service: service.to_string(),
                source,
            })
    }

    fn event(&self, service: &str, name: &ServiceName) -> Result<port::EventFactory, IpcError> {
        self.node
            .service_builder(name)
            .event()
            .open_or_create()
            .map_err(|source| IpcError::Event {
                service: service.to_string(),
                source,
            })
    }
}
