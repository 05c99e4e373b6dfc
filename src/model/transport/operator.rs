//! The light-transport operator: what the solvers, the optimisers and the viewer ask of
//! the form factors, whatever their storage.
//!
//! Everything that needs `F v` goes through [`LightTransport`], never through the storage,
//! so a scene can swap the dense reference for a compressed operator without the methods
//! noticing. Products serve R, G and B in one pass: at the paper's scale a product is bound
//! by memory bandwidth, so reading the operator once for three channels is what counts.

use crate::field::RgbField;

/// The form factors `F` as an operator on per-patch fields.
pub trait LightTransport: std::fmt::Debug + Send + Sync {
    /// Number of patches.
    fn n(&self) -> usize;

    /// Patch areas, when the operator is reciprocal for them (`A_x F_xy = A_y F_yx`):
    /// what lets the forward solve use conjugate gradients and the adjoint reuse it.
    fn areas(&self) -> Option<&[f64]>;

    /// `out[c] = F x[c]` for the three channels at once.
    ///
    /// # Panics
    /// If a vector's length is not [`n`](Self::n).
    fn apply_rgb(&self, x: [&[f64]; 3], out: [&mut [f64]; 3]);

    /// `out[c] = diag(A) F x[c]` (the symmetric exchange applied), for reciprocal
    /// operators; `None` when the operator is not known to be reciprocal.
    fn apply_exchange_rgb(&self, x: [&[f64]; 3], out: [&mut [f64]; 3]) -> Option<()>;

    /// Bytes the operator holds.
    fn stored_bytes(&self) -> usize;

    /// `F x` of a whole field.
    fn product(&self, x: &RgbField) -> RgbField {
        let mut out = RgbField::zeros(self.n());
        self.apply_rgb(x.channels(), out.channels_mut());
        out
    }

    /// Row sums: the fraction of the light leaving each patch that lands on the screens.
    fn row_sums(&self) -> Vec<f64> {
        let ones = vec![1.0; self.n()];
        let mut out = RgbField::zeros(self.n());
        self.apply_rgb([&ones, &ones, &ones], out.channels_mut());
        out[0].to_vec()
    }
}
