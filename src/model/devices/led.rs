//! UV LEDs behind the screen and their influence `w_kx` on the photochromic layer
//! (paper Eq. 1): `l_x = sum_k v_k w_kx`.

use glam::DVec3;
use rayon::prelude::*;
use std::collections::HashMap;
use std::f64::consts::PI;

use crate::geometry::PatchTable;

/// How one LED's light spreads over the screen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LedSpread {
    /// Isotropic 2-D Gaussian on the surface around the LED's foot point (the paper's model),
    /// standard deviation in metres.
    Gaussian {
        /// Standard deviation, metres.
        sigma: f64,
    },
    /// A physical point source behind the screen: `cos^m(emission angle) * cos(incidence) / d^2`,
    /// scaled so that the foot point gets the peak.
    PointSource {
        /// Exponent `m` of the angular profile (1 = Lambertian).
        exponent: f64,
    },
}

/// One UV LED.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Led {
    /// Position, metres (behind the surface).
    pub position: DVec3,
    /// Index of the surface it shines on, in the patch table.
    pub surface: usize,
    /// The point of the surface in front of it.
    pub foot: DVec3,
    /// The surface normal at the foot (the LED shines along it).
    pub axis: DVec3,
    /// Surface coordinates `(s, t)` of the foot, metres along u and v.
    pub coordinates: (f64, f64),
}

/// LEDs sharing a spread and a peak illuminance.
#[derive(Clone, Debug, PartialEq)]
pub struct LedArray {
    /// The LEDs.
    pub leds: Vec<Led>,
    /// Their point spread.
    pub spread: LedSpread,
    /// UV illuminance at the foot point at full drive (the unit `l` is measured in).
    pub peak: f64,
}

/// Places a honeycomb of LEDs behind surface `surface`: `columns` x `rows`, `pitch` metres
/// between neighbours in a row, rows `pitch * sqrt(3) / 2` apart with odd rows shifted by
/// half a pitch, the whole pattern centred on the surface and moved by `offset` metres
/// (along u, v); `depth` metres behind the screen. LEDs that fall off the surface are
/// dropped.
pub fn honeycomb(
    patches: &PatchTable,
    surface: usize,
    pitch: f64,
    columns: u32,
    rows: u32,
    offset: (f64, f64),
    depth: f64,
) -> Vec<Led> {
    let grid = &patches.surfaces[surface];
    let (length_u, length_v) = grid.surface.extent();
    let row_spacing = pitch * 3f64.sqrt() / 2.0;
    let shifted = if rows > 1 { 0.5 * pitch } else { 0.0 };
    let width = f64::from(columns.saturating_sub(1)) * pitch + shifted;
    let height = f64::from(rows.saturating_sub(1)) * row_spacing;
    let start_u = 0.5 * (length_u - width) + offset.0;
    let start_v = 0.5 * (length_v - height) + offset.1;
    let mut leds = Vec::new();
    for row in 0..rows {
        for column in 0..columns {
            let s =
                start_u + f64::from(column) * pitch + if row % 2 == 1 { 0.5 * pitch } else { 0.0 };
            let t = start_v + f64::from(row) * row_spacing;
            if let Some(led) = led_at(patches, surface, s, t, depth) {
                leds.push(led);
            }
        }
    }
    leds
}

