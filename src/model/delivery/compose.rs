//! Native-resolution compensation: the input of every projector pixel, chosen so that the
//! light the image delivers is the light the patch-level solution promises, with the
//! target's detail finer than the patches on top.
//!
//! The patch-level optimisation decides the coating and each patch's light (its emission
//! `E_x = r_x D_x`, `D_x` the direct irradiance). A pixel at a point `y` of patch `x` then
//! aims at the radiosity `B(y) + T(y) - T~(y)`: the patch solution interpolated to the
//! point plus the target's detail there (the sharp target `T` at the viewer's resolution
//! less its patch-level interpolation `T~`). With the reflectance `r(y)` from the LEDs and
//! the inter-reflected light `H = F B` interpolated, the direct irradiance it needs is
//! `(B(y) + T(y) - T~(y)) / r(y) - H(y)`. The detail does not change how much light a
//! patch gets: every patch's pixels are shifted together (the same irradiance added to
//! each, clipped to what the projector can do) until their flux, shared among the patches
//! their footprints cover, is the patch's `A_x D_x` (a monotone equation per patch, solved
//! by regula falsi, with a few sweeps for the pixels two patches share).
//!
//! The images are quantised to 8 bits, and the light they deliver is integrated back onto
//! the patches. Where it differs from what the patches were composed for (clipping that no
//! shift could absorb, quantisation), the patch solution takes the delivered light, the
//! radiosity is solved again, and the images are composed again for it, until the two
//! agree, or a pass no longer brings them closer (the 8-bit floor): the delivered radiosity
//! is what the report's `delivered_mse` measures.

use rayon::prelude::*;

use super::footprint::ProjectorFootprints;
use crate::devices::{CoatingField, ProjectorModel, UvField};
use crate::field::RgbField;
use crate::geometry::PatchTable;
use crate::imaging::Camera;
use crate::imaging::render::{bilinear, interpolate, sample, taps};
use crate::transport::LightTransport;
use crate::transport::radiosity::{self, SolveError, SolveReport, SolverOptions};
use crate::transport::visibility::OcclusionScene;

/// Bytes the delivery holds per projector pixel at its peak, while it composes an image,
/// for memory estimates; each of the pixel's shares of the patches adds
/// [`HELD_PER_SHARE`]. Per pixel: its centre hit, its footprint and the start of its
/// shares, its terms and their flux total, its wanted light, the balance's offsets and the
/// exact balance's shifts (three channels, then merged), and its 8-bit image.
pub const HELD_PER_PIXEL: usize = size_of::<Option<crate::imaging::render::Hit>>()
    + size_of::<Option<super::PixelFootprint>>()
    + size_of::<u32>()
    + size_of::<Option<PixelTerms>>()
    + size_of::<f64>()
    + size_of::<Option<Wanted>>()
    + 3 * size_of::<[f64; 3]>()
    + size_of::<[u8; 3]>();

/// Bytes per share of a pixel's light in a patch: the share, the same in the list of the
/// patch's pixels, and at most one entry in the patch's list of neighbours.
pub const HELD_PER_SHARE: usize = 2 * size_of::<(u32, f32)>() + size_of::<u32>();

/// Passes of composition and agreement at most.
const MAX_PASSES: usize = 4;
/// Agreement: the largest change of any patch's emission, relative to the largest emission.
/// 8-bit images cannot do much better than a quarter of a percent (a step of the input is up
/// to a few percent of a dark pixel's light), so that is the floor.
const AGREEMENT: f64 = 2.5e-3;
/// A pass that leaves the disagreement above this fraction of the previous pass's has hit
/// the floor of what the 8-bit images can do (with several projectors overlapping, their
/// rounding adds up above [`AGREEMENT`]): further passes cost as much and change nothing.
const STALL: f64 = 0.9;
/// Gauss–Seidel sweeps of the patch balance at most.
const SWEEPS: usize = 200;
/// The balance is reached when a sweep changes no coefficient by more than this fraction
/// of the largest.
const BALANCE: f64 = 1e-6;
/// Gauss–Seidel sweeps of the exact (clipped) balance at most.
const EXACT_SWEEPS: usize = 20;
/// The exact balance is reached when every patch's flux is within this fraction of its own
/// (a patch that cannot reach it, all its pixels at a bound, keeps what it can get).
const BALANCE_FLUX: f64 = 1e-4;
/// Regula falsi steps per patch and sweep of the exact balance.
const FALSE_POSITION_STEPS: usize = 60;

