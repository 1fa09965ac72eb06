//! A DDS participant on a chosen domain and interfaces, and typed readers and writers on it.

use std::net::IpAddr;

use rustdds::no_key::{DataReader, DataWriter};
use rustdds::{
    CDRDeserializerAdapter, CDRSerializerAdapter, DomainParticipant, DomainParticipantBuilder, QosPolicies,
    TopicKind,
};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::{DdsError, Result};

/// Where to speak DDS.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Network {
    /// The DDS domain id.
    pub domain: u16,
    /// Local interface addresses to use; empty: every interface. With `127.0.0.1` alone nothing
    /// leaves the host: discovery reaches peers by unicast SPDP to the well-known ports of
    /// 127.0.0.1 (rustdds' same-host loopback), and Linux's `lo` carries no multicast.
    pub interfaces: Vec<IpAddr>,
}

impl Network {
    /// Loopback only, on `domain`.
    pub fn loopback(domain: u16) -> Self {
        Self { domain, interfaces: vec![IpAddr::V4(std::net::Ipv4Addr::LOCALHOST)] }
    }

    /// A participant.
    pub fn participant(&self) -> Result<DomainParticipant> {
        let mut builder = DomainParticipantBuilder::new(self.domain).same_host_loopback(true);
        if !self.interfaces.is_empty() {
            builder = builder.with_only_networks(self.interfaces.iter().copied());
        }
        builder.build().map_err(|e| DdsError::Dds(format!("participant on domain {}: {e}", self.domain)))
    }
}

/// A reader of `T` (CDR) on `topic` registered as `type_name`.
pub type Reader<T> = DataReader<T, CDRDeserializerAdapter<T>>;
/// A writer of `T` (CDR, little endian).
pub type Writer<T> = DataWriter<T, CDRSerializerAdapter<T>>;

/// A reader of `T` on `topic`.
pub fn reader<T: DeserializeOwned + 'static>(
    participant: &DomainParticipant,
    topic: &str,
    type_name: &str,
    qos: &QosPolicies,
) -> Result<Reader<T>> {
    let err = |e: rustdds::dds::CreateError| DdsError::Dds(format!("reader of {topic}: {e}"));
    let t = participant.create_topic(topic.into(), type_name.into(), qos, TopicKind::NoKey).map_err(err)?;
    let subscriber = participant.create_subscriber(qos).map_err(err)?;
    subscriber.create_datareader_no_key_cdr::<T>(&t, Some(qos.clone())).map_err(err)
}

/// A writer of `T` on `topic`.
pub fn writer<T: Serialize>(
    participant: &DomainParticipant,
    topic: &str,
    type_name: &str,
    qos: &QosPolicies,
) -> Result<Writer<T>> {
    let err = |e: rustdds::dds::CreateError| DdsError::Dds(format!("writer of {topic}: {e}"));
    let t = participant.create_topic(topic.into(), type_name.into(), qos, TopicKind::NoKey).map_err(err)?;
    let publisher = participant.create_publisher(qos).map_err(err)?;
    publisher.create_datawriter_no_key_cdr::<T>(&t, Some(qos.clone())).map_err(err)
}

/// Everything waiting in `reader`, oldest first; samples that fail to decode are counted in
/// `bad` (rustdds reports them as read errors) and skipped.
pub fn drain<T: DeserializeOwned + 'static>(reader: &mut Reader<T>, bad: &mut u64) -> Vec<T> {
    drain_stamped(reader, bad).into_iter().map(|(value, _)| value).collect()
}

/// Like [`drain`], with each sample's source timestamp (when its writer wrote it), seconds since
/// the epoch.
pub fn drain_stamped<T: DeserializeOwned + 'static>(
    reader: &mut Reader<T>,
    bad: &mut u64,
) -> Vec<(T, Option<f64>)> {
    let mut out = Vec::new();
    loop {
        match reader.take_next_sample() {
            Ok(Some(sample)) => {
                let sent =
                    sample.sample_info().source_timestamp().map(|t| t.to_ticks() as f64 / 4_294_967_296.0);
                out.push((sample.into_value(), sent));
            }
            Ok(None) => break,
            Err(e) => {
                *bad += 1;
                tracing::warn!(error = %e, "a sample could not be read");
                // A decode error consumes the sample; an error that does not would repeat, so stop.
                if !matches!(e, rustdds::dds::ReadError::Deserialization { .. }) || out.len() > 10_000 {
                    break;
                }
            }
        }
    }
    out
}

/// Writes `value`, naming the topic in the error.
pub fn write<T: Serialize>(writer: &Writer<T>, value: T, topic: &str) -> Result<()> {
    writer.write(value, None).map_err(|e| DdsError::Dds(format!("write to {topic}: {e}")))
}