/// Surface coordinates `(s, t)` of `count` LEDs spread evenly over a `length_u` x
/// `length_v` surface in a honeycomb: as many rows as a regular hexagonal lattice of that
/// density would have on this aspect ratio, the LEDs per row differing by at most one, each
/// row's LEDs at the centres of equal cells, alternate rows shifted by a quarter of a cell
/// either way. The same count always gives the same layout, whatever the surface's size.
pub fn even_positions(length_u: f64, length_v: f64, count: u32) -> Vec<(f64, f64)> {
    if count == 0 || length_u <= 0.0 || length_v <= 0.0 {
        return Vec::new();
    }
    // A hexagonal lattice of pitch p has rows p sqrt(3) / 2 apart and covers p^2 sqrt(3) / 2
    // per LED: count = (u / p) (v / (p sqrt(3) / 2)) rows = v / (p sqrt(3) / 2).
    let rows = (f64::from(count) * length_v * 2.0 / (length_u * 3f64.sqrt()))
        .sqrt()
        .round()
        .clamp(1.0, f64::from(count)) as u32;
    let (base, extra) = (count / rows, count % rows);
    let mut positions = Vec::with_capacity(count as usize);
    for row in 0..rows {
        // The rows with one more LED are spread over the height, not bunched at the bottom.
        let here = base + u32::from((row + 1) * extra / rows > row * extra / rows);
        let cell = length_u / f64::from(here);
        let shift = if rows == 1 || here == 1 {
            0.0
        } else if row % 2 == 0 {
            -0.25
        } else {
            0.25
        };
        let t = (f64::from(row) + 0.5) * length_v / f64::from(rows);
        for column in 0..here {
            positions.push(((f64::from(column) + 0.5 + shift) * cell, t));
        }
    }
    positions
}

/// The LED `depth` metres behind surface `surface` at surface coordinates `(s, t)` metres
/// (along u and v from the (0, 0) corner); `None` off the surface.
pub fn led_at(patches: &PatchTable, surface: usize, s: f64, t: f64, depth: f64) -> Option<Led> {
    let grid = &patches.surfaces[surface];
    let (length_u, length_v) = grid.surface.extent();
    let (u, v) = (s / length_u, t / length_v);
    if !(0.0..=1.0).contains(&u) || !(0.0..=1.0).contains(&v) {
        return None;
    }
    let foot = grid.surface.point(u, v);
    Some(Led {
        position: foot.position - foot.normal * depth,
        surface,
        foot: foot.position,
        axis: foot.normal,
        coordinates: (s, t),
    })
}

/// The influence matrix `w_kx`: UV illuminance at patch x from LED k at full drive, K x N.
///
/// Stored sparse by LED (each LED's non-zero weights, patches ascending): an LED lights
/// only the surface it sits behind, and a Gaussian spot only a few spreads around its foot,
/// so a room of 10^6 patches and a thousand LEDs holds megabytes, not the dense matrix's
/// gigabytes. Values are `f32`, as `led_weights.npy` holds them (dense there).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LedWeights {
    patches: usize,
    /// LED k's entries are `offsets[k]..offsets[k + 1]` of `columns` and `values`.
    offsets: Vec<usize>,
    columns: Vec<u32>,
    values: Vec<f32>,
}

impl LedWeights {
    /// Weights from K x N row-major dense data (zeros are not stored).
    ///
    /// # Panics
    /// If `data.len() != leds * patches`.
    pub fn new(leds: usize, patches: usize, data: Vec<f32>) -> Self {
        assert_eq!(
            data.len(),
            leds * patches,
            "LED weights must be {leds} x {patches}"
        );
        Self::from_rows(
            patches,
            (0..leds).map(|k| {
                data[k * patches..(k + 1) * patches]
                    .iter()
                    .enumerate()
                    .filter(|(_, w)| **w != 0.0)
                    .map(|(x, &w)| (x, w))
                    .collect()
            }),
        )
    }

    /// Weights from each LED's `(patch, weight)` entries, patches ascending (zeros are not
    /// stored).
    ///
    /// # Panics
    /// If a row's patches are not ascending or not below `patches`.
    pub fn from_rows(patches: usize, rows: impl IntoIterator<Item = Vec<(usize, f32)>>) -> Self {
        assert!(
            u32::try_from(patches).is_ok(),
            "LED weights over {patches} patches: at most 2^32 - 1"
        );
        let mut weights = Self::none(patches);
        for row in rows {
            let mut previous = None;
            for (x, w) in row {
                assert!(
                    x < patches && previous.is_none_or(|p| p < x),
                    "LED weight rows must have ascending patches below {patches}"
                );
                previous = Some(x);
                if w != 0.0 {
                    weights.columns.push(x as u32);
                    weights.values.push(w);
                }
            }
            weights.offsets.push(weights.columns.len());
        }
        weights
    }

