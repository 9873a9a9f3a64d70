//! A formation sampled on the control grid: what every controller and the
//! reward read, so the expression evaluator never runs in a loop.

use super::Formation;
use crate::core::sim::Vec2;

/// Slot trajectories of one formation sampled on the control grid, with
/// velocity and acceleration by central differences on that grid. Built
/// once per formation and shared (read-only) by every episode, policy and
/// thread that uses it, so the expression evaluator never runs in a loop.
#[derive(Debug, Clone)]
pub struct SlotTrack {
    pub dt: f64,
    pub t0: f64,
    pub slots: usize,
    /// Samples per slot: k = 0..len.
    pub len: usize,
    pos: Vec<Vec2>,
    vel: Vec<Vec2>,
    acc: Vec<Vec2>,
}

impl SlotTrack {
    pub fn new(f: &Formation, t0: f64, dt: f64, len: usize) -> SlotTrack {
        let n = f.vehicles;
        let mut pos = Vec::with_capacity(n * len);
        let mut vel = Vec::with_capacity(n * len);
        let mut acc = Vec::with_capacity(n * len);
        for i in 0..n {
            // Samples k = -1 ..= len so that every k in 0..len has both neighbours.
            let p: Vec<Vec2> = (0..len + 2)
                .map(|j| f.position(i, t0 + (j as f64 - 1.0) * dt))
                .collect();
            for k in 0..len {
                let (a, b, c) = (p[k], p[k + 1], p[k + 2]);
                pos.push(b);
                vel.push((c - a) / (2.0 * dt));
                acc.push((c - 2.0 * b + a) / (dt * dt));
            }
        }
        SlotTrack {
            dt,
            t0,
            slots: n,
            len,
            pos,
            vel,
            acc,
        }
    }

    #[inline]
    fn idx(&self, slot: usize, k: usize) -> usize {
        slot * self.len + k.min(self.len - 1)
    }
    /// Slot position at step `k` (held at the last sample beyond the end).
    #[inline]
    pub fn pos(&self, slot: usize, k: usize) -> Vec2 {
        self.pos[self.idx(slot, k)]
    }
    #[inline]
    pub fn vel(&self, slot: usize, k: usize) -> Vec2 {
        self.vel[self.idx(slot, k)]
    }
    #[inline]
    pub fn acc(&self, slot: usize, k: usize) -> Vec2 {
        self.acc[self.idx(slot, k)]
    }
    /// All positions of one slot, k = 0..len.
    pub fn path(&self, slot: usize) -> &[Vec2] {
        &self.pos[slot * self.len..(slot + 1) * self.len]
    }
    /// The same track turned by `quarter_turns` x 90 degrees about the
    /// origin and then shifted by `shift`. Quarter turns are exact (no
    /// rounding) and map the five actions onto themselves, so they are a
    /// symmetry of the dynamics; any other angle is not.
    pub fn moved(&self, quarter_turns: u8, shift: Vec2) -> SlotTrack {
        let turn = |v: Vec2| match quarter_turns % 4 {
            0 => v,
            1 => Vec2::new(-v.y, v.x),
            2 => -v,
            _ => Vec2::new(v.y, -v.x),
        };
        SlotTrack {
            pos: self.pos.iter().map(|&p| turn(p) + shift).collect(),
            vel: self.vel.iter().map(|&v| turn(v)).collect(),
            acc: self.acc.iter().map(|&a| turn(a)).collect(),
            ..*self
        }
    }

    /// Mean slot position at step k.
    pub fn centre(&self, k: usize) -> Vec2 {
        let mut c = Vec2::zeros();
        for i in 0..self.slots {
            c += self.pos(i, k);
        }
        c / self.slots as f64
    }
}
