//! Reassembling ticks from their parts, written once for every node.
//!
//! A node acts on a tick (or an upper step) once it holds every part of it —
//! the tick itself, a snapshot, the request events, the reports of every
//! region — whatever order they arrive in. The [`Assembler`] keeps the parts
//! of each sequence number in a [`Slot`] of the node's own type and releases
//! slots strictly in order:
//!
//! - **lockstep**: the fleet waits for every answer, so nothing is lost; the
//!   oldest slot is waited for until it is complete;
//! - **live**: the fleet never waits and a message may be lost for good; an
//!   incomplete slot older than a complete one is *given up* (handed back to
//!   the node, which may still use what it holds), so that one loss cannot
//!   stall the node.
//!
//! A slot counts as a tick of the run only once it is *anchored* (for most
//! nodes: once it holds the tick message). Parts of a sequence number whose
//! anchor never comes are handed back as [`Next::Unanchored`] when a later
//! slot is released, never waited for: the node never saw that tick.
//!
//! Every refusal of a part is decided by [`Assembler::refuses`] (which
//! [`Assembler::slot`] asks): stale numbers, numbers more than [`WINDOW`]
//! past the last released one. Before anything is released, at most
//! [`FRESH_SLOTS`] numbers are held: a new one evicts the lowest held when
//! it is higher than all of them, else the highest. So the slots held stay
//! bounded whatever peers send, forged far-future numbers cannot keep a
//! fresh node from its run's first tick, and a node on its own clock keeps
//! its latest ticks while it waits for the fleet's first data. Which run a
//! part belongs to is decided before it gets here
//! ([`crate::RunGate`]): an assembler holds the parts of one run.

use std::collections::BTreeMap;

/// The parts of one sequence number a node has received so far.
pub trait Slot: Default {
    /// Whether the node knows this sequence number is a tick of the run (it
    /// holds the tick message, or whatever plays that part). Only anchored
    /// slots are waited for, released or given up.
    fn is_anchored(&self) -> bool {
        true
    }

    /// Whether every part is in: the slot can be released.
    fn is_complete(&self) -> bool;
}

/// How far past the last released sequence number a part may be: no single
/// message can push a node's notion of "now" ahead, and no far-future
/// parts pile up. 120 ticks is an hour at `T_l` = 30 s; a fleet in
/// lockstep is never more than one tick ahead, one in live mode a few.
pub const WINDOW: u64 = 120;

/// Sequence numbers a node that has released nothing yet holds at most. It
/// cannot tell real numbers from forged ones yet: a number lower than all
/// held evicts the highest (a real run's first tick is lower than anything
/// forged far ahead), a higher one the lowest (a node on its own clock
/// ticks on while it waits for the fleet). A slot can hold megabytes of
/// snapshot: 100 forged far-future snapshots cost a fresh node 4 slots, not
/// 100. (A peer forging faster than a real tick completes could still
/// evict it: a fresh node's first tick has no better defence.)
pub const FRESH_SLOTS: usize = 4;

/// Why a part was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refused {
    /// Its sequence number is already released or given up.
    Stale,
    /// Its sequence number is more than [`WINDOW`] past the last released
    /// one: forged, from another run, or from a fleet this node lost.
    Ahead,
}

impl Refused {
    /// The reason, as counted.
    pub fn reason(self) -> &'static str {
        match self {
            Refused::Stale => "stale",
            Refused::Ahead => "too far ahead of the node's tick",
        }
    }

    /// Counts a part the assembler would not take: a stale one is normal
    /// (a late message), counted in `stale`; one too far ahead, or one too
    /// many before the first tick, is refused and counted in `rejections`
    /// as `<part>: <why>`.
    pub fn count(self, part: &str, rejections: &crate::Rejections, stale: &mut u64) {
        match self {
            Refused::Stale => *stale += 1,
            other => rejections.count(format!("{part}: {}", other.reason())),
        }
    }
}