    /// No LEDs over `patches` patches.
    pub fn none(patches: usize) -> Self {
        Self {
            patches,
            offsets: vec![0],
            columns: Vec::new(),
            values: Vec::new(),
        }
    }

    /// The arrays' weights one after the other (LEDs in array order).
    ///
    /// # Panics
    /// If the arrays cover different numbers of patches.
    pub fn stacked(patches: usize, arrays: impl IntoIterator<Item = LedWeights>) -> Self {
        let mut all = Self::none(patches);
        for array in arrays {
            assert_eq!(array.patches, patches, "LED arrays over different patches");
            let base = all.columns.len();
            all.offsets
                .extend(array.offsets[1..].iter().map(|offset| base + offset));
            all.columns.extend(array.columns);
            all.values.extend(array.values);
        }
        all
    }

    /// Number of LEDs K.
    pub fn leds(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Number of patches N.
    pub fn patches(&self) -> usize {
        self.patches
    }

    /// Number of stored (non-zero) weights.
    pub fn stored(&self) -> usize {
        self.values.len()
    }

    /// LED `k`'s non-zero weights: `(patch, w_kx)`, patches ascending.
    pub fn row(&self, k: usize) -> impl ExactSizeIterator<Item = (usize, f32)> + '_ {
        let range = self.offsets[k]..self.offsets[k + 1];
        self.columns[range.clone()]
            .iter()
            .zip(&self.values[range])
            .map(|(&x, &w)| (x as usize, w))
    }

    /// `w_kx`.
    pub fn get(&self, k: usize, x: usize) -> f32 {
        let range = self.offsets[k]..self.offsets[k + 1];
        let columns = &self.columns[range.clone()];
        match columns.binary_search(&(x as u32)) {
            Ok(i) => self.values[range.start + i],
            Err(_) => 0.0,
        }
    }

    /// LED `k`'s weights over every patch, zeros included (a row of `led_weights.npy`).
    pub fn dense_row(&self, k: usize) -> Vec<f32> {
        let mut row = vec![0.0; self.patches];
        for (x, w) in self.row(k) {
            row[x] = w;
        }
        row
    }

    /// The largest weight in magnitude.
    pub fn largest(&self) -> f32 {
        self.values.iter().fold(0.0f32, |m, &w| m.max(w.abs()))
    }

    /// UV illuminance `l = W^T v` of drive values `values` (one per LED).
    pub fn illuminance(&self, values: &[f64]) -> Vec<f64> {
        let mut l = vec![0.0; self.patches];
        for (k, &v) in values.iter().enumerate() {
            if v != 0.0 {
                for (x, w) in self.row(k) {
                    l[x] += v * f64::from(w);
                }
            }
        }
        l
    }

    /// `W g`: per LED, the sum over patches of its weight times `per_patch` (the chain rule
    /// from a per-patch derivative to the drive values).
    pub fn weighted_sums(&self, per_patch: &[f64]) -> Vec<f64> {
        (0..self.leds())
            .map(|k| self.row(k).map(|(x, w)| f64::from(w) * per_patch[x]).sum())
            .collect()
    }

    /// Per LED, the sum over patches of its squared weight times `per_patch` (the diagonal
    /// of `W diag(s) W^T`).
    pub fn squared_weighted_sums(&self, per_patch: &[f64]) -> Vec<f64> {
        (0..self.leds())
            .map(|k| {
                self.row(k)
                    .map(|(x, w)| f64::from(w).powi(2) * per_patch[x])
                    .sum::<f64>()
            })
            .collect()
    }
}

impl LedSpread {
    /// How far from its foot an LED of this spread is counted at all, in its influence on
    /// the patches and in the UV between them: a Gaussian spot is below 1.3e-14 of its
    /// peak beyond 8 sigma, far under the rounding of the `f32` weights it would add to (a
    /// point source: everywhere).
    pub fn reach(self) -> f64 {
        match self {
            LedSpread::Gaussian { sigma } => 8.0 * sigma,
            LedSpread::PointSource { .. } => f64::INFINITY,
        }
    }

