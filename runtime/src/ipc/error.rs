//! The IPC layer's error: which step failed, on which service, and the
//! iceoryx2 error that said so.

use core::fmt;

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::SemanticStringError;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::service_name::ServiceNameError;

/// Everything that can go wrong in [`crate::ipc`]. `service` is the full
/// iceoryx2 service name (or the node name for node errors).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IpcError {
    /// A node or service name is not a valid iceoryx2 name.
    InvalidName {
        /// The rejected name.
        name: String,
        /// Why iceoryx2 rejected it.
        source: SemanticStringError,
    },
    /// A service name is not a valid iceoryx2 service name.
    InvalidServiceName {
        /// The rejected name.
        name: String,
        /// Why iceoryx2 rejected it.
        source: ServiceNameError,
    },
    /// The iceoryx2 node could not be created.
    Node {
        /// The node name.
        service: String,
        /// iceoryx2's reason.
        source: NodeCreationFailure,
        /// iceoryx2's root directory when this user may not read it (its
        /// files are their creator's alone: another user's runtime).
        denied_root: Option<String>,
    },
    /// The publish-subscribe service could not be opened or created (e.g. a
    /// different payload type or layout already uses the name).
    Service {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        source: PublishSubscribeOpenOrCreateError,
    },
    /// The event service that wakes subscribers could not be opened or created.
    Event {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        source: EventOpenOrCreateError,
    },
    /// No publisher port (e.g. too many publishers).
    Publisher {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        source: PublisherCreateError,
    },
    /// No subscriber port (e.g. too many subscribers).
    Subscriber {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        source: SubscriberCreateError,
    },
    /// No notifier port.
    Notifier {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        source: NotifierCreateError,
    },
    /// No listener port.
    Listener {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        source: ListenerCreateError,
    },
    /// No shared-memory sample could be loaned (all loaned or in flight).
    Loan {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        source: LoanError,
    },
    /// A sample could not be delivered.
    Send {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        source: SendError,
    },
    /// Waking the listeners failed.
    Notify {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        source: NotifierNotifyError,
    },
    /// Receiving a sample failed.
    Receive {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        source: ReceiveError,
    },
    /// Waiting for a wake-up event failed.
    Wait {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        source: ListenerWaitError,
    },
}

impl IpcError {
    /// The service (or node) name the error is about.
    pub fn service(&self) -> &str {
        match self {
            Self::InvalidName { name, .. } | Self::InvalidServiceName { name, .. } => name,
            Self::Node { service, .. }
            | Self::Service { service, .. }
            | Self::Event { service, .. }
            | Self::Publisher { service, .. }
            | Self::Subscriber { service, .. }
            | Self::Notifier { service, .. }
            | Self::Listener { service, .. }
            | Self::Loan { service, .. }
            | Self::Send { service, .. }
            | Self::Notify { service, .. }
            | Self::Receive { service, .. }
            | Self::Wait { service, .. } => service,
        }
    }
}

impl fmt::Display for IpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = self.service();
        match self {
            Self::InvalidName { source, .. } => {
                write!(f, "invalid iceoryx2 name {s:?}: {source:?}")
            }
            Self::InvalidServiceName { source, .. } => {
                write!(f, "invalid iceoryx2 service name {s:?}: {source:?}")
            }
            Self::Node {
                source,
                denied_root,
                ..
            } => {
                write!(f, "iceoryx2 node {s:?}: {source:?}")?;
                if let Some(root) = denied_root {
                    write!(
                        f,
                        "; {root} is not readable by this user: iceoryx2's files belong to \
                         the user who started the runtime, and only that user (or root) can \
                         talk to it"
                    )?;
                }
                Ok(())
            }
            Self::Service { source, .. } => write!(f, "service {s:?}: {source:?}"),
            Self::Event { source, .. } => write!(f, "event service {s:?}: {source:?}"),
            Self::Publisher { source, .. } => write!(f, "publisher on {s:?}: {source:?}"),
            Self::Subscriber { source, .. } => write!(f, "subscriber on {s:?}: {source:?}"),
            Self::Notifier { source, .. } => write!(f, "notifier on {s:?}: {source:?}"),
            Self::Listener { source, .. } => write!(f, "listener on {s:?}: {source:?}"),
            Self::Loan { source, .. } => write!(f, "loan on {s:?}: {source:?}"),
            Self::Send { source, .. } => write!(f, "send on {s:?}: {source:?}"),
            Self::Notify { source, .. } => write!(f, "notify on {s:?}: {source:?}"),
            Self::Receive { source, .. } => write!(f, "receive on {s:?}: {source:?}"),
            Self::Wait { source, .. } => write!(f, "wait on {s:?}: {source:?}"),
        }
    }
}

impl std::error::Error for IpcError {}
