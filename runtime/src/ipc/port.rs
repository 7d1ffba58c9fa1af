//! Typed publisher and subscriber for one topic: publish-subscribe for the
//! data, an event of the same service name to wake the subscriber.

use core::cell::Cell;
use core::ops::Deref;
use core::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::ipc;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use super::{IpcError, Topic};

pub(super) type PubSubFactory<T> = publish_subscribe::PortFactory<ipc::Service, T, ()>;
pub(super) type EventFactory = event::PortFactory<ipc::Service>;

/// Publishes one topic. [`Publisher::publish`] loans a sample in shared
/// memory, writes the payload into it and sends it: no heap allocation per
/// sample.
#[derive(Debug)]
pub struct Publisher<T: Topic> {
    service: String,
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
}

impl<T: Topic> Publisher<T> {
    pub(super) fn new(
        service: String,
        pubsub: &PubSubFactory<T>,
        event: &EventFactory,
    ) -> Result<Self, IpcError> {
        let publisher =
            pubsub
                .publisher_builder()
                .create()
                .map_err(|source| IpcError::Publisher {
                    service: service.clone(),
                    source,
                })?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|source| IpcError::Notifier {
                service: service.clone(),
                source,
            })?;
        Ok(Self {
            service,
            publisher,
            notifier,
        })
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// Writes `value` into a loaned shared-memory sample, sends it and wakes
    /// the listeners. Returns how many subscribers received it.
    pub fn publish(&self, value: &T) -> Result<usize, IpcError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|source| IpcError::Loan {
                service: self.service.clone(),
                source,
            })?;
        let delivered = sample
            .write_payload(*value)
            .send()
            .map_err(|source| IpcError::Send {
                service: self.service.clone(),
                source,
            })?;
        self.notifier.notify().map_err(|source| IpcError::Notify {
            service: self.service.clone(),
            source,
        })?;
        Ok(delivered)
    }
}

/// A received sample, still in shared memory (dereferences to the payload).
#[derive(Debug)]
pub struct Received<T: Topic> {
    sample: Sample<ipc::Service, T, ()>,
    /// Sequence numbers between the previously returned sample and this one
    /// that were not returned (superseded in the buffer or lost).
    pub skipped: u64,
}

impl<T: Topic> Deref for Received<T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.sample.payload()
    }
}

/// Subscribes to one topic. [`Subscriber::receive`] returns the newest
/// sample and counts the sequence numbers it skipped.
#[derive(Debug)]
pub struct Subscriber<T: Topic> {
    service: String,
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    last_returned: Cell<Option<u64>>,
    last_seen: Cell<Option<u64>>,
    received: Cell<u64>,
    skipped: Cell<u64>,
    lost: Cell<u64>,
    rewinds: Cell<u64>,
}

impl<T: Topic> Subscriber<T> {
    pub(super) fn new(
        service: String,
        pubsub: &PubSubFactory<T>,
        event: &EventFactory,
    ) -> Result<Self, IpcError> {
        let subscriber =
            pubsub
                .subscriber_builder()
                .create()
                .map_err(|source| IpcError::Subscriber {
                    service: service.clone(),
                    source,
                })?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|source| IpcError::Listener {
                service: service.clone(),
                source,
            })?;
        Ok(Self {
            service,
            subscriber,
            listener,
            last_returned: Cell::new(None),
            last_seen: Cell::new(None),
            received: Cell::new(0),
            skipped: Cell::new(0),
            lost: Cell::new(0),
            rewinds: Cell::new(0),
        })
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// Takes the oldest sample out of the buffer and counts what its
    /// sequence number says was lost on the way.
    fn take(&self) -> Result<Option<Sample<ipc::Service, T, ()>>, IpcError> {
        let next = self
            .subscriber
            .receive()
            .map_err(|source| IpcError::Receive {
                service: self.service.clone(),
                source,
            })?;
        let Some(sample) = next else {
            return Ok(None);
        };
        let seq = sample.payload().sequence();
        match self.last_seen.get() {
            // Saturating: a foreign publisher may send any sequence number.
            Some(last) if seq > last => self
                .lost
                .set(self.lost.get().saturating_add(seq - last - 1)),
            Some(_) => self.rewinds.set(self.rewinds.get() + 1),
            None => {}
        }
        self.last_seen.set(Some(seq));
        self.received.set(self.received.get() + 1);
        Ok(Some(sample))
    }

    /// Drains the buffer and returns the newest sample, `None` when nothing
    /// new arrived. For topics whose newest sample says it all (state).
    pub fn receive(&self) -> Result<Option<Received<T>>, IpcError> {
        let mut newest = None;
        while let Some(sample) = self.take()? {
            newest = Some(sample);
        }
        let Some(sample) = newest else {
            return Ok(None);
        };
        let seq = sample.payload().sequence();
        let skipped = match self.last_returned.get() {
            Some(last) if seq > last => seq - last - 1,
            _ => 0,
        };
        self.skipped.set(self.skipped.get().saturating_add(skipped));
        self.last_returned.set(Some(seq));
        Ok(Some(Received { sample, skipped }))
    }

    /// Drains the buffer oldest first, handing every sample to `each`;
    /// returns how many there were. For topics where every sample counts
    /// (commands): nothing is skipped, only lost before it arrived.
    pub fn receive_each(&self, mut each: impl FnMut(&T)) -> Result<usize, IpcError> {
        let mut n = 0;
        while let Some(sample) = self.take()? {
            each(sample.payload());
            self.last_returned.set(Some(sample.payload().sequence()));
            n += 1;
        }
        Ok(n)
    }

    /// Waits up to `timeout` for the publisher's wake-up event, then
    /// returns the newest sample (`None` if nothing arrived in time).
    pub fn receive_timeout(&self, timeout: Duration) -> Result<Option<Received<T>>, IpcError> {
        if let Some(r) = self.receive()? {
            return Ok(Some(r));
        }
        self.listener
            .timed_wait(|_| {}, timeout)
            .map_err(|source| IpcError::Wait {
                service: self.service.clone(),
                source,
            })?;
        self.receive()
    }

    /// Samples taken out of the buffer so far (returned or superseded).
    pub fn received(&self) -> u64 {
        self.received.get()
    }

    /// Sequence numbers never returned by [`Subscriber::receive`]: gaps between
    /// consecutively returned samples.
    pub fn skipped(&self) -> u64 {
        self.skipped.get()
    }

    /// Sequence numbers that never reached this subscriber's buffer
    /// (overwritten before being drained, or not sent).
    pub fn lost(&self) -> u64 {
        self.lost.get()
    }

    /// Samples whose sequence number was not above the previous one
    /// (publisher restarted or repeated).
    pub fn rewinds(&self) -> u64 {
        self.rewinds.get()
    }
}
