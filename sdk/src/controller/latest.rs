//! A latest-value slot between two loops running at their own rates.
//!
//! The writer overwrites, the reader takes the newest: no queue grows when
//! one side is faster, and the reader always knows how old its value is
//! (the sequence number tells it whether anything new arrived).

use crate::sync::Mutex;

/// One value and how many have been published before it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Published<T> {
    /// The value.
    pub value: T,
    /// 1 for the first value published, then counting.
    pub seq: u64,
}

/// The slot. `T: Copy` keeps both sides allocation-free.
#[derive(Debug, Default)]
pub struct LatestValue<T: Copy> {
    slot: Mutex<Option<Published<T>>>,
}

impl<T: Copy> LatestValue<T> {
    /// An empty slot.
    pub fn new() -> Self {
        LatestValue {
            slot: Mutex::new(None),
        }
    }

    /// Replaces the value.
    pub fn publish(&self, value: T) {
        // A poisoned lock only means a writer panicked mid-assignment of a
        // Copy value: the slot is still a valid value, so keep going.
        let mut slot = self.slot.lock().unwrap_or_else(|e| e.into_inner());
        let seq = slot.map_or(1, |p| p.seq + 1);
        *slot = Some(Published { value, seq });
    }

    /// The newest value, if any was published.
    pub fn latest(&self) -> Option<Published<T>> {
        *self.slot.lock().unwrap_or_else(|e| e.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reader_sees_only_the_newest_value() {
        let slot = LatestValue::new();
        assert_eq!(slot.latest(), None);
        for v in 0..5 {
            slot.publish(v);
        }
        assert_eq!(slot.latest(), Some(Published { value: 4, seq: 5 }));
    }

    #[test]
    fn works_across_threads() {
        let slot = std::sync::Arc::new(LatestValue::new());
        let writer = {
            let slot = slot.clone();
            std::thread::spawn(move || (1..=1000u64).for_each(|v| slot.publish(v)))
        };
        let mut last = 0;
        while last < 1000 {
            if let Some(p) = slot.latest() {
                assert!(p.value >= last, "values never go back");
                assert_eq!(p.value, p.seq);
                last = p.value;
            }
        }
        writer.join().unwrap();
    }
}
