//! Experience replay: a ring of the newest transitions, allocated once at
//! its full capacity so memory is fixed for the whole run (the paper: 10^6).

use rand::Rng;

pub struct Replay {
    dim: usize,
    capacity: usize,
    /// Next slot to write.
    head: usize,
    len: usize,
    s: Vec<f32>,
    s2: Vec<f32>,
    a: Vec<u8>,
    r: Vec<f32>,
    /// Discount applied to the bootstrap value: gamma^n for an n-step return.
    disc: Vec<f32>,
}

/// One sampled minibatch, in contiguous rows.
#[derive(Default, Debug, Clone)]
pub struct Batch {
    pub s: Vec<f32>,
    pub s2: Vec<f32>,
    pub a: Vec<u8>,
    pub r: Vec<f32>,
    pub disc: Vec<f32>,
}

impl Replay {
    pub fn new(capacity: usize, dim: usize) -> Replay {
        assert!(capacity > 0);
        Replay {
            dim,
            capacity,
            head: 0,
            len: 0,
            s: vec![0.0; capacity * dim],
            s2: vec![0.0; capacity * dim],
            a: vec![0; capacity],
            r: vec![0.0; capacity],
            disc: vec![0.0; capacity],
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    pub fn capacity(&self) -> usize {
        self.capacity
    }
    /// Bytes held by the buffers.
    pub fn bytes(&self) -> usize {
        (self.s.len() + self.s2.len() + self.r.len() + self.disc.len()) * 4 + self.a.len()
    }

    /// Stores a transition, overwriting the oldest once full. `r` is the
    /// (possibly n-step) return and `disc` the discount of the bootstrap.
    pub fn push(&mut self, s: &[f32], a: u8, r: f32, disc: f32, s2: &[f32]) {
        let d = self.dim;
        let h = self.head;
        self.s[h * d..(h + 1) * d].copy_from_slice(s);
        self.s2[h * d..(h + 1) * d].copy_from_slice(s2);
        self.a[h] = a;
        self.r[h] = r;
        self.disc[h] = disc;
        self.head = (h + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// Draws `n` transitions uniformly (with replacement) into `out`.
    pub fn sample(&self, n: usize, rng: &mut impl Rng, out: &mut Batch) {
        out.s.clear();
        out.s2.clear();
        out.a.clear();
        out.r.clear();
        out.disc.clear();
        self.sample_more(n, rng, out);
    }

    /// Draws `n` more transitions, appended after the rows `out` holds.
    pub fn sample_more(&self, n: usize, rng: &mut impl Rng, out: &mut Batch) {
        assert!(self.len > 0, "sampling an empty replay memory");
        let d = self.dim;
        for _ in 0..n {
            let i = rng.random_range(0..self.len);
            out.s.extend_from_slice(&self.s[i * d..(i + 1) * d]);
            out.s2.extend_from_slice(&self.s2[i * d..(i + 1) * d]);
            out.a.push(self.a[i]);
            out.r.push(self.r[i]);
            out.disc.push(self.disc[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_keeps_the_newest() {
        let mut r = Replay::new(3, 1);
        for i in 0..5 {
            r.push(&[i as f32], 0, i as f32, 0.9, &[0.0]);
        }
        assert_eq!(r.len(), 3);
        let mut rng = crate::core::rng::stream(0, "t", 0);
        let mut b = Batch::default();
        r.sample(200, &mut rng, &mut b);
        let mut seen: Vec<i32> = b.r.iter().map(|x| *x as i32).collect();
        seen.sort();
        seen.dedup();
        assert_eq!(seen, vec![2, 3, 4]);
        assert_eq!(r.bytes(), (3 + 3 + 3 + 3) * 4 + 3);
    }
}
