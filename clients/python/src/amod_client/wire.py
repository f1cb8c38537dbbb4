"""Message identity on the wire (docs/protocol.md, "Message identity").

Every publication carries its message's full protobuf name in the Zenoh
encoding, ``application/protobuf;amod.v1.<Message>``; the nodes refuse (and
count) a sample tagged with another name, or with none.
"""

import zenoh
from google.protobuf.message import DecodeError, Message

PROTOBUF = "application/protobuf"


class RefusedSample(Exception):
    """A sample that is not the message expected (or does not decode)."""


def encoding_of(message_class) -> zenoh.Encoding:
    """The encoding a publication of ``message_class`` carries."""
    return zenoh.Encoding.APPLICATION_PROTOBUF.with_schema(message_class.DESCRIPTOR.full_name)


def tagged_put(session: zenoh.Session, key: str, message: Message) -> None:
    """Publishes ``message`` on ``key``, tagged with its name."""
    session.put(key, message.SerializeToString(), encoding=encoding_of(type(message)))


def decode_checked(sample: zenoh.Sample, message_class):
    """The sample as ``message_class``: refused (``RefusedSample``) when it is
    tagged with another name, not tagged, or does not decode."""
    expected = f"{PROTOBUF};{message_class.DESCRIPTOR.full_name}"
    found = str(sample.encoding)
    if found != expected:
        raise RefusedSample(f"{sample.key_expr}: tagged {found!r}, expected {expected!r}")
    message = message_class()
    try:
        message.ParseFromString(sample.payload.to_bytes())
    except DecodeError as error:
        raise RefusedSample(f"{sample.key_expr}: does not decode: {error}") from error
    return message
