//! A fixed-capacity history keyed by tick, allocated once: the delay lines of
//! the perception and of the anticipating response's y_tau.

use serde::{Deserialize, Serialize};

/// The last `capacity` values of a per-tick series, each stored with its tick
/// so that a stale slot is never mistaken for the wanted one.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TickRing<T> {
    slots: Vec<Option<(u64, T)>>,
}

/// A ring read back (a checkpoint) has at least one slot: one of none
/// would divide by zero at its first use (found by the fuzz target
/// `checkpoint`). A slot holding another tick than its place is harmless:
/// `get` compares the tick it holds.
impl<'de, T: Deserialize<'de>> Deserialize<'de> for TickRing<T> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        struct Raw<T> {
            slots: Vec<Option<(u64, T)>>,
        }
        let raw = Raw::deserialize(d)?;
        if raw.slots.is_empty() {
            return Err(serde::de::Error::custom("a tick ring without slots"));
        }
        Ok(Self { slots: raw.slots })
    }
}

impl<T: Copy> TickRing<T> {
    /// A history that holds the values of the last `capacity` ticks (at least 1).
    pub fn new(capacity: usize) -> Self {
        Self {
            slots: vec![None; capacity.max(1)],
        }
    }

    /// Stores the value of `tick`, replacing the one `capacity` ticks older.
    pub fn insert(&mut self, tick: u64, value: T) {
        let i = self.slot(tick);
        self.slots[i] = Some((tick, value));
    }

    /// The value of `tick`, if it was stored and not yet overwritten.
    pub fn get(&self, tick: u64) -> Option<T> {
        match self.slots[self.slot(tick)] {
            Some((t, v)) if t == tick => Some(v),
            _ => None,
        }
    }

    fn slot(&self, tick: u64) -> usize {
        // The modulus is below `slots.len()`, a usize, so the cast is lossless.
        (tick % self.slots.len() as u64) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tick_ring_without_slots_is_not_read_back() {
        let cfg = bincode::config::standard();
        let empty = bincode::serde::encode_to_vec(&TickRing::<u64> { slots: vec![] }, cfg)
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(bincode::serde::decode_from_slice::<TickRing<u64>, _>(&empty, cfg).is_err());
        let mut r = TickRing::new(2);
        r.insert(5, 50u64);
        let one = bincode::serde::encode_to_vec(&r, cfg).unwrap_or_else(|e| panic!("{e}"));
        let back = bincode::serde::decode_from_slice::<TickRing<u64>, _>(&one, cfg)
            .map(|(b, _)| b)
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back, r);
    }

    #[test]
    fn tick_ring_forgets_values_older_than_its_capacity() {
        let mut r = TickRing::new(3);
        for t in 0..5u64 {
            r.insert(t, t * 10);
        }
        assert_eq!(r.get(1), None);
        assert_eq!(r.get(2), Some(20));
        assert_eq!(r.get(4), Some(40));
        assert_eq!(r.get(7), None);
    }
}
