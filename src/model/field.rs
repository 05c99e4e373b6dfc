//! Per-patch colour quantities: radiosity, emission, reflectance, projector input.
//!
//! The model runs the three colour channels independently, and the solvers want each
//! channel as one contiguous vector (struct-of-arrays), so an [`RgbField`] is three vectors
//! of one value per patch. `field[c][x]` is channel `c` of patch `x`.

use std::ops::{Index, IndexMut};

/// One value per patch and colour channel, stored channel by channel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RgbField {
    channels: [Vec<f64>; 3],
}

impl RgbField {
    /// A field from its three channels.
    ///
    /// # Panics
    /// If the channels differ in length.
    pub fn from_channels(channels: [Vec<f64>; 3]) -> Self {
        assert!(
            channels[1].len() == channels[0].len() && channels[2].len() == channels[0].len(),
            "the three channels of a field must have one value per patch each"
        );
        Self { channels }
    }

    /// `n` patches of zero.
    pub fn zeros(n: usize) -> Self {
        Self::filled(n, [0.0; 3])
    }

    /// `n` patches of the same value per channel.
    pub fn filled(n: usize, value: [f64; 3]) -> Self {
        Self {
            channels: value.map(|v| vec![v; n]),
        }
    }

    /// `n` patches of `value(channel, patch)`.
    pub fn from_fn(n: usize, mut value: impl FnMut(usize, usize) -> f64) -> Self {
        Self {
            channels: std::array::from_fn(|c| (0..n).map(|x| value(c, x)).collect()),
        }
    }

    /// A field with the same value on every channel of a patch: `value(patch)`.
    pub fn grey(values: &[f64]) -> Self {
        Self {
            channels: std::array::from_fn(|_| values.to_vec()),
        }
    }

    /// Number of patches.
    pub fn len(&self) -> usize {
        self.channels[0].len()
    }

    /// Whether there are no patches.
    pub fn is_empty(&self) -> bool {
        self.channels[0].is_empty()
    }

    /// The three channels as slices (what the light-transport products take).
    pub fn channels(&self) -> [&[f64]; 3] {
        let [r, g, b] = &self.channels;
        [r, g, b]
    }

    /// The three channels as mutable slices.
    pub fn channels_mut(&mut self) -> [&mut [f64]; 3] {
        let [r, g, b] = &mut self.channels;
        [r, g, b]
    }

    /// The values of patch `x`, one per channel.
    pub fn at(&self, x: usize) -> [f64; 3] {
        std::array::from_fn(|c| self.channels[c][x])
    }

    /// `f(channel, patch, value)` of every entry.
    pub fn map(&self, mut f: impl FnMut(usize, usize, f64) -> f64) -> Self {
        Self::from_fn(self.len(), |c, x| f(c, x, self.channels[c][x]))
    }

    /// `f(channel, patch, self, other)` of every pair of entries.
    ///
    /// # Panics
    /// If the fields differ in length.
    pub fn zip_map(&self, other: &Self, mut f: impl FnMut(usize, usize, f64, f64) -> f64) -> Self {
        assert_eq!(self.len(), other.len(), "fields of different lengths");
        Self::from_fn(self.len(), |c, x| {
            f(c, x, self.channels[c][x], other.channels[c][x])
        })
    }

    /// Every entry multiplied by `factor` (e.g. radiosity to the 0–255 display scale).
    pub fn scaled(&self, factor: f64) -> Self {
        self.map(|_, _, v| v * factor)
    }

    /// Every value, channel by channel.
    pub fn values(&self) -> impl Iterator<Item = f64> + '_ {
        self.channels.iter().flatten().copied()
    }

    /// The field as an N x 3 row-major `f32` array times `scale` (the `.npy` layout).
    pub fn interleaved_f32(&self, scale: f64) -> Vec<f32> {
        (0..self.len())
            .flat_map(|x| (0..3).map(move |c| (self.channels[c][x] * scale) as f32))
            .collect()
    }
}

impl Index<usize> for RgbField {
    type Output = [f64];

    fn index(&self, channel: usize) -> &[f64] {
        &self.channels[channel]
    }
}

impl IndexMut<usize> for RgbField {
    fn index_mut(&mut self, channel: usize) -> &mut [f64] {
        &mut self.channels[channel]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_are_channel_then_patch() {
        let field = RgbField::from_fn(4, |c, x| (10 * c + x) as f64);
        assert_eq!(field.len(), 4);
        assert_eq!(field[2][3], 23.0);
        assert_eq!(field.at(1), [1.0, 11.0, 21.0]);
        assert_eq!(
            field.interleaved_f32(2.0)[..6],
            [0.0, 20.0, 40.0, 2.0, 22.0, 42.0]
        );
        let sum = field.zip_map(&field.scaled(-1.0), |_, _, a, b| a + b);
        assert!(sum.values().all(|v| v == 0.0));
    }

    #[test]
    #[should_panic(expected = "one value per patch")]
    fn ragged_channels_are_refused() {
        RgbField::from_channels([vec![0.0; 2], vec![0.0; 3], vec![0.0; 2]]);
    }
}
