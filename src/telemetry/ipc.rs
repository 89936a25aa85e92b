//! The iceoryx2 ports for [`State`]: one [`Publisher`] (the control loop)
//! and any number of [`Subscriber`]s (monitors, recorders) in other
//! processes.
//!
//! Why these settings: monitors must never slow the 200 Hz loop. The
//! service uses *safe overflow*: when a subscriber's buffer is full the
//! publisher overwrites that subscriber's oldest sample instead of waiting
//! or failing, so a slow, stopped or killed monitor costs the publisher
//! nothing but the (fixed) shared memory its buffer occupies. The buffer is
//! sized in samples (default 1000 = 5 s at 200 Hz, so a VM stall of a monitor
//! loses nothing) and the service admits ≥ 16 subscribers, far above
//! iceoryx2's defaults (2 samples, 8 subscribers). All shared memory is
//! allocated when the publisher is created; a publish is loan + copy + send,
//! no system call — but iceoryx2 0.10 heap-allocates one small handle per
//! loan (see [`BackgroundPublisher`](super::BackgroundPublisher) for a
//! caller that must not allocate).
//!
//! Only the publisher creates the service (settings are fixed at creation);
//! a [`Subscriber`] opens an existing one and reports
//! [`TelemetryError::NoService`] otherwise, so a monitor started first can
//! never create it with too small a buffer.
//!
//! Nodes are built with [`SignalHandlingMode::Disabled`]: the daemon and the
//! monitor handle SIGINT/SIGTERM with `ctrlc`.
use ibvs_core::ipc::{Ipc, retry_in_flux};
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::State;
use super::sink::ErrorLog;

/// The daemon's telemetry service (DESIGN.md).
pub const DEFAULT_SERVICE: &str = "ibvsd/state";
/// Default subscriber buffer: 5 s of samples at 200 Hz.
pub const DEFAULT_SUBSCRIBER_BUFFER: usize = 1000;
/// Default number of subscribers the service admits.
pub const DEFAULT_MAX_SUBSCRIBERS: usize = 16;

/// Errors of the telemetry ports. Each names the service and what failed.
#[derive(Debug, thiserror::Error)]
pub enum TelemetryError {
    #[error("telemetry service name {service:?} is invalid: {reason}")]
    ServiceName { service: String, reason: String },
    #[error("telemetry service {service:?}: {what} = {value} is invalid: {reason}")]
    Setting {
        service: String,
        what: &'static str,
        value: usize,
        reason: &'static str,
    },
    #[error("creating the iceoryx2 node for telemetry service {service:?}: {reason}")]
    Node { service: String, reason: String },
    #[error("telemetry service {service:?} does not exist (is the publisher, ibvsd, running?)")]
    NoService { service: String },
    #[error("opening telemetry service {service:?}: {reason}")]
    Service { service: String, reason: String },
    #[error("creating the {port} port of telemetry service {service:?}: {reason}")]
    Port {
        service: String,
        port: &'static str,
        reason: String,
    },
    #[error("publishing on telemetry service {service:?}: {reason}")]
    Publish { service: String, reason: String },
    #[error("receiving from telemetry service {service:?}: {reason}")]
    Receive { service: String, reason: String },
}

/// The node and service name of the shared set-up
/// ([`ibvs_core::ipc::node`]), its errors as telemetry errors.
fn node(service: &str, name: &str) -> Result<(ServiceName, Node<Ipc>), TelemetryError> {
    use ibvs_core::ipc::NodeError;
    ibvs_core::ipc::node(service, name).map_err(|e| match e {
        NodeError::ServiceName { service, reason } => {
            TelemetryError::ServiceName { service, reason }
        }
        NodeError::Node {
            service, reason, ..
        } => TelemetryError::Node { service, reason },
    })
}

/// Publishes one [`State`] per control cycle. `Send`, so it can be created
/// at start-up and moved into the control thread.
///
/// Field order is drop order: the port goes before its service and node.
pub struct Publisher {
    publisher: IoxPublisher<Ipc, State, ()>,
    factory: PortFactory<Ipc, State, ()>,
    _node: Node<Ipc>,
    service: String,
    subscriber_buffer: usize,
    max_subscribers: usize,
    pub(super) errors: ErrorLog,
}

impl std::fmt::Debug for Publisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher")
            .field("service", &self.service)
            .field("subscriber_buffer", &self.subscriber_buffer)
            .field("max_subscribers", &self.max_subscribers)
            .field("errors", &self.errors.count())
            .finish_non_exhaustive()
    }
}