/// The screens, the devices and the LED state the light depends on.
#[derive(Clone, Copy)]
pub struct LightScene<'a> {
    /// The patches.
    pub patches: &'a PatchTable,
    /// The form factors.
    pub transport: &'a dyn LightTransport,
    /// The projectors.
    pub projectors: &'a [ProjectorModel],
    /// Their pixels' footprints, in the same order.
    pub footprints: &'a [ProjectorFootprints],
    /// The LEDs' UV illuminance of the solution, between patch centres.
    pub uv: &'a UvField,
    /// The coating's reflectance between patch centres (its steady state under `uv` for a
    /// still; what the UV history left for a movie's frame).
    pub coating: &'a CoatingField,
    /// Occluders, which cast the projectors' shadows.
    pub occlusion: Option<&'a OcclusionScene>,
}

/// Everything the composition reads.
#[derive(Clone, Copy)]
pub struct DeliveryInputs<'a> {
    /// The scene's light.
    pub scene: LightScene<'a>,
    /// Forward-solver settings.
    pub solver: SolverOptions,
    /// Each projector's share of every patch's direct light, per channel (the blend's
    /// split of the patch solution; they sum to 1 on every patch a projector reaches).
    pub shares: &'a [RgbField],
    /// The patch-level target `B~`.
    pub target: &'a RgbField,
    /// The viewer camera the target is defined for.
    pub viewer: &'a Camera,
    /// The target at the viewer's resolution, in radiosity units, row-major.
    pub image: &'a [[f64; 3]],
}

/// An 8-bit image for one projector, row-major from the top-left, gamma-encoded once.
#[derive(Clone, Debug, PartialEq)]
pub struct ProjectorImage {
    /// Width and height.
    pub resolution: (u32, u32),
    /// RGB per pixel.
    pub pixels: Vec<[u8; 3]>,
}

impl ProjectorImage {
    /// The fraction of full white each channel of pixel `i` emits, with `response` the
    /// projector's [`response_table`].
    pub fn light(&self, response: &ResponseTable, i: usize) -> [f64; 3] {
        self.pixels[i].map(|v| response[usize::from(v)])
    }
}

/// A projector's response to each 8-bit input: the fraction of full white it emits.
pub type ResponseTable = [f64; 256];

/// `projector`'s [`ResponseTable`]: an image has millions of pixels, its inputs only 256
/// values.
pub fn response_table(projector: &ProjectorModel) -> ResponseTable {
    std::array::from_fn(|v| projector.response(v as f64 / 255.0))
}

/// What the projectors' images deliver.
#[derive(Clone, Debug)]
pub struct Delivery {
    /// One image per projector, in scene order.
    pub images: Vec<ProjectorImage>,
    /// The emission the images deliver, integrated over every patch.
    pub emission: RgbField,
    /// The radiosity of that emission (what the screen shows, at patch level).
    pub radiosity: RgbField,
    /// The solve that gave it.
    pub report: SolveReport,
    /// Passes of composition run.
    pub passes: usize,
    /// The last pass's largest change of a patch's emission, relative to the largest: how
    /// far the last images are from the light they were composed for.
    pub disagreement: f64,
    /// The largest difference between a patch's delivered emission and the emission of
    /// the patch solution delivery started from, relative to that solution's largest: how
    /// far the images are from what the method promised (clipping that no pixel could
    /// absorb shows here, not in [`Delivery::disagreement`], which later passes shrink).
    pub departure: f64,
}

impl Delivery {
    /// Whether the last images delivered the light they were composed for (to 8-bit
    /// precision) within the passes allowed. It does not say the light is the method's:
    /// see [`Delivery::departure`].
    pub fn agreed(&self) -> bool {
        self.disagreement < AGREEMENT
    }
}

