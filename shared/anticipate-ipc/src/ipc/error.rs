//! The adapter's errors: joining a pipeline (`ConnectError`) and moving a
//! sample (`TransferError`), each naming the topic and iceoryx2's reason.

use std::fmt;

/// Why a connection to the pipeline could not be made.
#[derive(Debug)]
pub enum ConnectError {
    /// The iceoryx2 node of this process could not be created.
    Node {
        /// The node's name.
        name: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// A topic's service could not be created or opened, e.g. because it
    /// exists with another payload type or incompatible limits.
    Service {
        /// The service name, `<namespace>/<topic>`.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// No pipeline runs under this namespace (a tool attaching found nothing).
    NotRunning {
        /// The service that was looked for.
        service: String,
    },
    /// A publisher, subscriber, notifier, listener or waitset could not be made.
    Port {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
}

impl fmt::Display for ConnectError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Node { name, detail } => {
                write!(f, "cannot create iceoryx2 node {name}: {detail}")
            }
            Self::Service { service, detail } => write!(f, "cannot open topic {service}: {detail}"),
            Self::NotRunning { service } => {
                write!(
                    f,
                    "no pipeline is running: topic {service} does not exist (is the namespace right?)"
                )
            }
            Self::Port { service, detail } => {
                write!(f, "cannot connect to topic {service}: {detail}")
            }
        }
    }
}

impl std::error::Error for ConnectError {}

/// Why a sample could not be moved.
#[derive(Debug)]
pub enum TransferError {
    /// Sending on a topic failed.
    Send {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// Receiving from a topic failed.
    Receive {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// Waiting for samples failed.
    Wait {
        /// iceoryx2's reason.
        detail: String,
    },
    /// The frames' source (`camera-source`: a bag) could not give a frame.
    Source {
        /// What went wrong, naming the file.
        detail: String,
    },
}

impl fmt::Display for TransferError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Send { service, detail } => write!(f, "cannot send on {service}: {detail}"),
            Self::Receive { service, detail } => {
                write!(f, "cannot receive from {service}: {detail}")
            }
            Self::Wait { detail } => write!(f, "cannot wait for samples: {detail}"),
            Self::Source { detail } => write!(f, "no frame from the source: {detail}"),
        }
    }
}

impl std::error::Error for TransferError {}