    /// How far from its foot an LED's weight is above `relative` of its peak (the weights
    /// the LED fit models; a point source: everywhere).
    pub fn reach_above(self, relative: f64) -> f64 {
        match self {
            LedSpread::Gaussian { sigma } => sigma * (2.0 * (1.0 / relative).ln()).sqrt(),
            LedSpread::PointSource { .. } => f64::INFINITY,
        }
    }
}

impl LedArray {
    /// UV illuminance at full drive of LED `k` at a point of its surface with unit
    /// `normal` (the same for every point of a flat surface).
    pub fn weight_at(&self, k: usize, point: DVec3, normal: DVec3) -> f64 {
        let led = &self.leds[k];
        let value = match self.spread {
            LedSpread::Gaussian { sigma } => {
                (-point.distance_squared(led.foot) / (2.0 * sigma * sigma)).exp()
            }
            LedSpread::PointSource { exponent } => {
                let depth2 = led.foot.distance_squared(led.position);
                let d = point - led.position;
                let d2 = d.length_squared();
                let length = d2.sqrt();
                let emission = led.axis.dot(d) / length;
                let incidence = normal.dot(d) / length;
                if emission <= 0.0 || incidence <= 0.0 {
                    0.0
                } else {
                    emission.powf(exponent) * incidence * depth2 / d2
                }
            }
        };
        self.peak * value
    }

    /// UV illuminance `sum_k v_k w_k` at a point of surface `surface` with drive values
    /// `values` (one per LED of this array); LEDs behind other surfaces give none.
    pub fn illuminance_at(
        &self,
        values: &[f64],
        surface: usize,
        point: DVec3,
        normal: DVec3,
    ) -> f64 {
        self.illuminance_among(0..self.leds.len(), values, surface, point, normal)
    }

    /// [`Self::illuminance_at`] summed over the LEDs `candidates` only (ascending, a
    /// superset of those within [`LedSpread::reach`] of `point`): the same terms in the
    /// same order, so the same value to the last bit.
    fn illuminance_among(
        &self,
        candidates: impl Iterator<Item = usize>,
        values: &[f64],
        surface: usize,
        point: DVec3,
        normal: DVec3,
    ) -> f64 {
        let reach = self.spread.reach();
        let reach2 = reach * reach;
        candidates
            .filter(|&k| {
                let led = &self.leds[k];
                led.surface == surface
                    && values[k] != 0.0
                    && led.foot.distance_squared(point) <= reach2
            })
            .map(|k| values[k] * self.weight_at(k, point, normal))
            .sum()
    }
}

/// The LEDs of one array bucketed by their foot points into cubes as wide as a spot's
/// reach, so that the LEDs that can light a point are among those of the 27 cubes around
/// it: a UV field over 10^5 nodes and 10^4 LEDs visits hundreds of LEDs per node, not all.
struct FootBuckets {
    cube: f64,
    buckets: HashMap<[i64; 3], Vec<usize>>,
}

impl FootBuckets {
    /// `None` where every LED may reach every point (a point source, or a reach too large
    /// or too small for cubes of that width to be counted in `i64`).
    fn new(array: &LedArray) -> Option<Self> {
        // A hair wider than the reach, so that rounding in `key` never puts an LED within
        // reach two cubes away.
        let cube = array.spread.reach() * (1.0 + 1e-9);
        let largest = array
            .leds
            .iter()
            .map(|led| led.foot.abs().max_element())
            .fold(0.0, f64::max);
        if !(cube.is_finite() && cube > 0.0 && largest / cube < 1e15) {
            return None;
        }
        let mut buckets = Self {
            cube,
            buckets: HashMap::new(),
        };
        for (k, led) in array.leds.iter().enumerate() {
            let key = buckets.key(led.foot);
            buckets.buckets.entry(key).or_default().push(k);
        }
        Some(buckets)
    }

    /// The cube a point lies in.
    fn key(&self, point: DVec3) -> [i64; 3] {
        (point / self.cube).floor().as_i64vec3().to_array()
    }