/// Composes the projector images for a patch-level solution (`reflectance`, `emission`,
/// `radiosity`) and brings the two into agreement.
pub fn deliver(
    inputs: &DeliveryInputs,
    reflectance: &RgbField,
    emission: &RgbField,
    radiosity: &RgbField,
) -> Result<Delivery, SolveError> {
    let n = inputs.scene.patches.len();
    let reached: Vec<bool> = (0..n)
        .map(|x| inputs.shares.iter().any(|s| (0..3).any(|c| s[c][x] > 0.0)))
        .collect();
    let pixels: Vec<ProjectorPixels> = (0..inputs.scene.projectors.len())
        .map(|p| ProjectorPixels::new(inputs, p, &reached))
        .collect();
    let promised = emission;
    let mut emission = emission.clone();
    let mut radiosity = radiosity.clone();
    let mut passes = 0;
    let mut previous = f64::INFINITY;
    loop {
        passes += 1;
        let indirect = inputs.scene.transport.product(&radiosity);
        let state = PatchState {
            reflectance,
            emission: &emission,
            radiosity: &radiosity,
            indirect: &indirect,
        };
        let images: Vec<ProjectorImage> = (0..inputs.scene.projectors.len())
            .map(|p| compose(inputs, p, &state, &pixels[p]))
            .collect();
        let delivered = delivered_emission(inputs, &images, reflectance);
        let disagreement = relative_change(&delivered, &emission);
        let (solved, report) = radiosity::forward(
            inputs.scene.transport,
            reflectance,
            &delivered,
            Some(&radiosity),
            &inputs.solver,
        )?;
        emission = delivered;
        radiosity = solved;
        let stalled = disagreement > STALL * previous;
        previous = disagreement;
        if disagreement < AGREEMENT || stalled || passes == MAX_PASSES {
            let departure = relative_change(&emission, promised);
            return Ok(Delivery {
                images,
                emission,
                radiosity,
                report,
                passes,
                disagreement,
                departure,
            });
        }
    }
}

/// The largest change of any value from `from` to `to`, relative to the largest of `from`.
fn relative_change(to: &RgbField, from: &RgbField) -> f64 {
    let peak = from.values().fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    to.values()
        .zip(from.values())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
        / peak
}

/// The patch solution a pass composes for.
struct PatchState<'a> {
    reflectance: &'a RgbField,
    emission: &'a RgbField,
    radiosity: &'a RgbField,
    indirect: &'a RgbField,
}

/// What a projector's pixels bring to every pass of the composition. It depends on the
/// geometry, the coating, the blend and the target, not on the patch solution a pass
/// composes for, so it is found once per delivery.
struct ProjectorPixels<'a> {
    patches: &'a PatchTable,
    footprints: &'a ProjectorFootprints,
    /// Per pixel, `None` where its light reaches no patch.
    terms: Vec<Option<PixelTerms>>,
    /// For every patch, the pixels that give it light, with their shares.
    of_patches: Vec<Vec<(u32, f32)>>,
    /// Per pixel, the part of its flux that lands on patches (its shares' sum).
    totals: Vec<f64>,
    /// The patches that share a pixel with each patch: those to look at again when its
    /// shift changes in the exact balance.
    neighbours: Vec<Vec<u32>>,
    /// Row x of the smooth balance's matrix (see [`balance`]).
    rows: Vec<BalanceRow>,
    /// The patches whose rows Gauss–Seidel may update (see [`BalanceRow::dominant`]).
    dominant: Vec<usize>,
}

/// One pixel's part in the composition, apart from the patch solution and its footprint.
#[derive(Clone, Copy)]
struct PixelTerms {
    /// The projector's share of the direct light there, per channel.
    share: [f64; 3],
    /// The coating's reflectance there.
    reflectance: [f64; 3],
    /// The target's detail there: the sharp target less its patch-level interpolation
    /// (none where the viewer does not see the point).
    detail: [f64; 3],
}

/// Row x of the smooth balance's matrix `M`: `M_xx` and the other `(y, M_xy)`.
struct BalanceRow {
    diagonal: f64,
    others: SparseRow,
}

