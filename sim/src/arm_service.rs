//! The mock arm's true joint state as an iceoryx2 publish-subscribe service
//! (default name `ibvs-sim/arm`).
//!
//! When the mock servo chain runs as its own process (`ibvs-sim servos`),
//! the simulated camera in another process still needs the arm's *true*
//! pose — not what the daemon reads over the bus, which may be faulted or
//! stale on purpose. [`ArmPublisher`] publishes it about every millisecond;
//! [`RemoteArm`] is the [`ArmState`] on the other side, answering with the
//! newest sample it has seen.
//!
//! Both sides create-or-open the service with the same fixed settings, so
//! either may start first. The service keeps a history of one sample, so a
//! late subscriber gets the current pose as soon as the publisher sends its
//! next sample. Subscriber buffers overflow safely (the oldest sample is
//! dropped): a reader that only wants the newest pose never slows the mock.
//!
//! Nodes are built with [`SignalHandlingMode::Disabled`]: the processes use
//! `ctrlc` for SIGINT/SIGTERM and iceoryx2 must not install its own handler.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use ibvs_core::ipc::Ipc;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use crate::servos::{ArmState, MockChain, VELOCITY_UNIT_RPM, ticks_to_rad};

/// Default service name of the mock arm's true state.
pub const DEFAULT_SERVICE: &str = "ibvs-sim/arm";

/// Joints one [`ArmSample`] can carry.
pub const MAX_JOINTS: usize = 8;

/// Samples a subscriber buffers. Small on purpose: readers want the newest
/// pose, and overflow drops the oldest.
const SUBSCRIBER_BUFFER: usize = 8;
/// Readers the service admits at once (cameras, monitors, tests).
const MAX_SUBSCRIBERS: usize = 8;
/// Nodes that may have the service open (publisher + subscribers + slack for
/// nodes of dead processes not yet cleaned up).
const MAX_NODES: usize = 16;

/// One sample of the mock arm's true joint state, as it lies in shared
/// memory. The type name carries a layout version so a reader built from
/// another revision with a different layout cannot open the service.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("ibvs_sim::arm_service::ArmSample/v1")]
pub struct ArmSample {
    /// Model time of the state (the mock's [`TimeSource`](crate::TimeSource)), ns.
    pub time_ns: u64,
    /// +1 per published sample, starting at 0.
    pub sequence: u64,
    /// Valid entries in `angles` and `velocities`.
    pub n_joints: u32,
    /// Explicit padding, always zero.
    pub _pad: u32,
    /// Joint angles, ROBOTIS radians, joints in configured order.
    pub angles: [f64; MAX_JOINTS],
    /// Joint velocities, rad/s.
    pub velocities: [f64; MAX_JOINTS],
}

const _: () = assert!(std::mem::size_of::<ArmSample>() == 24 + 16 * MAX_JOINTS);

impl ArmSample {
    /// The valid joint angles.
    pub fn joint_angles(&self) -> &[f64] {
        &self.angles[..(self.n_joints as usize).min(MAX_JOINTS)]
    }

    /// The valid joint velocities.
    pub fn joint_velocities(&self) -> &[f64] {
        &self.velocities[..(self.n_joints as usize).min(MAX_JOINTS)]
    }
}

/// Errors of the arm state service.
#[derive(Debug, thiserror::Error)]
pub enum ArmServiceError {
    #[error("arm service name {service:?} is invalid: {reason}")]
    ServiceName { service: String, reason: String },
    #[error("creating the iceoryx2 node for arm service {service:?}: {reason}")]
    Node { service: String, reason: String },
    #[error("opening arm service {service:?}: {reason}")]
    Service { service: String, reason: String },
    #[error("creating the {port} port of arm service {service:?}: {reason}")]
    Port {
        service: String,
        port: &'static str,
        reason: String,
    },
    #[error("arm service {service:?}: {n} joints given, at most {MAX_JOINTS} fit a sample")]
    TooManyJoints { service: String, n: usize },
    #[error("arm service {service:?}: {angles} angles but {velocities} velocities")]
    LengthMismatch {
        service: String,
        angles: usize,
        velocities: usize,
    },
    #[error("publishing on arm service {service:?}: {reason}")]
    Send { service: String, reason: String },
    #[error("receiving from arm service {service:?}: {reason}")]
    Receive { service: String, reason: String },
    #[error("no sample on arm service {service:?} within {timeout:?}")]
    Timeout { service: String, timeout: Duration },
}

type Factory = PortFactory<Ipc, ArmSample, ()>;

/// Create-or-open the service with the settings both sides share.
fn open_service(service: &str, node_name: &str) -> Result<(Node<Ipc>, Factory), ArmServiceError> {
    use ibvs_core::ipc::NodeError;
    let (name, node) = ibvs_core::ipc::node(service, node_name).map_err(|e| match e {
        NodeError::ServiceName { service, reason } => {
            ArmServiceError::ServiceName { service, reason }
        }
        NodeError::Node {
            service, reason, ..
        } => ArmServiceError::Node { service, reason },
    })?;
    // Another process may be creating or removing the same service right
    // now: retried briefly.
    let factory = ibvs_core::ipc::retry_in_flux(|| {
        node.service_builder(&name)
            .publish_subscribe::<ArmSample>()
            .enable_safe_overflow(true)
            .history_size(1)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_publishers(1)
            .max_nodes(MAX_NODES)
            .open_or_create()
    })
    .map_err(|e| ArmServiceError::Service {
        service: service.into(),
        reason: e.to_string(),
    })?;
    Ok((node, factory))
}