/// What [`Assembler::next`] hands back.
#[derive(Debug, Clone, PartialEq)]
pub enum Next<S> {
    /// The oldest slot, complete: act on it.
    Ready(u64, S),
    /// An incomplete slot given up in live mode, because a later slot is
    /// complete (its missing parts will not come).
    GivenUp(u64, S),
    /// The parts of a sequence number whose anchor never came, older than
    /// a slot being released: they can never make a tick (a node may still
    /// read them, e.g. request events that settle requests).
    Unanchored(u64, S),
}

/// Slots by sequence number, released in order.
#[derive(Debug, Clone)]
pub struct Assembler<S> {
    slots: BTreeMap<u64, S>,
    /// The last sequence number released or given up (0: none yet).
    released: u64,
}

impl<S: Slot> Default for Assembler<S> {
    fn default() -> Self {
        Self::new()
    }
}

impl<S: Slot> Assembler<S> {
    /// An empty assembler: every sequence number from 1 on is open.
    pub fn new() -> Self {
        Self::after(0)
    }

    /// An empty assembler whose sequence numbers up to `released` are
    /// already over (a node resuming from a saved state).
    pub fn after(released: u64) -> Self {
        Self {
            slots: BTreeMap::new(),
            released,
        }
    }

    /// The last sequence number released or given up (0: none yet).
    pub fn released(&self) -> u64 {
        self.released
    }

    /// Why a part of `seq` would be refused, if it would (for a node that
    /// must decide before it builds the part).
    pub fn refuses(&self, seq: u64) -> Option<Refused> {
        if seq <= self.released {
            Some(Refused::Stale)
        } else if self.released > 0 && seq - self.released > WINDOW {
            Some(Refused::Ahead)
        } else {
            None
        }
    }

    /// The slot of `seq`, to add a part to (created empty if needed);
    /// refused when `seq` is already over. Before anything is released, a
    /// new slot beyond [`FRESH_SLOTS`] evicts the lowest one held if it is
    /// higher than all of them, else the highest.
    pub fn slot(&mut self, seq: u64) -> Result<&mut S, Refused> {
        if let Some(refused) = self.refuses(seq) {
            return Err(refused);
        }
        if self.released == 0 && self.slots.len() >= FRESH_SLOTS && !self.slots.contains_key(&seq) {
            let highest = self.slots.keys().next_back().copied().unwrap_or(0);
            if seq > highest {
                self.slots.pop_first();
            } else {
                self.slots.pop_last();
            }
        }
        Ok(self.slots.entry(seq).or_default())
    }

    /// The slot of `seq`, if it holds anything.
    pub fn get(&self, seq: u64) -> Option<&S> {
        self.slots.get(&seq)
    }

    /// The oldest anchored slot, complete or not.
    pub fn oldest(&self) -> Option<(u64, &S)> {
        self.slots
            .iter()
            .find(|(_, s)| s.is_anchored())
            .map(|(&seq, s)| (seq, s))
    }

    /// Whether an anchored slot later than `seq` is complete (in live mode,
    /// what `seq` still lacks will not come).
    pub fn overtaken(&self, seq: u64) -> bool {
        self.slots
            .range(seq.saturating_add(1)..)
            .any(|(_, s)| s.is_anchored() && s.is_complete())
    }

    /// The next thing to act on, in sequence order: once the oldest
    /// anchored slot can go (it is complete, or in `live` mode a later
    /// complete slot has overtaken it), first the unanchored parts older
    /// than it, then the slot itself (ready or given up). `None`: wait for
    /// more parts.
    pub fn next(&mut self, live: bool) -> Option<Next<S>> {
        let (seq, slot) = self.oldest()?;
        let complete = slot.is_complete();
        if !(complete || (live && self.overtaken(seq))) {
            return None;
        }
        if let Some((&first, _)) = self.slots.first_key_value()
            && first < seq
        {
            let orphan = self.slots.remove(&first)?;
            self.released = first;
            return Some(Next::Unanchored(first, orphan));
        }
        let slot = self.take(seq)?;
        Some(if complete {
            Next::Ready(seq, slot)
        } else {
            Next::GivenUp(seq, slot)
        })
    }