    /// Into `near`, ascending: the LEDs in the 27 cubes around cube `key` (every LED within
    /// one cube's width of any point of it).
    fn near(&self, key: [i64; 3], near: &mut Vec<usize>) {
        near.clear();
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let neighbour = [
                        key[0].saturating_add(dx),
                        key[1].saturating_add(dy),
                        key[2].saturating_add(dz),
                    ];
                    if let Some(leds) = self.buckets.get(&neighbour) {
                        near.extend_from_slice(leds);
                    }
                }
            }
        }
        near.sort_unstable();
    }
}

/// The LEDs' UV illuminance on a grid over every surface finer than the patches, for the
/// coating's reflectance at points between patch centres (the illuminance is smooth: an
/// LED's spread is several patches wide).
#[derive(Clone, Debug, PartialEq)]
pub struct UvField {
    /// Per surface: nodes along u and v (one more than the cells) and the values, row-major.
    grids: Vec<(usize, usize, Vec<f64>)>,
}

impl UvField {
    /// Samples the illuminance of `arrays` driven at `values` (all arrays' LEDs in order)
    /// at `oversampling` nodes per patch edge.
    pub fn new(
        patches: &PatchTable,
        arrays: &[LedArray],
        values: &[f64],
        oversampling: u32,
    ) -> Self {
        let mut offsets = Vec::with_capacity(arrays.len());
        let mut first = 0;
        for array in arrays {
            offsets.push(first);
            first += array.leds.len();
        }
        let buckets: Vec<Option<FootBuckets>> = arrays.iter().map(FootBuckets::new).collect();
        let grids = patches
            .surfaces
            .iter()
            .enumerate()
            .map(|(surface, grid)| {
                let (nu, nv) = (
                    (grid.columns * oversampling) as usize + 1,
                    (grid.rows * oversampling) as usize + 1,
                );
                let values: Vec<f64> = (0..nu * nv)
                    .into_par_iter()
                    .map_init(
                        // Per array: the cube last looked up and the LEDs around it
                        // (neighbouring nodes mostly share a cube).
                        || vec![(None, Vec::new()); arrays.len()],
                        |near: &mut Vec<(Option<[i64; 3]>, Vec<usize>)>, node| {
                            let (i, j) = (node % nu, node / nu);
                            let point = grid
                                .surface
                                .point(i as f64 / (nu - 1) as f64, j as f64 / (nv - 1) as f64);
                            let (position, normal) = (point.position, point.normal);
                            let mut sum = 0.0;
                            for (a, array) in arrays.iter().enumerate() {
                                let drive = &values[offsets[a]..offsets[a] + array.leds.len()];
                                sum += match &buckets[a] {
                                    Some(buckets) => {
                                        let key = buckets.key(position);
                                        let (cached, leds) = &mut near[a];
                                        if *cached != Some(key) {
                                            buckets.near(key, leds);
                                            *cached = Some(key);
                                        }
                                        array.illuminance_among(
                                            leds.iter().copied(),
                                            drive,
                                            surface,
                                            position,
                                            normal,
                                        )
                                    }
                                    None => array.illuminance_at(drive, surface, position, normal),
                                };
                            }
                            sum
                        },
                    )
                    .collect();
                (nu, nv, values)
            })
            .collect();
        Self { grids }
    }

    /// The illuminance at parameter point `(u, v)` of surface `surface` (bilinear).
    pub fn at(&self, surface: usize, u: f64, v: f64) -> f64 {
        let (nu, nv, values) = &self.grids[surface];
        node_taps(*nu, *nv, u, v)
            .iter()
            .map(|&(node, w)| w * values[node])
            .sum()
    }

    /// Per surface: nodes along u and v, and the illuminance at each node (row-major).
    pub fn grids(&self) -> &[(usize, usize, Vec<f64>)] {
        &self.grids
    }
}

/// The four nodes around parameter point `(u, v)` of an `nu x nv` node grid (row-major)
/// and their bilinear weights.
pub fn node_taps(nu: usize, nv: usize, u: f64, v: f64) -> [(usize, f64); 4] {
    let (gu, gv) = (
        u.clamp(0.0, 1.0) * (nu - 1) as f64,
        v.clamp(0.0, 1.0) * (nv - 1) as f64,
    );
    let (i, j) = ((gu as usize).min(nu - 2), (gv as usize).min(nv - 2));
    let (fu, fv) = (gu - i as f64, gv - j as f64);
    let node = |i: usize, j: usize| j * nu + i;
    [
        (node(i, j), (1.0 - fu) * (1.0 - fv)),
        (node(i + 1, j), fu * (1.0 - fv)),
        (node(i, j + 1), (1.0 - fu) * fv),
        (node(i + 1, j + 1), fu * fv),
    ]
}

