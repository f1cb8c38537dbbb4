"""A client of the amod wire protocol for an outside fleet (docs/protocol.md).

- :mod:`amod_client.keys`: every key expression, as ``proto/src/keys.rs`` spells them;
- :mod:`amod_client.wire`: tagged publication (the message identity) and
  tagged, checked reception;
- :mod:`amod_client.city`: the city ``amod-sim network --export DIR`` writes;
- :mod:`amod_client.fleet`: the fleet's side of a run (ticks, snapshots,
  events, liveliness, targets), lockstep or without a clock.

The protobuf classes are in ``amod.v1`` (generated from ``proto/`` by
``scripts/generate.py``).
"""

from amod_client.keys import Keys
from amod_client.wire import encoding_of, tagged_put, decode_checked, RefusedSample

__all__ = ["Keys", "encoding_of", "tagged_put", "decode_checked", "RefusedSample"]