impl BalanceRow {
    /// Whether Gauss–Seidel may update this row: where pixels are larger than patches (near
    /// a dome's pole) the row is not dominant and the iteration could swing; the exact
    /// balance handles those.
    fn dominant(&self) -> bool {
        let others: f64 = self.others.iter().map(|(_, m)| m.abs()).sum();
        self.diagonal > 0.0 && self.diagonal >= others
    }
}

impl<'a> ProjectorPixels<'a> {
    fn new(inputs: &DeliveryInputs<'a>, p: usize, reached: &[bool]) -> Self {
        let footprints = &inputs.scene.footprints[p];
        let patches = inputs.scene.patches;
        let n = patches.len();
        let (vw, vh) = inputs.viewer.resolution;
        let totals: Vec<f64> = (0..footprints.pixels.len())
            .map(|i| {
                footprints
                    .shares(i)
                    .iter()
                    .map(|&(_, s)| f64::from(s))
                    .sum()
            })
            .collect();
        let terms: Vec<Option<PixelTerms>> = footprints
            .pixels
            .par_iter()
            .zip(&totals)
            .map(|(footprint, &total)| {
                let f = footprint.as_ref()?;
                if total <= 0.0 {
                    return None;
                }
                let smooth_target = sample(patches, inputs.target, &f.hit);
                let sharp_target = inputs
                    .viewer
                    .sees_front(f.position, f.normal)
                    .then(|| inputs.viewer.project(f.position))
                    .flatten()
                    .map(|(px, py)| bilinear(inputs.image, vw, vh, px, py));
                Some(PixelTerms {
                    share: share_at(patches, &inputs.shares[p], reached, f),
                    reflectance: inputs
                        .scene
                        .coating
                        .at(f.hit.surface as usize, f.hit.u, f.hit.v),
                    detail: std::array::from_fn(|c| {
                        sharp_target.map_or(0.0, |t| t[c] - smooth_target[c])
                    }),
                })
            })
            .collect();
        let of_patches = footprints.pixels_of_patches(n);
        let neighbours = (0..n)
            .into_par_iter()
            .map(|x| {
                let mut near: Vec<u32> = of_patches[x]
                    .iter()
                    .flat_map(|&(i, _)| footprints.shares(i as usize).iter().map(|&(y, _)| y))
                    .filter(|&y| y as usize != x)
                    .collect();
                near.sort_unstable();
                near.dedup();
                near
            })
            .collect();
        // Row x of M: the flux patch x receives per unit of each coefficient.
        let rows = (0..n)
            .into_par_iter()
            .map(|x| {
                let mut row: SparseRow = Vec::with_capacity(9);
                for &(i, s) in &of_patches[x] {
                    let i = i as usize;
                    let (Some(_), Some(f)) = (&terms[i], &footprints.pixels[i]) else {
                        continue;
                    };
                    let share = f64::from(s) * f.flux;
                    for (y, weight) in taps(patches, &f.hit) {
                        let value = share * weight / f.gain;
                        match row.iter_mut().find(|(z, _)| *z == y) {
                            Some((_, m)) => *m += value,
                            None => row.push((y, value)),
                        }
                    }
                }
                let diagonal = row.iter().find(|(y, _)| *y == x).map_or(0.0, |(_, m)| *m);
                row.retain(|(y, _)| *y != x);
                BalanceRow {
                    diagonal,
                    others: row,
                }
            })
            .collect::<Vec<BalanceRow>>();
        let dominant = (0..n).filter(|&x| rows[x].dominant()).collect();
        Self {
            patches,
            footprints,
            terms,
            of_patches,
            totals,
            neighbours,
            rows,
            dominant,
        }
    }
}

/// One pixel in the composition: its wanted fraction of full white per channel, its
/// full-white flux and irradiance.
#[derive(Clone, Copy)]
struct Wanted {
    fraction: [f64; 3],
    flux: f64,
    gain: f64,
}

impl Wanted {
    /// The fraction of full white of channel `c` with `offset` irradiance added, clipped
    /// to what the projector can do.
    fn fraction_with(&self, c: usize, offset: f64, black: f64) -> f64 {
        (self.fraction[c] + offset / self.gain).clamp(black, 1.0)
    }
}