/// The influence of one array's LEDs: UV illuminance at patch x from LED k at full drive.
/// An LED lights only the surface it sits behind.
pub fn influence(patches: &PatchTable, array: &LedArray) -> LedWeights {
    let reach2 = array.spread.reach().powi(2);
    let rows: Vec<Vec<(usize, f32)>> = array
        .leds
        .par_iter()
        .enumerate()
        .map(|(k, led)| {
            patches.surfaces[led.surface]
                .patch_range()
                .filter(|&x| patches.centres[x].distance_squared(led.foot) <= reach2)
                .map(|x| {
                    let w = array.weight_at(k, patches.centres[x], patches.normals[x]) as f32;
                    (x, w)
                })
                .filter(|(_, w)| *w != 0.0)
                .collect()
        })
        .collect();
    LedWeights::from_rows(patches.len(), rows)
}

/// Total UV flux a Gaussian spot of standard deviation `sigma` and peak `peak` delivers to an
/// infinite plane (for sanity checks of layouts): `2 pi sigma^2 peak`.
pub fn gaussian_flux(sigma: f64, peak: f64) -> f64 {
    2.0 * PI * sigma * sigma * peak
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::PlacedScreen;

    fn corner() -> PatchTable {
        PatchTable::build(&[PlacedScreen::paper_corner(84, 60)])
    }

    #[test]
    fn paper_layout_puts_sixty_leds_behind_each_wall() {
        let table = corner();
        for surface in 0..2 {
            let leds = honeycomb(&table, surface, 0.0115, 6, 10, (0.0, 0.0), 0.01);
            assert_eq!(leds.len(), 60);
            for led in &leds {
                // Behind the screen: on the far side of the surface normal.
                assert!((led.position - led.foot).dot(led.axis) < 0.0);
            }
        }
    }

    #[test]
    fn even_layout_places_every_led_on_the_surface_and_matches_the_paper_at_sixty() {
        for count in [1, 2, 7, 10, 59, 60, 61, 120, 333] {
            let positions = even_positions(0.07, 0.1, count);
            assert_eq!(positions.len(), count as usize, "count {count}");
            for &(s, t) in &positions {
                assert!((0.0..=0.07).contains(&s) && (0.0..=0.1).contains(&t));
            }
        }
        // 60 on a 7 x 10 cm wall: the paper's 6 x 10 honeycomb, about 1.17 x 1.0 cm apart.
        let positions = even_positions(0.07, 0.1, 60);
        let rows: std::collections::BTreeSet<u64> = positions
            .iter()
            .map(|p| (p.1 * 1e6).round() as u64)
            .collect();
        assert_eq!(rows.len(), 10);
        let gap = positions[1].0 - positions[0].0;
        assert!((gap - 0.07 / 6.0).abs() < 1e-12);
    }

    #[test]
    fn gaussian_spread_integrates_to_its_flux() {
        let table = corner();
        let leds = honeycomb(&table, 1, 0.0115, 1, 1, (0.0, 0.0), 0.01);
        let sigma = 0.004;
        let array = LedArray {
            leds,
            spread: LedSpread::Gaussian { sigma },
            peak: 2.0,
        };
        let w = influence(&table, &array);
        let flux: f64 = w.row(0).map(|(x, w)| f64::from(w) * table.areas[x]).sum();
        let expected = gaussian_flux(sigma, 2.0);
        assert!(
            (flux - expected).abs() < 0.01 * expected,
            "{flux} vs {expected}"
        );
        // Only the wall the LED is behind.
        assert!(w.row(0).all(|(x, _)| x >= table.surfaces[1].first_patch));
    }

    /// The influence skips the patches where a spot's weight rounds to zero in f32, and
    /// stores only non-zero weights: the same matrix as every patch evaluated.
    #[test]
    fn sparse_influence_is_the_dense_one_within_the_reach() {
        let table = PatchTable::build(&[PlacedScreen::paper_corner(168, 120)]);
        for (sigma, peak) in [(0.0015, 1.0), (0.0008, 3.0e6), (0.02, 0.5)] {
            let leds = [0, 1]
                .iter()
                .flat_map(|&surface| honeycomb(&table, surface, 0.02, 3, 4, (0.0, 0.0), 0.01))
                .collect();
            let array = LedArray {
                leds,
                spread: LedSpread::Gaussian { sigma },
                peak,
            };
            let sparse = influence(&table, &array);
            let reach = array.spread.reach();
            let mut stored = 0;
            for (k, led) in array.leds.iter().enumerate() {
                let on_its_surface =
                    |x: usize| table.surfaces[led.surface].patch_range().contains(&x);
                let every: Vec<f32> = (0..table.len())
                    .map(|x| {
                        if on_its_surface(x) {
                            array.weight_at(k, table.centres[x], table.normals[x]) as f32
                        } else {
                            0.0
                        }
                    })
                    .collect();
                let within = |x: usize| table.centres[x].distance(led.foot) <= reach;
                let dense: Vec<f32> = (0..table.len())
                    .map(|x| if within(x) { every[x] } else { 0.0 })
                    .collect();
                assert_eq!(sparse.dense_row(k), dense, "sigma {sigma}, LED {k}");
                // What lies beyond the reach is nothing the f32 weights near it could hold.
                let largest = every.iter().fold(0.0f32, |a, &w| a.max(w));
                for x in (0..table.len()).filter(|&x| !within(x)) {
                    assert!(
                        f64::from(every[x]) <= 1.3e-14 * peak && every[x] <= largest * 1e-13,
                        "sigma {sigma}, LED {k}, patch {x}: {} of peak {peak}",
                        every[x]
                    );
                }
                stored += dense.iter().filter(|w| **w != 0.0).count();
            }
            assert_eq!(sparse.stored(), stored);
            assert_eq!(
                LedWeights::new(
                    sparse.leds(),
                    table.len(),
                    (0..sparse.leds())
                        .flat_map(|k| sparse.dense_row(k))
                        .collect()
                ),
                sparse
            );
            // A narrow spot keeps a small part of its wall; a wide one all of it.
            let wall = table.len() / 2 * array.leds.len();
            if sigma < 0.002 {
                assert!(stored < wall / 4, "sigma {sigma}: {stored} of {wall}");
            } else {
                assert_eq!(stored, wall);
            }
        }
    }

    #[test]
    fn weights_products_match_the_dense_sums() {
        let (leds, patches) = (3, 7);
        let data: Vec<f32> = (0..leds * patches)
            .map(|i| {
                if i % 3 == 0 {
                    0.0
                } else {
                    i as f32 * 0.25 - 2.0
                }
            })
            .collect();
        let w = LedWeights::new(leds, patches, data.clone());
        let v = [0.5, 0.0, 2.0];
        let g: Vec<f64> = (0..patches).map(|x| 1.0 + x as f64).collect();
        for x in 0..patches {
            let l: f64 = (0..leds)
                .map(|k| v[k] * f64::from(data[k * patches + x]))
                .sum();
            assert_eq!(w.illuminance(&v)[x], l);
        }
        for k in 0..leds {
            let row = &data[k * patches..(k + 1) * patches];
            let sum: f64 = row.iter().zip(&g).map(|(w, g)| f64::from(*w) * g).sum();
            let squares: f64 = row
                .iter()
                .zip(&g)
                .map(|(w, g)| f64::from(*w).powi(2) * g)
                .sum();
            assert_eq!(w.weighted_sums(&g)[k], sum);
            assert_eq!(w.squared_weighted_sums(&g)[k], squares);
            for x in 0..patches {
                assert_eq!(w.get(k, x), row[x]);
            }
        }
        let both = LedWeights::stacked(patches, [w.clone(), LedWeights::none(patches), w.clone()]);
        assert_eq!(both.leds(), 2 * leds);
        assert_eq!(both.dense_row(leds + 1), w.dense_row(1));
        assert_eq!(both.largest(), 3.0);
    }

    /// The UV field node by node, every LED of every array asked.
    fn uv_field_by_scanning(
        patches: &PatchTable,
        arrays: &[LedArray],
        values: &[f64],
        oversampling: u32,
    ) -> Vec<Vec<f64>> {
        patches
            .surfaces
            .iter()
            .enumerate()
            .map(|(surface, grid)| {
                let nu = (grid.columns * oversampling) as usize + 1;
                let nv = (grid.rows * oversampling) as usize + 1;
                (0..nu * nv)
                    .map(|node| {
                        let point = grid.surface.point(
                            (node % nu) as f64 / (nu - 1) as f64,
                            (node / nu) as f64 / (nv - 1) as f64,
                        );
                        let mut first = 0;
                        arrays
                            .iter()
                            .map(|array| {
                                let drive = &values[first..first + array.leds.len()];
                                first += array.leds.len();
                                array.illuminance_at(drive, surface, point.position, point.normal)
                            })
                            .sum()
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn uv_field_by_buckets_is_the_scan_over_every_led_to_the_last_bit() {
        let screens = [
            PlacedScreen::paper_corner(28, 20),
            PlacedScreen {
                name: "cylinder".into(),
                shape: crate::geometry::ScreenShape::Cylinder {
                    radius: 0.05,
                    height: 0.08,
                    angle: 1.9 * PI,
                    columns: 40,
                    rows: 10,
                },
                pose: crate::geometry::Pose::from_position_ypr_deg(
                    DVec3::new(0.3, -0.2, 0.1),
                    DVec3::new(20.0, 5.0, 0.0),
                ),
            },
        ];
        let table = PatchTable::build(&screens);
        let spreads = [
            LedSpread::Gaussian { sigma: 1e-4 },
            LedSpread::Gaussian { sigma: 0.006 },
            LedSpread::Gaussian { sigma: 0.03 },
            LedSpread::Gaussian { sigma: 10.0 },
            LedSpread::PointSource { exponent: 2.0 },
        ];
        for spread in spreads {
            // The corner's arrays meet at its crease; the cylinder's LEDs face each other
            // across it.
            let arrays: Vec<LedArray> = (0..table.surfaces.len())
                .map(|surface| LedArray {
                    leds: honeycomb(&table, surface, 0.004, 30, 30, (0.0, 0.0), 0.01),
                    spread,
                    peak: 1.5,
                })
                .collect();
            let count: usize = arrays.iter().map(|a| a.leds.len()).sum();
            let values: Vec<f64> = (0..count)
                .map(|k| {
                    if k % 7 == 3 {
                        0.0
                    } else {
                        (k % 11) as f64 / 10.0
                    }
                })
                .collect();
            let field = UvField::new(&table, &arrays, &values, 3);
            let scanned = uv_field_by_scanning(&table, &arrays, &values, 3);
            for (surface, (grid, scan)) in field.grids().iter().zip(&scanned).enumerate() {
                assert_eq!(grid.2.len(), scan.len());
                for (node, (a, b)) in grid.2.iter().zip(scan).enumerate() {
                    assert!(
                        a.to_bits() == b.to_bits() || (*a == 0.0 && *b == 0.0),
                        "{spread:?}, surface {surface}, node {node}: {a} against {b}"
                    );
                }
            }
            assert!(
                scanned.iter().flatten().any(|&l| l > 0.1),
                "{spread:?}: lit"
            );
        }
    }

    #[test]
    fn point_source_peaks_at_its_foot() {
        let table = corner();
        let leds = honeycomb(&table, 0, 0.01, 1, 1, (0.0, 0.0), 0.02);
        let array = LedArray {
            leds,
            spread: LedSpread::PointSource { exponent: 1.0 },
            peak: 1.0,
        };
        let w = influence(&table, &array);
        let max = w.largest();
        assert!(max > 0.98 && max <= 1.0);
    }
}