/// Publishes the mock arm's true joint state.
///
/// Field order is drop order: the port goes before its service and node.
pub struct ArmPublisher {
    publisher: Publisher<Ipc, ArmSample, ()>,
    _factory: Factory,
    _node: Node<Ipc>,
    service: String,
    sequence: u64,
}

impl std::fmt::Debug for ArmPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ArmPublisher")
            .field("service", &self.service)
            .field("sequence", &self.sequence)
            .finish_non_exhaustive()
    }
}

impl ArmPublisher {
    /// Create (or open) `service` and a publisher on it.
    pub fn open(service: &str) -> Result<ArmPublisher, ArmServiceError> {
        let (node, factory) = open_service(service, "ibvs-sim-arm")?;
        let publisher = factory
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| ArmServiceError::Port {
                service: service.into(),
                port: "publisher",
                reason: e.to_string(),
            })?;
        Ok(ArmPublisher {
            publisher,
            _factory: factory,
            _node: node,
            service: service.into(),
            sequence: 0,
        })
    }

    /// The service this publishes on.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// Samples published so far (the next sample's sequence number).
    pub fn published(&self) -> u64 {
        self.sequence
    }

    /// Publish one state: model time, joint angles (rad) and velocities
    /// (rad/s), joints in configured order.
    pub fn publish(
        &mut self,
        time: Duration,
        angles: &[f64],
        velocities: &[f64],
    ) -> Result<(), ArmServiceError> {
        if angles.len() > MAX_JOINTS {
            return Err(ArmServiceError::TooManyJoints {
                service: self.service.clone(),
                n: angles.len(),
            });
        }
        if angles.len() != velocities.len() {
            return Err(ArmServiceError::LengthMismatch {
                service: self.service.clone(),
                angles: angles.len(),
                velocities: velocities.len(),
            });
        }
        let mut s = ArmSample {
            time_ns: u64::try_from(time.as_nanos()).unwrap_or(u64::MAX),
            sequence: self.sequence,
            n_joints: angles.len() as u32,
            ..ArmSample::default()
        };
        s.angles[..angles.len()].copy_from_slice(angles);
        s.velocities[..velocities.len()].copy_from_slice(velocities);
        let send_err = |reason: String| ArmServiceError::Send {
            service: self.service.clone(),
            reason,
        };
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| send_err(e.to_string()))?;
        sample
            .write_payload(s)
            .send()
            .map_err(|e| send_err(e.to_string()))?;
        self.sequence += 1;
        Ok(())
    }

    /// Publish the chain's current true state for joints `joint_ids` (in
    /// that order). Ids the chain does not have are skipped.
    pub fn publish_chain(
        &mut self,
        chain: &MockChain,
        joint_ids: &[u8],
    ) -> Result<(), ArmServiceError> {
        let mut angles = [0.0; MAX_JOINTS];
        let mut velocities = [0.0; MAX_JOINTS];
        let mut n = 0;
        let mut time = Duration::ZERO;
        for id in joint_ids {
            let Some(snap) = chain.servo_snapshot(*id) else {
                continue;
            };
            if n == MAX_JOINTS {
                return Err(ArmServiceError::TooManyJoints {
                    service: self.service.clone(),
                    n: joint_ids.len(),
                });
            }
            angles[n] = ticks_to_rad(snap.position_ticks);
            velocities[n] = snap.velocity_units * VELOCITY_UNIT_RPM * std::f64::consts::TAU / 60.0;
            time = time.max(snap.time);
            n += 1;
        }
        self.publish(time, &angles[..n], &velocities[..n])
    }
}

struct RemoteInner {
    subscriber: Subscriber<Ipc, ArmSample, ()>,
    _factory: Factory,
    _node: Node<Ipc>,
    latest: Option<ArmSample>,
    receive_errors: u64,
}

/// The mock arm seen from another process: an [`ArmState`] answering with
/// the newest sample received on the service.
pub struct RemoteArm {
    service: String,
    inner: Mutex<RemoteInner>,
}

impl std::fmt::Debug for RemoteArm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RemoteArm")
            .field("service", &self.service)
            .finish_non_exhaustive()
    }
}

impl RemoteArm {
    /// Create (or open) `service` and subscribe. The publisher may start
    /// later; until its first sample arrives [`RemoteArm::latest`] is `None`.
    pub fn open(service: &str) -> Result<RemoteArm, ArmServiceError> {
        let (node, factory) = open_service(service, "ibvs-sim-arm-reader")?;
        let subscriber =
            factory
                .subscriber_builder()
                .create()
                .map_err(|e| ArmServiceError::Port {
                    service: service.into(),
                    port: "subscriber",
                    reason: e.to_string(),
                })?;
        Ok(RemoteArm {
            service: service.into(),
            inner: Mutex::new(RemoteInner {
                subscriber,
                _factory: factory,
                _node: node,
                latest: None,
                receive_errors: 0,
            }),
        })
    }