/// The image of projector `p`.
fn compose(
    inputs: &DeliveryInputs,
    p: usize,
    state: &PatchState,
    pixels: &ProjectorPixels,
) -> ProjectorImage {
    let projector = &inputs.scene.projectors[p];
    let footprints = &inputs.scene.footprints[p];
    let patches = inputs.scene.patches;
    let wanted = wanted_fractions(pixels, state);
    let n = patches.len();
    // The flux each patch must get from this projector: its share of the patch's light.
    let share = &inputs.shares[p];
    let patch_flux: Vec<[f64; 3]> = (0..n)
        .map(|x| {
            std::array::from_fn(|c| {
                patches.areas[x] * state.emission[c][x] / state.reflectance[c][x] * share[c][x]
            })
        })
        .collect();
    let correction = balance(pixels, &wanted, &patch_flux);
    // The smooth correction leaves what clipping adds or takes; a shift per patch (the same
    // irradiance added to each of its pixels, solved against the clipped flux) restores
    // every patch's flux exactly.
    let mut wanted = wanted;
    for (w, offset) in wanted.iter_mut().zip(&correction.offsets) {
        if let Some(w) = w {
            for c in 0..3 {
                w.fraction[c] += offset[c] / w.gain;
            }
        }
    }
    let shifts = exact_balance(pixels, &wanted, &patch_flux, projector.black_level);
    let pixels = wanted
        .par_iter()
        .zip(&shifts)
        .map(|(w, offset)| {
            let Some(w) = w else {
                return [0; 3];
            };
            std::array::from_fn(|c| {
                let fraction = w.fraction_with(c, offset[c], projector.black_level);
                (projector.input_for_response(fraction) * 255.0).round() as u8
            })
        })
        .collect();
    ProjectorImage {
        resolution: footprints.resolution,
        pixels,
    }
}

/// One row of a sparse matrix: `(column, value)` pairs.
type SparseRow = Vec<(usize, f64)>;

/// The smooth correction of a projector's pixels: per pixel, the irradiance added to its
/// wanted light (a field interpolated between patch centres like every other per-patch
/// field, so that it adds no edges of its own).
struct Correction {
    offsets: Vec<[f64; 3]>,
}

/// Finds the smooth correction `delta(y) = sum_x c_x phi_x(y)` (`phi_x` the bilinear hat of
/// patch x) that gives every patch `patch_flux` from the pixels whose footprints cover it,
/// before clipping: the linear system `M c = e`, `M_xy` the flux patch x receives per unit
/// of `c_y`, `e_x` the patch's missing flux. `M` is diagonally dominant (a hat puts 9/16 of
/// itself on its own patch), so Gauss–Seidel converges. Clipping is not balanced here: the
/// light it adds or removes is measured afterwards, and the patch solution takes it.
fn balance(
    pixels: &ProjectorPixels,
    wanted: &[Option<Wanted>],
    patch_flux: &[[f64; 3]],
) -> Correction {
    let n = patch_flux.len();
    let missing: Vec<[f64; 3]> = pixels
        .of_patches
        .par_iter()
        .zip(patch_flux)
        .map(|(members, target)| {
            let mut flux = [0.0; 3];
            for &(i, s) in members {
                let Some(w) = &wanted[i as usize] else {
                    continue;
                };
                let share = f64::from(s) * w.flux;
                for c in 0..3 {
                    flux[c] += share * w.fraction[c];
                }
            }
            std::array::from_fn(|c| target[c] - flux[c])
        })
        .collect();
    let mut coefficients = vec![[0.0f64; 3]; n];
    for _ in 0..SWEEPS {
        let mut change = 0.0f64;
        let mut size = 0.0f64;
        for x in pixels.dominant.iter().copied() {
            let row = &pixels.rows[x];
            for c in 0..3 {
                let off: f64 = row
                    .others
                    .iter()
                    .map(|&(y, m)| m * coefficients[y][c])
                    .sum();
                let next = (missing[x][c] - off) / row.diagonal;
                change = change.max((next - coefficients[x][c]).abs());
                size = size.max(next.abs());
                coefficients[x][c] = next;
            }
        }
        if change <= BALANCE * size.max(f64::MIN_POSITIVE) {
            break;
        }
    }
    let offsets = pixels
        .terms
        .par_iter()
        .zip(&pixels.footprints.pixels)
        .map(|(t, f)| match (t, f) {
            (Some(_), Some(f)) => {
                let taps = taps(pixels.patches, &f.hit);
                std::array::from_fn(|c| taps.iter().map(|&(x, w)| w * coefficients[x][c]).sum())
            }
            _ => [0.0; 3],
        })
        .collect();
    Correction { offsets }
}

