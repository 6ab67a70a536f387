//! Weighted sampling of correspondence indices in O(1) per draw: Walker's alias method in
//! Vose's numerically stable construction (M. D. Vose, "A linear algorithm for generating
//! random numbers with a given distribution", IEEE TSE 1991).
//!
//! The table lives in buffers allocated once by [`AliasSampler::with_capacity`]; building it
//! and drawing from it never allocate.

use crate::rng::SplitMix64;

/// Why a table could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SamplerError {
    /// More items than the capacity given to [`AliasSampler::with_capacity`].
    CapacityExceeded,
    /// No item may be drawn (empty input, or every item invalid).
    NoValidItem,
}

/// An alias table over `0..len` with probabilities proportional to sanitized weights.
#[derive(Clone, Debug)]
pub struct AliasSampler {
    /// Acceptance probability of each column.
    accept: Vec<f64>,
    /// The other item of each column.
    alias: Vec<u32>,
    /// Normalized probability of drawing each item (sums to 1 over `0..len`).
    probability: Vec<f64>,
    /// Vose's two work stacks share this buffer: "small" grows up from 0, "large" down from
    /// the end; together they never hold more than `len` items.
    stacks: Vec<u32>,
    len: usize,
    num_positive: usize,
    uniform: bool,
}

impl AliasSampler {
    /// A sampler for up to `capacity` items (allocates its four buffers here, once).
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            accept: vec![0.0; capacity],
            alias: vec![0; capacity],
            probability: vec![0.0; capacity],
            stacks: vec![0; capacity],
            len: 0,
            num_positive: 0,
            uniform: true,
        }
    }

    /// Maximum number of items.
    pub fn capacity(&self) -> usize {
        self.accept.len()
    }

    /// Heap bytes held by the table.
    pub fn heap_bytes(&self) -> usize {
        self.capacity() * (2 * std::mem::size_of::<f64>() + 2 * std::mem::size_of::<u32>())
    }

    /// Number of items of the current table.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the current table is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Number of items with non-zero probability.
    pub fn num_positive(&self) -> usize {
        self.num_positive
    }

    /// Whether every drawable item has the same probability.
    pub fn is_uniform(&self) -> bool {
        self.uniform
    }

    /// Probability of drawing item `index` (0 outside the table).
    #[inline]
    pub fn probability(&self, index: usize) -> f64 {
        if index < self.len { self.probability[index] } else { 0.0 }
    }

    /// Builds the table over `0..len`. Item `i` gets weight `weights[i]` if `valid(i)` and
    /// the weight is finite and positive, else zero (zero, negative and NaN weights never
    /// draw; `None` means uniform). If no valid item has a positive weight, the valid items
    /// are drawn uniformly. Allocation-free.
    pub fn rebuild(
        &mut self,
        len: usize,
        weights: Option<&[f64]>,
        valid: impl Fn(usize) -> bool,
    ) -> Result<(), SamplerError> {
        if len > self.capacity() {
            return Err(SamplerError::CapacityExceeded);
        }
        self.len = 0;
        let sanitized = |i: usize| -> f64 {
            if !valid(i) {
                return 0.0;
            }
            match weights {
                None => 1.0,
                Some(w) => match w.get(i) {
                    Some(v) if v.is_finite() && *v > 0.0 => *v,
                    _ => 0.0,
                },
            }
        };
        // Scale by the largest weight first so that the sum cannot overflow.
        let mut max_weight = 0.0f64;
        for i in 0..len {
            max_weight = max_weight.max(sanitized(i));
        }
        let use_uniform = !(max_weight > 0.0);
        let weight = |i: usize| -> f64 {
            if use_uniform { if valid(i) { 1.0 } else { 0.0 } } else { sanitized(i) / max_weight }
        };
        let mut total = 0.0;
        let mut positive = 0;
        let mut first_weight = None;
        let mut uniform = true;
        for i in 0..len {
            let w = weight(i);
            self.probability[i] = w;
            if w > 0.0 {
                total += w;
                positive += 1;
                match first_weight {
                    None => first_weight = Some(w),
                    Some(f) => uniform &= f == w,
                }
            }
        }
        if positive == 0 || !(total > 0.0) {
            return Err(SamplerError::NoValidItem);
        }
        let n = len as f64;
        let mut small = 0usize; // stacks[..small]
        let mut large = len; // stacks[large..]
        for i in 0..len {
            self.probability[i] /= total;
            let scaled = self.probability[i] * n;
            self.accept[i] = scaled;
            self.alias[i] = i as u32;
            if scaled < 1.0 {
                self.stacks[small] = i as u32;
                small += 1;
            } else {
                large -= 1;
                self.stacks[large] = i as u32;
            }
        }
        while small > 0 && large < len {
            small -= 1;
            let s = self.stacks[small] as usize;
            let l = self.stacks[large] as usize;
            large += 1;
            self.alias[s] = l as u32;
            // Column s keeps its own mass; the rest of the column goes to l.
            self.accept[l] = (self.accept[l] + self.accept[s]) - 1.0;
            if self.accept[l] < 1.0 {
                self.stacks[small] = l as u32;
                small += 1;
            } else {
                large -= 1;
                self.stacks[large] = l as u32;
            }
        }
        // Leftovers are 1 up to rounding.
        for k in (0..small).chain(large..len) {
            let i = self.stacks[k] as usize;
            self.accept[i] = 1.0;
            self.alias[i] = i as u32;
        }
        self.len = len;
        self.num_positive = positive;
        self.uniform = uniform;
        Ok(())
    }

    /// Draws one item index. The table must be built (non-empty).
    #[inline]
    pub fn sample(&self, rng: &mut SplitMix64) -> u32 {
        debug_assert!(self.len > 0);
        let column = rng.below(self.len as u32) as usize;
        let coin = rng.next_f64();
        // `get` keeps this panic-free even if called on an empty table.
        match self.accept.get(column) {
            Some(&p) if coin < p => column as u32,
            Some(_) => self.alias[column],
            None => 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frequencies(sampler: &AliasSampler, draws: usize, seed: u64) -> Vec<f64> {
        let mut rng = SplitMix64::new(seed);
        let mut counts = vec![0usize; sampler.len()];
        for _ in 0..draws {
            counts[sampler.sample(&mut rng) as usize] += 1;
        }
        counts.iter().map(|c| *c as f64 / draws as f64).collect()
    }

    #[test]
    fn empirical_frequencies_match_weights() {
        let weights = [1.0, 2.0, 0.0, 7.0, 0.5, f64::NAN, -3.0, 4.5, f64::INFINITY, 1e-3];
        let mut sampler = AliasSampler::with_capacity(16);
        sampler.rebuild(weights.len(), Some(&weights), |_| true).unwrap();
        let total: f64 = weights.iter().filter(|w| w.is_finite() && **w > 0.0).sum();
        let draws = 400_000;
        let freq = frequencies(&sampler, draws, 1);
        for (i, w) in weights.iter().enumerate() {
            let expected = if w.is_finite() && *w > 0.0 { w / total } else { 0.0 };
            assert!((sampler.probability(i) - expected).abs() < 1e-12);
            // 5 sigma of a binomial proportion.
            let sigma = (expected * (1.0 - expected) / draws as f64).sqrt();
            assert!((freq[i] - expected).abs() <= 5.0 * sigma + 1e-9, "item {i}: {} vs {expected}", freq[i]);
        }
        assert_eq!(sampler.num_positive(), 6);
        assert!(!sampler.is_uniform());
    }

    #[test]
    fn degenerate_weights_fall_back_to_uniform_over_valid_items() {
        let mut sampler = AliasSampler::with_capacity(8);
        sampler.rebuild(6, Some(&[0.0, -1.0, f64::NAN, 0.0, 0.0, 0.0]), |i| i != 4).unwrap();
        assert!(sampler.is_uniform());
        assert_eq!(sampler.num_positive(), 5);
        assert_eq!(sampler.probability(4), 0.0);
        let freq = frequencies(&sampler, 100_000, 2);
        assert_eq!(freq[4], 0.0);
        for (i, f) in freq.iter().enumerate().filter(|(i, _)| *i != 4) {
            assert!((f - 0.2).abs() < 0.01, "item {i}: {f}");
        }
        sampler.rebuild(4, None, |_| true).unwrap();
        assert!(sampler.is_uniform());
        assert_eq!(sampler.rebuild(9, None, |_| true), Err(SamplerError::CapacityExceeded));
        assert_eq!(sampler.rebuild(3, None, |_| false), Err(SamplerError::NoValidItem));
        assert_eq!(sampler.rebuild(0, None, |_| true), Err(SamplerError::NoValidItem));
        // Huge weights do not overflow the normalisation.
        sampler.rebuild(2, Some(&[f64::MAX, f64::MAX / 2.0]), |_| true).unwrap();
        assert!((sampler.probability(0) - 2.0 / 3.0).abs() < 1e-12);
    }
}