    /// Removes `seq` and returns its slot, dropping whatever older sequence
    /// numbers hold; every later one stays open. For a node that releases
    /// slots on a rule of its own (after [`oldest`](Self::oldest) and
    /// [`overtaken`](Self::overtaken)).
    pub fn take(&mut self, seq: u64) -> Option<S> {
        if seq <= self.released {
            return None;
        }
        let slot = self.slots.remove(&seq);
        // Older numbers are over; numbers past the window (taken while the
        // node had released nothing) are dropped, so that a forged far-future
        // slot can neither be released later nor overtake real ones.
        self.slots.retain(|&s, _| s > seq && s - seq <= WINDOW);
        self.released = seq;
        slot
    }

    /// Forgets every slot, keeping the released mark (a node that stops
    /// serving, or starts its state again).
    pub fn clear(&mut self) {
        self.slots.clear();
    }

    /// Slots held (for bounds in tests and stats).
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether no slot is held.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tick that needs its tick message and two parts.
    #[derive(Debug, Default, Clone, PartialEq)]
    struct Parts {
        tick: bool,
        a: bool,
        b: bool,
    }

    impl Slot for Parts {
        fn is_anchored(&self) -> bool {
            self.tick
        }
        fn is_complete(&self) -> bool {
            self.tick && self.a && self.b
        }
    }

    fn add(asm: &mut Assembler<Parts>, seq: u64, part: char) -> Result<(), Refused> {
        let slot = asm.slot(seq)?;
        match part {
            't' => slot.tick = true,
            'a' => slot.a = true,
            _ => slot.b = true,
        }
        Ok(())
    }

    const ALL: Parts = Parts {
        tick: true,
        a: true,
        b: true,
    };

    #[test]
    fn a_slot_is_released_once_complete_whatever_the_order() -> Result<(), Refused> {
        let mut asm = Assembler::new();
        add(&mut asm, 1, 'b')?;
        add(&mut asm, 1, 'a')?;
        assert_eq!(asm.next(false), None, "no tick yet");
        add(&mut asm, 1, 't')?;
        assert_eq!(asm.next(false), Some(Next::Ready(1, ALL)));
        assert_eq!(asm.released(), 1);
        assert_eq!(add(&mut asm, 1, 'a'), Err(Refused::Stale));
        Ok(())
    }

    #[test]
    fn lockstep_waits_for_the_oldest_and_live_gives_it_up() -> Result<(), Refused> {
        for live in [false, true] {
            let mut asm = Assembler::new();
            add(&mut asm, 1, 't')?;
            add(&mut asm, 1, 'a')?;
            for part in ['t', 'a', 'b'] {
                add(&mut asm, 2, part)?;
            }
            let next = asm.next(live);
            if live {
                let lost = Parts {
                    tick: true,
                    a: true,
                    b: false,
                };
                assert_eq!(next, Some(Next::GivenUp(1, lost)));
                assert_eq!(asm.next(live), Some(Next::Ready(2, ALL)));
            } else {
                assert_eq!(next, None, "lockstep never skips a tick");
                add(&mut asm, 1, 'b')?;
                assert_eq!(asm.next(live), Some(Next::Ready(1, ALL)));
                assert_eq!(asm.next(live), Some(Next::Ready(2, ALL)));
            }
            assert_eq!(asm.next(live), None);
        }
        Ok(())
    }