/// Per pixel, the shifts (share-weighted over its patches) under which every patch gets
/// `patch_flux` after clipping: per patch a monotone equation in its own shift, solved with
/// the others held; Gauss–Seidel over the patches (in order: where pixels are larger than
/// patches, as near a dome's pole, no colouring keeps neighbours apart), the three
/// channels at once.
fn exact_balance(
    pixels: &ProjectorPixels,
    wanted: &[Option<Wanted>],
    patch_flux: &[[f64; 3]],
    black: f64,
) -> Vec<[f64; 3]> {
    let n = patch_flux.len();
    let (totals, pixels_of_patches, neighbours) =
        (&pixels.totals, &pixels.of_patches, &pixels.neighbours);
    let per_channel: Vec<Vec<f64>> = (0..3)
        .into_par_iter()
        .map(|c| {
            let mut shift = vec![0.0f64; n];
            let mut pixel_shift = vec![0.0f64; wanted.len()];
            let mut dirty = vec![true; n];
            for _ in 0..EXACT_SWEEPS {
                let mut worst = 0.0f64;
                let mut members = Vec::new();
                for x in 0..n {
                    if !std::mem::take(&mut dirty[x]) {
                        continue;
                    }
                    let (next, miss) = shift_patch(
                        &mut members,
                        &pixels_of_patches[x],
                        wanted,
                        &pixel_shift,
                        totals,
                        shift[x],
                        c,
                        black,
                        patch_flux[x][c],
                    );
                    worst = worst.max(miss);
                    if next != shift[x] {
                        for &(i, s) in &pixels_of_patches[x] {
                            let i = i as usize;
                            pixel_shift[i] += f64::from(s) / totals[i] * (next - shift[x]);
                        }
                        shift[x] = next;
                        for &y in &neighbours[x] {
                            dirty[y as usize] = true;
                        }
                    }
                }
                if worst < BALANCE_FLUX || !dirty.contains(&true) {
                    break;
                }
            }
            pixel_shift
        })
        .collect();
    (0..wanted.len())
        .map(|i| std::array::from_fn(|c| per_channel[c][i]))
        .collect()
}

/// One pixel in a patch's exact balance: its flux weight there, its wanted fraction, its
/// gain, and its shift as a function of the patch's: `rest + ours * shift`.
type Member = (f64, f64, f64, f64, f64);

