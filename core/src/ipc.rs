//! iceoryx2 set-up shared by every service of the project (the daemon's
//! State telemetry, the mock arm's true-state service, and any later one):
//! one way to make a node, and one rule for when opening a service is worth
//! retrying.
//!
//! Nodes are built with [`SignalHandlingMode::Disabled`]: the daemon, the
//! monitor and the simulator handle SIGINT/SIGTERM themselves with `ctrlc`
//! (DESIGN.md, platform notes), and iceoryx2's own handler would take the
//! signals from them.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};

/// The iceoryx2 service flavour every port uses: inter-process, and
/// thread-safe so that ports can move to the thread that uses them.
pub type Ipc = ipc_threadsafe::Service;

/// How long opening a service retries while another process creates or
/// removes the same service.
pub const OPEN_RETRY: Duration = Duration::from_secs(2);

/// Why a node could not be made. Each variant names the service it was for.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The service name is not a valid iceoryx2 name.
    #[error("service name {service:?} is invalid: {reason}")]
    ServiceName {
        /// The name given.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// iceoryx2 refused the node.
    #[error("creating the iceoryx2 node {node:?} for service {service:?}: {reason}")]
    Node {
        /// The service the node was for.
        service: String,
        /// The node name.
        node: String,
        /// iceoryx2's reason.
        reason: String,
    },
}

/// The checked service name and a node called `node_name` to open it with.
pub fn node(service: &str, node_name: &str) -> Result<(ServiceName, Node<Ipc>), NodeError> {
    let service_name = ServiceName::new(service).map_err(|e| NodeError::ServiceName {
        service: service.into(),
        reason: format!("{e:?}"),
    })?;
    let node_err = |reason: String| NodeError::Node {
        service: service.into(),
        node: node_name.into(),
        reason,
    };
    let name = NodeName::new(node_name).map_err(|e| node_err(format!("{e:?}")))?;
    let node = NodeBuilder::new()
        .name(&name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| node_err(e.to_string()))?;
    Ok((service_name, node))
}

/// Errors of opening a service that mean another process is creating or
/// removing it right now, so that trying again shortly will succeed.
pub trait InFlux {
    /// True when the error is of that passing kind.
    fn in_flux(&self) -> bool;
}

impl InFlux for PublishSubscribeOpenError {
    fn in_flux(&self) -> bool {
        matches!(self, Self::IsMarkedForDestruction | Self::HangsInCreation)
    }
}

impl InFlux for PublishSubscribeOpenOrCreateError {
    fn in_flux(&self) -> bool {
        match self {
            Self::SystemInFlux => true,
            Self::PublishSubscribeOpenError(e) => e.in_flux(),
            _ => false,
        }
    }
}

/// Call `open` until it succeeds, fails for good, or [`OPEN_RETRY`] has
/// passed while it kept failing [in flux](InFlux).
pub fn retry_in_flux<T, E: InFlux>(mut open: impl FnMut() -> Result<T, E>) -> Result<T, E> {
    let deadline = Instant::now() + OPEN_RETRY;
    loop {
        match open() {
            Err(e) if e.in_flux() && Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(10));
            }
            r => return r,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_service_name_is_an_error_naming_it() {
        let e = node("", "ibvs-core-test").expect_err("refused");
        assert!(e.to_string().contains("\"\""), "{e}");
    }

    #[test]
    fn in_flux_errors_are_retried_until_they_pass() {
        let mut n = 0;
        let r: Result<u32, PublishSubscribeOpenError> = retry_in_flux(|| {
            n += 1;
            if n < 3 {
                Err(PublishSubscribeOpenError::HangsInCreation)
            } else {
                Ok(n)
            }
        });
        assert_eq!(r.unwrap(), 3);
        let r: Result<(), _> = retry_in_flux(|| Err(PublishSubscribeOpenError::DoesNotExist));
        assert!(matches!(r, Err(PublishSubscribeOpenError::DoesNotExist)));
    }
}
