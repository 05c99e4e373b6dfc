//! Which light-transport operator a scene uses: the dense reference ([`FormFactors`]) for
//! small scenes, the compressed hierarchical matrix ([`CompressedTransport`]) for rooms.
//! Both come from the same pair integrator; [`Operator`] is what the pipeline holds and
//! what everything downstream sees as a [`LightTransport`].

use serde::Serialize;

use super::compressed::{self, CompressedTransport};
use super::form_factor;
use super::matrix::FormFactors;
use super::operator::LightTransport;
use super::visibility::OcclusionScene;
use crate::field::RgbField;
use crate::geometry::PatchTable;
use crate::progress::{Cancelled, Progress};

/// Patch count from which a scene that does not choose gets the compressed operator. At the
/// paper's 5,040 patches the compressed products are already several times faster than the
/// packed dense ones, and the difference is far below the solver's tolerance; below a few
/// thousand patches the dense matrix is small and exact.
pub const COMPRESSED_FROM: usize = 4000;

/// How the form factors are to be stored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OperatorChoice {
    /// Every pair's exchange, packed (memory grows with N^2).
    Dense,
    /// Near field exact, far field as low-rank blocks to relative `tolerance`.
    Compressed {
        /// Relative Frobenius error of each far-field block.
        tolerance: f64,
    },
}

impl OperatorChoice {
    /// The default for `patches` patches.
    pub fn automatic(patches: usize) -> Self {
        if patches >= COMPRESSED_FROM {
            Self::Compressed {
                tolerance: compressed::DEFAULT_TOLERANCE,
            }
        } else {
            Self::Dense
        }
    }

    /// The name reports use: `dense` or `compressed`.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Dense => "dense",
            Self::Compressed { .. } => "compressed",
        }
    }

    /// Estimated bytes the operator of `patches` patches will hold (`occluded`: the scene
    /// has occluders), for the memory check before anything is built.
    pub fn estimated_bytes(&self, patches: u64, occluded: bool) -> u128 {
        match self {
            Self::Dense => FormFactors::dense_bytes(patches),
            Self::Compressed { tolerance } => {
                compressed::estimated_bytes(patches, occluded, *tolerance)
            }
        }
    }
}

/// What an operator is and holds: the figures `report.json` and `bench --json` give.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OperatorInfo {
    /// `dense` or `compressed`.
    pub kind: &'static str,
    /// The far-field tolerance (compressed only).
    pub tolerance: Option<f64>,
    /// Bytes held.
    pub bytes: usize,
    /// Blocks stored exactly (compressed only).
    pub near_blocks: usize,
    /// Blocks stored as low-rank factors (compressed only).
    pub far_blocks: usize,
    /// Cluster pairs found to exchange nothing (compressed only).
    pub empty_blocks: usize,
    /// Largest rank of a far block (compressed only).
    pub max_rank: usize,
    /// Mean rank of the far blocks (compressed only).
    pub mean_rank: f64,
}

/// The form factors of a scene, stored as chosen.
#[derive(Clone, Debug)]
pub enum Operator {
    /// The dense reference.
    Dense(FormFactors),
    /// The hierarchical matrix.
    Compressed(CompressedTransport),
}

impl Operator {
    /// Computes the form factors of `patches` (with `occlusion`'s visibility) as `choice`
    /// says; `progress` counts and can cancel.
    pub fn build(
        patches: &PatchTable,
        occlusion: Option<&OcclusionScene>,
        choice: OperatorChoice,
        progress: &Progress,
    ) -> Result<Self, Cancelled> {
        Ok(match choice {
            OperatorChoice::Dense => {
                Self::Dense(form_factor::compute(patches, occlusion, progress)?)
            }
            OperatorChoice::Compressed { tolerance } => Self::Compressed(
                CompressedTransport::build(patches, occlusion, tolerance, progress)?,
            ),
        })
    }

    /// What it is and holds.
    pub fn info(&self) -> OperatorInfo {
        match self {
            Self::Dense(dense) => OperatorInfo {
                kind: "dense",
                tolerance: None,
                bytes: dense.stored_bytes(),
                near_blocks: 0,
                far_blocks: 0,
                empty_blocks: 0,
                max_rank: 0,
                mean_rank: 0.0,
            },
            Self::Compressed(compressed) => {
                let stats = compressed.stats();
                OperatorInfo {
                    kind: "compressed",
                    tolerance: Some(stats.tolerance),
                    bytes: compressed.stored_bytes(),
                    near_blocks: stats.near_blocks,
                    far_blocks: stats.far_blocks,
                    empty_blocks: stats.empty_blocks,
                    max_rank: stats.max_rank,
                    mean_rank: stats.mean_rank,
                }
            }
        }
    }

    /// The whole matrix F, dense and row-major (`N^2` floats: check the size first).
    pub fn to_dense(&self) -> Vec<f32> {
        match self {
            Self::Dense(dense) => dense.to_dense(),
            Self::Compressed(compressed) => compressed.to_dense(),
        }
    }

    fn inner(&self) -> &dyn LightTransport {
        match self {
            Self::Dense(dense) => dense,
            Self::Compressed(compressed) => compressed,
        }
    }
}

impl LightTransport for Operator {
    fn n(&self) -> usize {
        self.inner().n()
    }

    fn areas(&self) -> Option<&[f64]> {
        self.inner().areas()
    }

    fn apply_rgb(&self, x: [&[f64]; 3], out: [&mut [f64]; 3]) {
        self.inner().apply_rgb(x, out);
    }

    fn apply_exchange_rgb(&self, x: [&[f64]; 3], out: [&mut [f64]; 3]) -> Option<()> {
        self.inner().apply_exchange_rgb(x, out)
    }

    fn stored_bytes(&self) -> usize {
        self.inner().stored_bytes()
    }

    fn product(&self, x: &RgbField) -> RgbField {
        self.inner().product(x)
    }

    fn row_sums(&self) -> Vec<f64> {
        self.inner().row_sums()
    }
}