/// The shift of patch x (irradiance added to each of its pixels) that gives it `target`
/// flux in channel `c` after clipping, with `current` every pixel's present shift and `own`
/// the patch's present one; and how far from `target` the flux was before, relative to it
/// (0 when the target is out of reach, every pixel that matters at its bound).
#[allow(clippy::too_many_arguments)]
fn shift_patch(
    members: &mut Vec<Member>,
    pixels: &[(u32, f32)],
    wanted: &[Option<Wanted>],
    current: &[f64],
    totals: &[f64],
    own: f64,
    c: usize,
    black: f64,
    target: f64,
) -> (f64, f64) {
    members.clear();
    members.extend(pixels.iter().filter_map(|&(i, s)| {
        let w = wanted[i as usize].as_ref()?;
        let ours = f64::from(s) / totals[i as usize];
        let rest = current[i as usize] - ours * own;
        Some((f64::from(s) * w.flux, w.fraction[c], w.gain, rest, ours))
    }));
    let members = &*members;
    if members.is_empty() {
        return (own, 0.0);
    }
    let flux = |shift: f64| -> f64 {
        members
            .iter()
            .map(|&(weight, fraction, gain, rest, ours)| {
                weight * (fraction + (rest + ours * shift) / gain).clamp(black, 1.0)
            })
            .sum()
    };
    let scale = target.abs().max(f64::MIN_POSITIVE);
    let close = |value: f64| (value - target).abs() <= 0.1 * BALANCE_FLUX * scale;
    let here = flux(own);
    if close(here) {
        return (own, 0.0);
    }
    let before = (here - target).abs() / scale;
    // A bracket where every pixel this patch mainly drives is at one bound or the other.
    // A pixel with only a sliver of its footprint here is mainly its neighbour's: taken
    // into the bracket, a patch that cannot reach its flux (its own pixels at full white)
    // would push such pixels to the bound through a huge shift and flood the neighbour,
    // which then pushes back through the pixels they share.
    let major = (0.5 * members.iter().map(|m| m.4).fold(0.0, f64::max)).max(1e-3);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &(_, fraction, gain, rest, ours) in members.iter().filter(|m| m.4 >= major) {
        let to = |bound: f64| ((bound - fraction) * gain - rest) / ours;
        lo = lo.min(to(black));
        hi = hi.max(to(1.0));
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (own, 0.0);
    }
    let (mut f_lo, mut f_hi) = (flux(lo), flux(hi));
    let settled = |value: f64| {
        if close(here - value + target) {
            0.0
        } else {
            before
        }
    };
    if f_hi <= target {
        return (hi, settled(f_hi));
    }
    if f_lo >= target {
        return (lo, settled(f_lo));
    }
    // The flux is piecewise linear and increasing: regula falsi (Illinois) converges in a
    // few steps where bisection would take dozens.
    let mut side = 0i8;
    for _ in 0..FALSE_POSITION_STEPS {
        let shift = hi - (f_hi - target) * (hi - lo) / (f_hi - f_lo);
        let value = flux(shift);
        if close(value) {
            return (shift, before);
        }
        if value < target {
            lo = shift;
            f_lo = value;
            if side == -1 {
                f_hi = target + 0.5 * (f_hi - target);
            }
            side = -1;
        } else {
            hi = shift;
            f_hi = value;
            if side == 1 {
                f_lo = target + 0.5 * (f_lo - target);
            }
            side = 1;
        }
    }
    (0.5 * (lo + hi), before)
}

/// Each pixel's wanted fraction of full white before the patch balance: the direct light
/// that makes its point show the patch solution plus the target's detail.
fn wanted_fractions(pixels: &ProjectorPixels, state: &PatchState) -> Vec<Option<Wanted>> {
    pixels
        .terms
        .par_iter()
        .zip(&pixels.footprints.pixels)
        .map(|(t, f)| {
            let (t, f) = (t.as_ref()?, f.as_ref()?);
            let taps = taps(pixels.patches, &f.hit);
            let indirect = interpolate(&taps, state.indirect);
            let solved = interpolate(&taps, state.radiosity);
            let fraction = std::array::from_fn(|c| {
                ((solved[c] + t.detail[c]) / t.reflectance[c] - indirect[c]) * t.share[c] / f.gain
            });
            Some(Wanted {
                fraction,
                flux: f.flux,
                gain: f.gain,
            })
        })
        .collect()
}

/// A projector's share of the direct light at a pixel's point (see [`reached_taps`]).
fn share_at(
    patches: &PatchTable,
    share: &RgbField,
    reached: &[bool],
    footprint: &super::footprint::PixelFootprint,
) -> [f64; 3] {
    let taps = reached_taps(patches, reached, footprint.patch as usize, &footprint.hit);
    std::array::from_fn(|c| taps.iter().map(|&(x, w)| w * share[c][x]).sum())
}

