//! [`Bus`]: one zenoh session of one robot, with typed publishers and subscribers.

use std::marker::PhantomData;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use vca_protocol::msg::RejectionCounters;
use vca_protocol::{
    CameraFrame, DecodeError, DecodeLimits, Keys, Message, RejectReason, encode, version,
};
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::handlers::{FifoChannel, FifoChannelHandler, RingChannel, RingChannelHandler};
use zenoh::sample::Sample;

use crate::config::BusConfig;
use crate::error::BusError;
use crate::topic::{Queue, Topic};

/// An open zenoh session of one robot. Cheap to clone (the session is shared).
#[derive(Debug, Clone)]
pub struct Bus {
    session: zenoh::Session,
    keys: Keys,
    limits: DecodeLimits,
}

impl Bus {
    /// Opens the session the config describes, after checking its TLS and access sections
    /// against the endpoints it has now (links are made in the background; use
    /// [`Publisher::wait_for_subscribers`] to wait for a peer).
    pub async fn open(config: &BusConfig) -> Result<Bus, BusError> {
        config.check_security()?;
        let session = zenoh::open(config.to_zenoh()?)
            .await
            .map_err(BusError::zenoh)?;
        Ok(Bus {
            session,
            keys: config.keys.clone(),
            limits: DecodeLimits::DEFAULT,
        })
    }

    /// The same bus decoding with other limits (e.g. larger images).
    pub fn with_limits(mut self, limits: DecodeLimits) -> Bus {
        self.limits = limits;
        self
    }

    /// Key expressions of this robot.
    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    /// The underlying zenoh session, for what this layer does not wrap.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// [`Bus::open`] for threads without an async runtime.
    pub fn open_blocking(config: &BusConfig) -> Result<Bus, BusError> {
        config.check_security()?;
        let session = zenoh::open(config.to_zenoh()?)
            .wait()
            .map_err(BusError::zenoh)?;
        Ok(Bus {
            session,
            keys: config.keys.clone(),
            limits: DecodeLimits::DEFAULT,
        })
    }

    /// Declares a publisher on `topic` (local, does not wait for the network).
    pub fn publisher<M: Message>(&self, topic: Topic<M>) -> Result<Publisher<M>, BusError> {
        let encoding = Encoding::APPLICATION_CDR.with_schema(M::DEF.name);
        let inner = self
            .session
            .declare_publisher(topic.key.clone())
            .encoding(encoding)
            .congestion_control(topic.qos.congestion)
            .priority(topic.qos.priority)
            .express(topic.qos.express)
            .wait()
            .map_err(BusError::zenoh)?;
        Ok(Publisher {
            inner,
            tag: version::tag(M::DEF.name),
            _message: PhantomData,
        })
    }

    /// Declares a subscriber on `topic` (local, does not wait for the network).
    pub fn subscriber<M: Message>(&self, topic: Topic<M>) -> Result<Subscriber<M>, BusError> {
        Ok(Subscriber {
            raw: self.raw_subscriber(&topic.key, topic.qos.queue)?,
            _message: PhantomData,
        })
    }

    /// Subscribes to camera `name` (or `*` for every camera), accepting raw and compressed
    /// frames; keeps only the newest frame.
    pub fn camera_subscriber(&self, name: &str) -> Result<CameraSubscriber, BusError> {
        let key = if name == "*" {
            self.keys.all_cameras()
        } else {
            self.keys.camera(name)?
        };
        Ok(CameraSubscriber {
            raw: self.raw_subscriber(&key, Queue::Latest(1))?,
        })
    }

    fn raw_subscriber(&self, key: &str, queue: Queue) -> Result<RawSubscriber, BusError> {
        let builder = self.session.declare_subscriber(key.to_owned());
        let handler = match queue {
            Queue::Fifo(n) => Handler::Fifo(
                builder
                    .with(FifoChannel::new(n.max(1)))
                    .wait()
                    .map_err(BusError::zenoh)?,
            ),
            Queue::Latest(n) => Handler::Ring(
                builder
                    .with(RingChannel::new(n.max(1)))
                    .wait()
                    .map_err(BusError::zenoh)?,
            ),
        };
        Ok(RawSubscriber {
            handler,
            limits: self.limits,
            rejected: Arc::new(RejectCounts::default()),
        })
    }

    /// Closes the session (publishers and subscribers stop working).
    pub async fn close(self) -> Result<(), BusError> {
        self.session.close().await.map_err(BusError::zenoh)
    }
}

/// Publishes messages of type `M` on one topic.
#[derive(Debug)]
pub struct Publisher<M> {
    inner: zenoh::pubsub::Publisher<'static>,
    tag: Vec<u8>,
    _message: PhantomData<fn(M)>,
}