    #[test]
    fn parts_without_their_tick_are_dropped_not_given_up() -> Result<(), Refused> {
        let mut asm = Assembler::new();
        // Tick 1's message is lost; its parts came.
        add(&mut asm, 1, 'a')?;
        add(&mut asm, 1, 'b')?;
        for part in ['t', 'a', 'b'] {
            add(&mut asm, 2, part)?;
        }
        assert_eq!(asm.oldest().map(|(s, _)| s), Some(2));
        let orphan = Parts {
            tick: false,
            a: true,
            b: true,
        };
        assert_eq!(asm.next(false), Some(Next::Unanchored(1, orphan)));
        assert_eq!(asm.next(false), Some(Next::Ready(2, ALL)));
        assert!(asm.is_empty());
        assert_eq!(add(&mut asm, 1, 'a'), Err(Refused::Stale));
        Ok(())
    }

    #[test]
    fn a_resumed_assembler_refuses_what_is_over() {
        let mut asm: Assembler<Parts> = Assembler::after(7);
        assert_eq!(add(&mut asm, 7, 't'), Err(Refused::Stale));
        assert_eq!(add(&mut asm, 8, 't'), Ok(()));
        assert_eq!(asm.oldest().map(|(s, _)| s), Some(8));
        assert!(!asm.overtaken(7), "slot 8 is not complete");
    }

    #[test]
    fn no_far_future_message_moves_the_node_or_piles_up() -> Result<(), Refused> {
        for live in [false, true] {
            let mut asm = Assembler::new();
            // Before anything is released a far-future number is held (a
            // fresh node cannot tell), but only the lowest few.
            add(&mut asm, u64::MAX, 'a')?;
            add(&mut asm, 1_000_000_000_000, 'a')?;
            for seq in 0..WINDOW {
                let _ = add(&mut asm, 2_000_000_000_000 + seq, 'a');
            }
            assert_eq!(asm.len(), FRESH_SLOTS);
            // Higher than all held: the lowest goes (a node on its own
            // clock keeps its latest ticks).
            add(&mut asm, 3_000_000_000_000, 'a')?;
            assert_eq!(asm.len(), FRESH_SLOTS);
            assert!(asm.get(3_000_000_000_000).is_some());
            // The real run's tick is lower: it evicts the highest.
            assert_eq!(add(&mut asm, 5, 'a'), Ok(()));
            assert_eq!(asm.len(), FRESH_SLOTS);
            assert!(asm.get(5).is_some());
            assert!(asm.get(3_000_000_000_000).is_none());
            asm.clear();
            add(&mut asm, u64::MAX, 'a')?;
            // The real run's first tick is released; the forged slot goes.
            for part in ['t', 'a', 'b'] {
                add(&mut asm, 1, part)?;
            }
            assert_eq!(asm.next(live), Some(Next::Ready(1, ALL)));
            assert!(asm.is_empty(), "the far slot is dropped at release");
            // From now on only the window is open.
            assert_eq!(add(&mut asm, 1 + WINDOW + 1, 't'), Err(Refused::Ahead));
            assert_eq!(add(&mut asm, u64::MAX, 't'), Err(Refused::Ahead));
            add(&mut asm, 1 + WINDOW, 'a')?;
            for part in ['t', 'a', 'b'] {
                add(&mut asm, 2, part)?;
            }
            assert_eq!(asm.next(live), Some(Next::Ready(2, ALL)));
            assert_eq!(asm.released(), 2);
        }
        Ok(())
    }

    #[test]
    fn a_complete_forged_slot_ahead_cannot_overtake_real_ticks() -> Result<(), Refused> {
        let mut asm = Assembler::new();
        for part in ['t', 'a', 'b'] {
            add(&mut asm, 1, part)?;
        }
        assert_eq!(asm.next(true), Some(Next::Ready(1, ALL)));
        // Three forged complete slots far ahead: refused, so tick 2 (still
        // incomplete) is not given up in live mode.
        for part in ['t', 'a', 'b'] {
            assert_eq!(add(&mut asm, 1_000_000_000_000, part), Err(Refused::Ahead));
        }
        add(&mut asm, 2, 't')?;
        assert!(!asm.overtaken(2));
        assert_eq!(asm.next(true), None);
        Ok(())
    }
}