/// The interpolation weights at a surface point (`hit`, in patch `own`) of a per-patch
/// field defined only where some projector reaches: none on a patch no projector reaches,
/// else the bilinear taps between the centres of the reached patches, renormalised (so
/// that a blend fades smoothly across an overlap and stays whole where one projector
/// alone lights the screen).
pub fn reached_taps(
    patches: &PatchTable,
    reached: &[bool],
    own: usize,
    hit: &crate::imaging::render::Hit,
) -> [(usize, f64); 4] {
    if !reached[own] {
        return [(own, 0.0); 4];
    }
    let mut taps = taps(patches, hit);
    for tap in &mut taps {
        if !reached[tap.0] {
            tap.1 = 0.0;
        }
    }
    let total: f64 = taps.iter().map(|&(_, w)| w).sum();
    if total <= 0.0 {
        return [(own, 1.0), (own, 0.0), (own, 0.0), (own, 0.0)];
    }
    taps.map(|(x, w)| (x, w / total))
}

/// The emission the images deliver on every patch: each pixel's flux through its
/// projector's response, shared among the patches its footprint covers, over the patch's
/// area, times its reflectance.
pub fn delivered_emission(
    inputs: &DeliveryInputs,
    images: &[ProjectorImage],
    reflectance: &RgbField,
) -> RgbField {
    let n = inputs.scene.patches.len();
    let mut flux = vec![[0.0f64; 3]; n];
    for (p, image) in images.iter().enumerate() {
        let response = response_table(&inputs.scene.projectors[p]);
        let footprints = &inputs.scene.footprints[p];
        for (i, footprint) in footprints.pixels.iter().enumerate() {
            let Some(f) = footprint else {
                continue;
            };
            let light = image.light(&response, i);
            for &(x, s) in footprints.shares(i) {
                for c in 0..3 {
                    flux[x as usize][c] += f64::from(s) * f.flux * light[c];
                }
            }
        }
    }
    RgbField::from_fn(n, |c, x| {
        reflectance[c][x] * flux[x][c] / inputs.scene.patches.areas[x]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two pixels of a patch: one wholly its own, one that only grazes it (2 % of its
    /// footprint; the rest lies on a neighbour).
    fn own_and_grazing() -> (Vec<(u32, f32)>, Vec<Option<Wanted>>) {
        let pixel = |fraction: f64| {
            Some(Wanted {
                fraction: [fraction; 3],
                flux: 1.0,
                gain: 1.0,
            })
        };
        (vec![(0, 1.0), (1, 0.02)], vec![pixel(0.5), pixel(0.2)])
    }

    fn flux_after(pixels: &[(u32, f32)], wanted: &[Option<Wanted>], shift: f64) -> f64 {
        pixels
            .iter()
            .map(|&(i, s)| {
                let w = wanted[i as usize].as_ref().unwrap();
                f64::from(s) * w.fraction_with(0, f64::from(s) * shift, 0.0)
            })
            .sum()
    }

    /// The shift that gives the patch `target` flux in channel 0 (no black level), every
    /// other patch's shift at zero.
    fn shift_alone(pixels: &[(u32, f32)], wanted: &[Option<Wanted>], target: f64) -> f64 {
        let (none, whole) = (vec![0.0; wanted.len()], vec![1.0; wanted.len()]);
        shift_patch(
            &mut Vec::new(),
            pixels,
            wanted,
            &none,
            &whole,
            0.0,
            0,
            0.0,
            target,
        )
        .0
    }

    #[test]
    fn a_patch_reaches_its_flux_through_its_pixels() {
        let (pixels, wanted) = own_and_grazing();
        let target = 0.8;
        let shift = shift_alone(&pixels, &wanted, target);
        let flux = flux_after(&pixels, &wanted, shift);
        assert!(
            (flux - target).abs() < 1e-4 * target,
            "{flux} against {target}"
        );
    }

    #[test]
    fn a_patch_out_of_reach_does_not_flood_the_pixels_it_only_grazes() {
        let (pixels, wanted) = own_and_grazing();
        // More than every pixel at full white gives (1 + 0.02).
        let shift = shift_alone(&pixels, &wanted, 2.0);
        assert!(
            shift >= 0.5,
            "its own pixel reaches full white: shift {shift}"
        );
        // The grazed pixel belongs to the neighbour: it moves by its 2 % of the shift only
        // as far as the own pixel needed, not to full white.
        let grazed = 0.02 * shift;
        assert!(grazed < 0.05, "the grazed pixel moved by {grazed}");
    }
}
