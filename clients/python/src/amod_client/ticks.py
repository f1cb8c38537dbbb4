"""The tick rule (docs/protocol.md, "Ticks"), read from the exported
``timing.json`` rather than copied: its one implementation is Rust's
``amod_proto::ticks``, and ``tests/golden/ticks.json`` keeps this reading
of it honest (``tests/test_ticks.py``, and the same file in ``cargo test``).

A timeline numbers ticks from an origin tick. A tick ends an upper step when
it lies a positive whole number of upper steps after the origin: the origin
ends none, the tick ``T_u / T_l`` after it ends the first. A tick ending step
``m`` begins step ``m + 1``.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Timeline:
    """Tick numbers from an origin tick ``first_seq``, whose upper step is
    ``first_step + 1`` (``first_step`` the step it would end)."""

    ticks_per_upper: int
    first_seq: int = 1
    first_step: int = 0
    warmup_ticks: int = 0

    def __post_init__(self):
        if self.ticks_per_upper < 1:
            raise ValueError("an upper step is at least one tick")

    @classmethod
    def of_run(cls, timing: dict) -> Timeline:
        """A fleet's run with its clock on the wire, from ``timing.json``
        (``ticks`` and ``warmup``)."""
        ticks = timing["ticks"]
        return cls(ticks_per_upper=ticks["ticks_per_upper_step"], first_seq=ticks["first_seq"],
                   first_step=0, warmup_ticks=timing["warmup"]["ticks"])

    @classmethod
    def wall(cls, ticks_per_upper: int) -> Timeline:
        """The nodes' own wall clocks: ticks from the Unix epoch."""
        return cls(ticks_per_upper=ticks_per_upper, first_seq=0)

    @classmethod
    def starting_at(cls, ticks_per_upper: int, first_seq: int) -> Timeline:
        """A fleet's run without a clock on the wire: numbered like the wall
        clocks, from one of their upper-step boundaries ``first_seq``."""
        return cls(ticks_per_upper=ticks_per_upper, first_seq=first_seq,
                   first_step=first_seq // ticks_per_upper)

    def next_boundary_after(self, seq: int) -> int:
        """The first upper-step boundary after tick ``seq`` (on the wall
        clock: where a fleet without a clock starts its run)."""
        return (seq // self.ticks_per_upper + 1) * self.ticks_per_upper

    def upper_step_ended(self, seq: int) -> int:
        """The upper step tick ``seq`` ends, 0 when it ends none."""
        k = seq - self.first_seq
        if k > 0 and k % self.ticks_per_upper == 0:
            return self.first_step + k // self.ticks_per_upper
        return 0

    def upper_step_at(self, seq: int) -> int:
        """The upper step in progress at tick ``seq``."""
        return self.first_step + max(seq - self.first_seq, 0) // self.ticks_per_upper + 1

    def is_warmup(self, seq: int) -> bool:
        """Whether tick ``seq`` lies in the warm-up."""
        return 0 <= seq - self.first_seq < self.warmup_ticks

    def nth(self, n: int) -> int:
        """The ``seq`` of the ``n``-th tick (from 1)."""
        return self.first_seq + n - 1