    /// The service this reads.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// Drain everything received and return the newest sample known.
    pub fn latest(&self) -> Option<ArmSample> {
        let mut inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let _ = Self::drain(&mut inner, &self.service);
        inner.latest
    }

    /// Like [`RemoteArm::latest`] but reports a receive failure.
    pub fn try_latest(&self) -> Result<Option<ArmSample>, ArmServiceError> {
        let mut inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        Self::drain(&mut inner, &self.service)?;
        Ok(inner.latest)
    }

    /// Wait (polling every millisecond) until a sample with sequence ≥
    /// `min_sequence` has arrived.
    pub fn wait_for(
        &self,
        min_sequence: u64,
        timeout: Duration,
    ) -> Result<ArmSample, ArmServiceError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.try_latest()?
                && s.sequence >= min_sequence
            {
                return Ok(s);
            }
            if Instant::now() >= deadline {
                return Err(ArmServiceError::Timeout {
                    service: self.service.clone(),
                    timeout,
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Receive failures seen so far by [`ArmState::joint_angles`] /
    /// [`RemoteArm::latest`] (which cannot report them).
    pub fn receive_errors(&self) -> u64 {
        self.inner
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .receive_errors
    }

    fn drain(inner: &mut RemoteInner, service: &str) -> Result<(), ArmServiceError> {
        loop {
            match inner.subscriber.receive() {
                Ok(Some(sample)) => inner.latest = Some(*sample.payload()),
                Ok(None) => return Ok(()),
                Err(e) => {
                    inner.receive_errors += 1;
                    return Err(ArmServiceError::Receive {
                        service: service.into(),
                        reason: e.to_string(),
                    });
                }
            }
        }
    }
}

impl ArmState for RemoteArm {
    /// The newest known angles; empty until the first sample arrives.
    fn joint_angles(&self) -> Vec<f64> {
        self.latest()
            .map(|s| s.joint_angles().to_vec())
            .unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unique(name: &str) -> String {
        format!("ibvs-sim-test/{}/{name}", std::process::id())
    }

    #[test]
    fn type_is_shareable() {
        fn is_send_sync<T: Send + Sync>() {}
        is_send_sync::<RemoteArm>();
        fn is_send<T: Send>() {}
        is_send::<ArmPublisher>();
    }

    #[test]
    fn in_process_round_trip_newest_wins() {
        let service = unique("roundtrip");
        let arm = RemoteArm::open(&service).unwrap();
        assert!(arm.latest().is_none());
        assert!(arm.joint_angles().is_empty());
        let mut p = ArmPublisher::open(&service).unwrap();
        for k in 0..20 {
            let a = [k as f64 * 0.01, -0.5, 0.25, 1.0];
            p.publish(Duration::from_millis(k), &a, &[0.1; 4]).unwrap();
        }
        let s = arm.wait_for(19, Duration::from_secs(5)).unwrap();
        assert_eq!(s.sequence, 19);
        assert_eq!(s.time_ns, 19_000_000);
        assert_eq!(arm.joint_angles(), vec![0.19, -0.5, 0.25, 1.0]);
        assert_eq!(s.joint_velocities(), &[0.1; 4]);
        assert_eq!(arm.receive_errors(), 0);
    }

    #[test]
    fn late_reader_gets_the_current_state_from_history() {
        let service = unique("history");
        let mut p = ArmPublisher::open(&service).unwrap();
        p.publish(Duration::ZERO, &[0.3, 0.2], &[0.0, 0.0]).unwrap();
        let arm = RemoteArm::open(&service).unwrap();
        // The history sample is handed over when the publisher updates its
        // connections (each send does; here explicitly, without a send).
        use iceoryx2::port::update_connections::UpdateConnections;
        p.publisher.update_connections().unwrap();
        let s = arm.wait_for(0, Duration::from_secs(5)).unwrap();
        assert_eq!(s.sequence, 0);
        assert_eq!(s.joint_angles(), &[0.3, 0.2]);
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let service = unique("bad");
        let mut p = ArmPublisher::open(&service).unwrap();
        assert!(matches!(
            p.publish(Duration::ZERO, &[0.0; 9], &[0.0; 9]),
            Err(ArmServiceError::TooManyJoints { n: 9, .. })
        ));
        assert!(matches!(
            p.publish(Duration::ZERO, &[0.0; 2], &[0.0; 3]),
            Err(ArmServiceError::LengthMismatch { .. })
        ));
        assert_eq!(p.published(), 0);
        assert!(matches!(
            RemoteArm::open("bad\0name/\u{7f}//"),
            Err(ArmServiceError::ServiceName { .. } | ArmServiceError::Service { .. })
        ));
    }
}