impl<M: Message> Publisher<M> {
    /// Validates, encodes and sends `msg`. An invalid message is an error and is not sent.
    pub async fn put(&self, msg: &M) -> Result<(), BusError> {
        let bytes = encode(msg)?;
        self.inner
            .put(bytes)
            .attachment(self.tag.clone())
            .await
            .map_err(BusError::zenoh)
    }

    /// [`Publisher::put`] for threads without an async runtime (blocks only while zenoh's queue
    /// is full on a `Block` topic).
    pub fn put_blocking(&self, msg: &M) -> Result<(), BusError> {
        let bytes = encode(msg)?;
        self.inner
            .put(bytes)
            .attachment(self.tag.clone())
            .wait()
            .map_err(BusError::zenoh)
    }

    /// Sends bytes as they are, with the given attachment: for fault-injection tests of
    /// receivers (malformed payloads, wrong versions). Never used by the system itself.
    pub async fn put_raw_for_tests(
        &self,
        payload: Vec<u8>,
        attachment: Vec<u8>,
    ) -> Result<(), BusError> {
        self.inner
            .put(payload)
            .attachment(attachment)
            .await
            .map_err(BusError::zenoh)
    }

    /// Waits until at least one subscriber matches this publisher, or `timeout` passes; returns
    /// whether one did.
    pub async fn wait_for_subscribers(&self, timeout: Duration) -> Result<bool, BusError> {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            let status = self
                .inner
                .matching_status()
                .await
                .map_err(BusError::zenoh)?;
            if status.matching() {
                return Ok(true);
            }
            if tokio::time::Instant::now() >= deadline {
                return Ok(false);
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    /// The key expression published on.
    pub fn key(&self) -> &str {
        self.inner.key_expr().as_str()
    }
}

/// Logs the `total`-th rejected message of a subscriber as a warning: the first ten, then every
/// thousandth (a flood of bad messages is counted in full, not logged in full).
pub fn log_rejected(key: &str, error: &DecodeError, total: u64) {
    if total <= 10 || total % 1000 == 0 {
        tracing::warn!(key, %error, reason = %error.reason(), rejected = total,
            "message rejected (counted) and skipped");
    }
}

/// Rejected messages of one subscriber, by reason (monotonic).
#[derive(Debug, Default)]
pub struct RejectCounts([AtomicU64; RejectReason::ALL.len()]);

impl RejectCounts {
    fn count(&self, reason: RejectReason) {
        let i = RejectReason::ALL
            .iter()
            .position(|r| *r == reason)
            .unwrap_or(0);
        self.0[i].fetch_add(1, Ordering::Relaxed);
    }

    /// Messages rejected for `reason`.
    pub fn get(&self, reason: RejectReason) -> u64 {
        let i = RejectReason::ALL
            .iter()
            .position(|r| *r == reason)
            .unwrap_or(0);
        self.0[i].load(Ordering::Relaxed)
    }

    /// Messages rejected for any reason.
    pub fn total(&self) -> u64 {
        self.0.iter().map(|c| c.load(Ordering::Relaxed)).sum()
    }

    /// Adds these decode-level rejections of a chunk subscriber to rt-core's chunk counters
    /// (which count what the inbox refuses): a payload of another type counts as `malformed`.
    pub fn add_to(&self, c: &mut RejectionCounters) {
        c.malformed += self.get(RejectReason::Malformed) + self.get(RejectReason::WrongType);
        c.unknown_version += self.get(RejectReason::UnknownVersion);
        c.non_finite += self.get(RejectReason::NonFinite);
        c.wrong_dimension += self.get(RejectReason::WrongDimension);
        c.out_of_range += self.get(RejectReason::OutOfRange);
    }
}

#[derive(Debug)]
enum Handler {
    Fifo(zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>),
    Ring(zenoh::pubsub::Subscriber<RingChannelHandler<Sample>>),
}

#[derive(Debug)]
struct RawSubscriber {
    handler: Handler,
    limits: DecodeLimits,
    rejected: Arc<RejectCounts>,
}

/// A received message with the key it arrived on.
#[derive(Debug, Clone, PartialEq)]
pub struct Received<M> {
    /// The decoded, validated message.
    pub msg: M,
    /// The key expression it was published on.
    pub key: String,
}

impl RawSubscriber {
    async fn recv(&self) -> Result<Sample, BusError> {
        match &self.handler {
            Handler::Fifo(s) => s.recv_async().await.map_err(|_| BusError::Closed),
            Handler::Ring(s) => s.recv_async().await.map_err(|_| BusError::Closed),
        }
    }

    fn try_recv(&self) -> Result<Option<Sample>, BusError> {
        match &self.handler {
            Handler::Fifo(s) => s.try_recv().map_err(|_| BusError::Closed),
            Handler::Ring(s) => s.try_recv().map_err(|_| BusError::Closed),
        }
    }

    fn recv_timeout(&self, timeout: Duration) -> Result<Option<Sample>, BusError> {
        match &self.handler {
            Handler::Fifo(s) => s.recv_timeout(timeout).map_err(|_| BusError::Closed),
            Handler::Ring(s) => s.recv_timeout(timeout).map_err(|_| BusError::Closed),
        }
    }

    /// Checks the envelope and decodes with `decode(type_name, payload, limits)`; counts and
    /// returns rejections.
    fn open<T>(
        &self,
        sample: &Sample,
        decode: impl FnOnce(&str, &[u8], DecodeLimits) -> Result<T, DecodeError>,
    ) -> Result<Received<T>, BusError> {
        let key = sample.key_expr().as_str();
        let attachment = sample.attachment().map(|a| a.to_bytes());
        let result = version::check_tag(attachment.as_deref().unwrap_or(&[]))
            .and_then(|type_name| decode(type_name, &sample.payload().to_bytes(), self.limits));
        match result {
            Ok(msg) => Ok(Received {
                msg,
                key: key.to_owned(),
            }),
            Err(error) => {
                self.rejected.count(error.reason());
                tracing::debug!(key, %error, "rejected message");
                Err(BusError::Rejected {
                    key: key.to_owned(),
                    error,
                })
            }
        }
    }
}

fn decode_typed<M: Message>(
    type_name: &str,
    payload: &[u8],
    limits: DecodeLimits,
) -> Result<M, DecodeError> {
    if type_name != M::DEF.name {
        return Err(DecodeError::WrongType {
            got: type_name.to_owned(),
            expected: M::DEF.name,
        });
    }
    vca_protocol::decode(payload, limits)
}

/// Receives messages of type `M`. A message that fails its envelope check, decoding or
/// validation is returned as [`BusError::Rejected`] and counted in [`Subscriber::rejected`]; the
/// subscriber stays usable.
#[derive(Debug)]
pub struct Subscriber<M> {
    raw: RawSubscriber,
    _message: PhantomData<fn() -> M>,
}

impl<M: Message> Subscriber<M> {
    /// The next message (waits); a rejected one is returned as [`BusError::Rejected`].
    pub async fn recv(&self) -> Result<Received<M>, BusError> {
        let sample = self.raw.recv().await?;
        self.raw.open(&sample, decode_typed::<M>)
    }

    /// The next valid message (waits). Rejected messages (undecodable, another version or
    /// type, a field out of range, a non-finite value, too long) are counted in
    /// [`Subscriber::rejected`], logged ([`log_rejected`]) and skipped, so that a subscriber
    /// loop survives whatever the network sends; the error is only [`BusError::Closed`].
    pub async fn next(&self) -> Result<Received<M>, BusError> {
        loop {
            match self.recv().await {
                Err(BusError::Rejected { key, error }) => {
                    log_rejected(&key, &error, self.rejected().total());
                }
                other => return other,
            }
        }
    }

    /// The next message if one is queued.
    pub fn try_recv(&self) -> Result<Option<Received<M>>, BusError> {
        match self.raw.try_recv()? {
            Some(s) => self.raw.open(&s, decode_typed::<M>).map(Some),
            None => Ok(None),
        }
    }

    /// The next message, waiting at most `timeout` (blocking: for threads without a runtime).
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Option<Received<M>>, BusError> {
        match self.raw.recv_timeout(timeout)? {
            Some(s) => self.raw.open(&s, decode_typed::<M>).map(Some),
            None => Ok(None),
        }
    }

    /// Rejections so far, by reason.
    pub fn rejected(&self) -> &RejectCounts {
        &self.raw.rejected
    }

    /// The rejection counters, shared: readable after the subscriber moved into a task.
    pub fn rejected_shared(&self) -> Arc<RejectCounts> {
        self.raw.rejected.clone()
    }
}

/// Receives camera frames (raw or compressed), newest only.
#[derive(Debug)]
pub struct CameraSubscriber {
    raw: RawSubscriber,
}

impl CameraSubscriber {
    /// The next frame (waits); a rejected one is returned as [`BusError::Rejected`].
    pub async fn recv(&self) -> Result<Received<CameraFrame>, BusError> {
        let sample = self.raw.recv().await?;
        self.raw.open(&sample, CameraFrame::decode)
    }

    /// The next valid frame (waits); rejected ones are counted, logged and skipped as
    /// [`Subscriber::next`] does.
    pub async fn next(&self) -> Result<Received<CameraFrame>, BusError> {
        loop {
            match self.recv().await {
                Err(BusError::Rejected { key, error }) => {
                    log_rejected(&key, &error, self.rejected().total());
                }
                other => return other,
            }
        }
    }

    /// The newest frame if one arrived since the last call.
    pub fn try_recv(&self) -> Result<Option<Received<CameraFrame>>, BusError> {
        match self.raw.try_recv()? {
            Some(s) => self.raw.open(&s, CameraFrame::decode).map(Some),
            None => Ok(None),
        }
    }

    /// Rejections so far, by reason.
    pub fn rejected(&self) -> &RejectCounts {
        &self.raw.rejected
    }
}
