//! Which message a publication carries.
//!
//! Protobuf bytes do not say what they are: a `RegionVehicles` decodes as a
//! valid (empty) `RequestEvents`, and a node that took it would count a tick
//! without its requests. So every publication is tagged with its message's
//! full protobuf name in the Zenoh encoding, `application/protobuf` with the
//! name as schema:
//!
//! ```text
//! application/protobuf;amod.v1.RegionVehicles
//! ```
//!
//! and a receiver refuses (and counts) a sample tagged with another name,
//! or tagged with nothing: an untagged publication is refused rather than
//! accepted by its key, since the key alone is exactly what let the wrong
//! message through (any Zenoh client sets the encoding in one argument of
//! its `put`, docs/protocol.md "Message identity").
//!
//! The check works on the encoding's text form (what Zenoh's `Encoding`
//! displays and parses), so this crate needs no Zenoh.

use prost::Name;

/// The Zenoh encoding of every amod message (before the `;` and the schema).
pub const PROTOBUF_ENCODING: &str = "application/protobuf";

/// The encoding text a publication of `M` carries:
/// `application/protobuf;amod.v1.<M>`.
pub fn encoding_of<M: Name>() -> String {
    format!("{PROTOBUF_ENCODING};{}", M::full_name())
}

/// Why a sample's encoding does not name the message expected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IdentityError {
    /// The encoding is not `application/protobuf` with a message name.
    #[error(
        "the sample is not tagged as a protobuf message (Zenoh encoding `{found}`; expected `{PROTOBUF_ENCODING};{expected}`)"
    )]
    Untagged {
        /// Full name of the message expected.
        expected: String,
        /// The encoding found.
        found: String,
    },
    /// The encoding names another message.
    #[error("the sample is tagged as `{tagged}`, not as `{expected}`")]
    OtherMessage {
        /// Full name of the message expected.
        expected: String,
        /// The name the sample carries.
        tagged: String,
    },
}

impl IdentityError {
    /// A stable, short label for counting (never the peer's text, so that
    /// no publisher can mint reasons without bound).
    pub fn short(&self) -> &'static str {
        match self {
            Self::Untagged { .. } => {
                "untagged (Zenoh encoding must be application/protobuf;<message name>, docs/protocol.md)"
            }
            Self::OtherMessage { .. } => "another message type than the key carries",
        }
    }
}

/// Checks that `encoding` (the text form of a sample's Zenoh encoding)
/// names message `M`.
pub fn check<M: Name>(encoding: &str) -> Result<(), IdentityError> {
    let schema = encoding
        .strip_prefix(PROTOBUF_ENCODING)
        .and_then(|rest| rest.strip_prefix(';'))
        .filter(|schema| !schema.is_empty());
    let Some(schema) = schema else {
        return Err(IdentityError::Untagged {
            expected: M::full_name(),
            found: encoding.to_owned(),
        });
    };
    let named = schema
        .strip_prefix(M::PACKAGE)
        .and_then(|rest| rest.strip_prefix('.'))
        .is_some_and(|name| name == M::NAME);
    if named {
        Ok(())
    } else {
        Err(IdentityError::OtherMessage {
            expected: M::full_name(),
            tagged: schema.to_owned(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::v1::{RegionVehicles, RequestEvents, Tick};

    #[test]
    fn a_message_is_tagged_with_its_full_name() {
        assert_eq!(
            encoding_of::<RegionVehicles>(),
            "application/protobuf;amod.v1.RegionVehicles"
        );
        assert_eq!(check::<Tick>(&encoding_of::<Tick>()), Ok(()));
    }

    #[test]
    fn another_message_is_refused() {
        // The confusion protobuf alone cannot see: a snapshot on `requests`.
        assert_eq!(
            check::<RequestEvents>(&encoding_of::<RegionVehicles>()),
            Err(IdentityError::OtherMessage {
                expected: "amod.v1.RequestEvents".into(),
                tagged: "amod.v1.RegionVehicles".into(),
            })
        );
        // A name that only starts like the right one.
        assert!(check::<Tick>("application/protobuf;amod.v1.TickX").is_err());
        assert!(check::<Tick>("application/protobuf;amod.v2.Tick").is_err());
    }

    #[test]
    fn an_untagged_sample_is_refused() {
        for encoding in [
            "zenoh/bytes",
            "application/protobuf",
            "application/protobuf;",
            "",
            "amod.v1.Tick",
        ] {
            assert!(
                matches!(check::<Tick>(encoding), Err(IdentityError::Untagged { .. })),
                "{encoding:?} passed"
            );
        }
    }
}
