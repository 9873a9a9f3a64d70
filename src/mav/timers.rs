//! When each vehicle of a swarm next has timer work, kept so that a pass
//! visits only the vehicles due. A swarm of hundreds wakes every few
//! milliseconds for some vehicle's telemetry; visiting all of them each
//! time was a sizeable part of a real-time run (at 250 vehicles, waking a
//! fifth as often saved about 2 points of a core, roughly 250 ns a vehicle
//! per wake-up, most of it on vehicles with nothing to do).
//!
//! A min-heap with lazy deletion: every change of a vehicle's due time
//! pushes an entry, and entries that no longer match `due` are dropped when
//! they reach the top. The top is therefore never later than the true
//! earliest due time, so a wake-up is never missed (at worst one is early).

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use crate::mav::time::Micros;

#[derive(Debug, Clone, Default)]
pub struct Timers {
    /// Each vehicle's next due time (link µs); 0 means "visit on the next pass".
    due: Vec<Micros>,
    heap: BinaryHeap<Reverse<(Micros, usize)>>,
    /// A reused buffer for `take_due`.
    taken: Vec<usize>,
}

impl Timers {
    /// `n` vehicles, all due at once.
    pub fn new(n: usize) -> Timers {
        let mut t = Timers {
            due: vec![0; n],
            heap: BinaryHeap::with_capacity(2 * n),
            taken: Vec::new(),
        };
        (0..n).for_each(|i| t.heap.push(Reverse((0, i))));
        t
    }

    /// Vehicle `i` next has work at `at` (`None`: only when touched again).
    pub fn set(&mut self, i: usize, at: Option<Micros>) {
        let at = at.unwrap_or(Micros::MAX);
        if self.due[i] != at {
            self.due[i] = at;
            if at != Micros::MAX {
                self.heap.push(Reverse((at, i)));
            }
        }
        // A vehicle touched every step while its next timer is far off
        // leaves a stale entry per step; past a bound the heap is rebuilt
        // from `due`, one entry per vehicle, so memory stays O(n).
        if self.heap.len() > 4 * self.due.len() + 64 {
            self.heap = (self.due.iter().enumerate())
                .filter(|(_, &at)| at != Micros::MAX)
                .map(|(i, &at)| Reverse((at, i)))
                .collect();
        }
    }

    /// Entries in the heap, stale ones included.
    #[cfg(test)]
    fn queued(&self) -> usize {
        self.heap.len()
    }

    /// Something reached vehicle `i` (a message, a step): visit it on the
    /// next pass whatever its timers say.
    pub fn touch(&mut self, i: usize) {
        self.set(i, Some(0));
    }

    pub fn touch_all(&mut self) {
        (0..self.due.len()).for_each(|i| self.touch(i));
    }

    /// The vehicles due at `now`, in index order (the order a full pass
    /// would visit them), each once. The caller visits them and `set`s
    /// their next due times.
    pub fn take_due(&mut self, now: Micros) -> Vec<usize> {
        let mut out = std::mem::take(&mut self.taken);
        out.clear();
        while let Some(&Reverse((at, i))) = self.heap.peek() {
            if at > now {
                break;
            }
            self.heap.pop();
            if self.due[i] == at {
                // Pushed again only by `set` after the visit.
                self.due[i] = Micros::MAX;
                out.push(i);
            }
        }
        out.sort_unstable();
        out
    }

    /// Gives back the buffer `take_due` returned.
    pub fn give_back(&mut self, v: Vec<usize>) {
        self.taken = v;
    }

    /// A time no later than the earliest due time, if any vehicle has one.
    pub fn poll(&self) -> Option<Micros> {
        self.heap.peek().map(|Reverse((at, _))| *at)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_new_set_is_all_due_then_only_what_is_set() {
        let mut t = Timers::new(3);
        assert_eq!(t.take_due(0), vec![0, 1, 2]);
        assert_eq!(t.poll(), None);
        t.set(2, Some(50));
        t.set(0, Some(70));
        assert_eq!(t.poll(), Some(50));
        assert!(t.take_due(49).is_empty());
        assert_eq!(t.take_due(60), vec![2]);
        t.touch(1);
        assert_eq!(t.take_due(60), vec![1]);
        assert_eq!(t.take_due(100), vec![0]);
    }

    #[test]
    fn touching_every_step_keeps_the_heap_bounded() {
        let mut t = Timers::new(250);
        let mut now = 0;
        for _ in 0..10_000 {
            t.touch_all();
            let due = t.take_due(now);
            for &i in &due {
                // A timer far off, the same after every visit.
                t.set(i, Some(1_000_000_000));
            }
            t.give_back(due);
            now += 100_000;
            assert!(t.queued() <= 4 * 250 + 64 + 1);
        }
        assert_eq!(t.poll(), Some(1_000_000_000));
    }

    #[test]
    fn a_moved_due_time_counts_only_where_it_is_now() {
        let mut t = Timers::new(1);
        t.take_due(0);
        t.set(0, Some(100));
        t.set(0, Some(300));
        // The stale entry at 100 may wake the caller early, but is not due.
        assert_eq!(t.poll(), Some(100));
        assert!(t.take_due(200).is_empty());
        assert_eq!(t.poll(), Some(300));
        t.set(0, None);
        assert!(t.take_due(u64::MAX - 1).is_empty());
    }

    proptest! {
        /// Against the plain scan it replaces: after any sequence of sets
        /// and touches, the vehicles due at `now` are exactly those whose
        /// last due time is at most `now`, and `poll` never comes after the
        /// earliest of them.
        #[test]
        fn equals_a_full_scan(
            ops in proptest::collection::vec((0usize..6, proptest::option::of(0u64..1000), 0u64..1000), 1..80)
        ) {
            let mut t = Timers::new(6);
            let mut due: Vec<Option<u64>> = vec![Some(0); 6];
            for (i, at, now) in ops {
                if let Some(p) = t.poll() {
                    let min = due.iter().flatten().min().copied();
                    prop_assert!(min.is_none_or(|m| p <= m));
                }
                let want: Vec<usize> = (0..6).filter(|&j| due[j].is_some_and(|d| d <= now)).collect();
                let got = t.take_due(now);
                prop_assert_eq!(&got, &want);
                for &j in &got {
                    due[j] = None;
                }
                t.give_back(got);
                t.set(i, at);
                due[i] = at;
                prop_assert!(t.queued() <= 4 * 6 + 64 + 1);
            }
        }
    }
}
