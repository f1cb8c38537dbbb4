"""The message identity, through a real (local) Zenoh session."""

import time
import unittest

import zenoh

from amod.v1 import clock_pb2, control_pb2, fleet_pb2
from amod_client import Keys, RefusedSample, decode_checked, encoding_of, tagged_put
from amod_client.fleet import session_config


class Identity(unittest.TestCase):
    def test_the_encoding_names_the_message(self):
        self.assertEqual(str(encoding_of(fleet_pb2.RegionVehicles)),
                         "application/protobuf;amod.v1.RegionVehicles")

    def test_a_sample_of_another_type_or_untagged_is_refused(self):
        keys = Keys("py-wire")
        with zenoh.open(session_config()) as session:
            sub = session.declare_subscriber(keys.clock())
            tick = clock_pb2.Tick(seq=3, epoch=1_765_000_000_000_000)
            tagged_put(session, keys.clock(), tick)
            tagged_put(session, keys.clock(), control_pb2.TargetBatch(tick_seq=3))
            session.put(keys.clock(), tick.SerializeToString())
            samples = []
            deadline = time.monotonic() + 5
            while len(samples) < 3 and time.monotonic() < deadline:
                sample = sub.try_recv()
                if sample is None:
                    time.sleep(0.01)
                else:
                    samples.append(sample)
            self.assertEqual(len(samples), 3)
            self.assertEqual(decode_checked(samples[0], clock_pb2.Tick), tick)
            for refused in samples[1:]:
                with self.assertRaises(RefusedSample):
                    decode_checked(refused, clock_pb2.Tick)

    def test_keys_match_the_rust_ones(self):
        keys = Keys("test-1")
        self.assertEqual(keys.region_vehicles(3), "amod/test-1/region/3/vehicles")
        self.assertEqual(keys.region_of("amod/test-1/region/4/targets"), 4)
        self.assertEqual(keys.alive("coverage", "2"), "amod/test-1/alive/coverage/2")
        with self.assertRaises(ValueError):
            Keys("a/b")


if __name__ == "__main__":
    unittest.main()