impl Publisher {
    /// Create (or open, if a subscriber still holds it from an earlier run)
    /// `service` with safe overflow, `subscriber_buffer` samples per
    /// subscriber and room for `max_subscribers`, and a publisher on it.
    ///
    /// Opening an existing service requires it to have at least these
    /// sizes and safe overflow; otherwise it is [`TelemetryError::Service`].
    pub fn open(
        service: &str,
        subscriber_buffer: usize,
        max_subscribers: usize,
    ) -> Result<Publisher, TelemetryError> {
        for (what, value) in [
            ("subscriber_buffer", subscriber_buffer),
            ("max_subscribers", max_subscribers),
        ] {
            if value == 0 {
                return Err(TelemetryError::Setting {
                    service: service.into(),
                    what,
                    value,
                    reason: "must be at least 1",
                });
            }
        }
        let (name, node) = node(service, "ibvsd")?;
        let factory = retry_in_flux(|| {
            node.service_builder(&name)
                .publish_subscribe::<State>()
                .enable_safe_overflow(true)
                .subscriber_max_buffer_size(subscriber_buffer)
                .subscriber_max_borrowed_samples(2)
                .history_size(0)
                .max_subscribers(max_subscribers)
                .max_publishers(1)
                // Every subscriber is its own process, hence its own node.
                .max_nodes(max_subscribers.saturating_add(2))
                .open_or_create()
        })
        .map_err(|e| TelemetryError::Service {
            service: service.into(),
            reason: e.to_string(),
        })?;
        let publisher = factory
            .publisher_builder()
            .max_loaned_samples(1)
            // Only consulted without safe overflow; never block regardless.
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| TelemetryError::Port {
                service: service.into(),
                port: "publisher",
                reason: e.to_string(),
            })?;
        Ok(Publisher {
            publisher,
            factory,
            _node: node,
            service: service.into(),
            subscriber_buffer,
            max_subscribers,
            errors: ErrorLog::new("telemetry publish"),
        })
    }

    /// Publish one sample: loan a slot in shared memory, copy `s` into it,
    /// send. Never blocks; a full subscriber buffer loses its oldest sample.
    /// One small heap allocation (iceoryx2's sample handle), freed on send.
    pub fn publish(&mut self, s: &State) -> Result<(), TelemetryError> {
        let err = |reason: String| TelemetryError::Publish {
            service: self.service.clone(),
            reason,
        };
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| err(e.to_string()))?;
        sample
            .write_payload(*s)
            .send()
            .map_err(|e| err(e.to_string()))?;
        Ok(())
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// Subscribers currently registered on the service (dead ones count
    /// until iceoryx2 cleans them up, at the next node creation or service
    /// open).
    pub fn subscriber_count(&self) -> usize {
        use iceoryx2::prelude::PortFactory as _;
        self.factory.dynamic_config().number_of_subscribers()
    }

    /// Publish failures seen through [`StateSink`](super::StateSink) so far.
    pub fn error_count(&self) -> u64 {
        self.errors.count()
    }
}

/// Receives [`State`]s from an existing telemetry service.
///
/// Its buffer is the service's `subscriber_buffer`; if it reads too slowly
/// the oldest samples are overwritten, which shows as a gap in
/// [`State::sequence`].
pub struct Subscriber {
    subscriber: IoxSubscriber<Ipc, State, ()>,
    _factory: PortFactory<Ipc, State, ()>,
    _node: Node<Ipc>,
    service: String,
}

impl std::fmt::Debug for Subscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Subscriber")
            .field("service", &self.service)
            .finish_non_exhaustive()
    }
}

impl Subscriber {
    /// Open the existing `service` and subscribe to it.
    /// [`TelemetryError::NoService`] if no publisher has created it yet.
    pub fn open(service: &str) -> Result<Subscriber, TelemetryError> {
        let (name, node) = node(service, "ibvs-monitor")?;
        let factory = retry_in_flux(|| {
            node.service_builder(&name)
                .publish_subscribe::<State>()
                .open()
        })
        .map_err(|e| match e {
            PublishSubscribeOpenError::DoesNotExist => TelemetryError::NoService {
                service: service.into(),
            },
            e => TelemetryError::Service {
                service: service.into(),
                reason: e.to_string(),
            },
        })?;
        let subscriber =
            factory
                .subscriber_builder()
                .create()
                .map_err(|e| TelemetryError::Port {
                    service: service.into(),
                    port: "subscriber",
                    reason: e.to_string(),
                })?;
        Ok(Subscriber {
            subscriber,
            _factory: factory,
            _node: node,
            service: service.into(),
        })
    }

    /// The oldest unread sample, or `None` if there is none right now.
    pub fn receive(&mut self) -> Result<Option<State>, TelemetryError> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(TelemetryError::Receive {
                service: self.service.clone(),
                reason: e.to_string(),
            }),
        }
    }

    /// Samples this subscriber can hold unread.
    pub fn buffer_size(&self) -> usize {
        self.subscriber.buffer_size()
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ports_can_move_between_threads() {
        fn is_send<T: Send>() {}
        is_send::<Publisher>();
        is_send::<Subscriber>();
    }

    #[test]
    fn zero_sizes_and_bad_names_are_errors() {
        let s = format!("ibvsd-test/{}/zero", std::process::id());
        let e = Publisher::open(&s, 0, 16).unwrap_err();
        assert!(e.to_string().contains("subscriber_buffer = 0"), "{e}");
        let e = Publisher::open(&s, 10, 0).unwrap_err();
        assert!(e.to_string().contains("max_subscribers = 0"), "{e}");
        assert!(matches!(
            Subscriber::open(&format!("ibvsd-test/{}/none", std::process::id())),
            Err(TelemetryError::NoService { .. })
        ));
    }

    #[test]
    fn in_process_round_trip() {
        let s = format!("ibvsd-test/{}/inproc", std::process::id());
        let mut p = Publisher::open(&s, 10, 16).unwrap();
        let mut sub = Subscriber::open(&s).unwrap();
        assert_eq!(sub.buffer_size(), 10);
        assert_eq!(p.subscriber_count(), 1);
        let mut st = State {
            version: State::VERSION,
            ..State::default()
        };
        for k in 0..5 {
            st.sequence = k;
            st.q = [k as f64, 0.5, -0.5, 1.0];
            p.publish(&st).unwrap();
        }
        for k in 0..5 {
            let got = sub.receive().unwrap().expect("a sample");
            assert_eq!(got.sequence, k);
            assert_eq!(got.q[0], k as f64);
        }
        assert_eq!(sub.receive().unwrap(), None);
    }

    #[test]
    fn a_second_publisher_is_refused() {
        let s = format!("ibvsd-test/{}/two", std::process::id());
        let _p = Publisher::open(&s, 10, 16).unwrap();
        let e = Publisher::open(&s, 10, 16).unwrap_err();
        assert!(matches!(e, TelemetryError::Port { .. }), "{e}");
    }
}
