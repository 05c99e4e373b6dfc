//! What each projector pixel lights: the surface point its centre ray meets, the light it
//! puts there at full white, and how its footprint divides among the patches.
//!
//! A pixel's flux at full white is its intensity times its solid angle
//! ([`ProjectorModel::pixel_flux`]); spread over its footprint it gives the irradiance
//! `gain` at the point. The footprint is the quadrilateral the rays through the pixel's
//! corners meet: where all four land on the surface of the centre ray, its shares of the
//! patches are the areas of its intersections with the patch cells, in the surface's
//! parameters (exact on flat surfaces, where the parameters are affine). A pixel whose
//! corners land on different surfaces (a fold, the screen's border) or in an occluder's
//! shadow is sampled with 8 x 8 rays instead, and each patch gets the share of the rays
//! that land on it (a ray that misses the screens or meets an occluder first carries its
//! share away).

use glam::DVec3;
use rayon::prelude::*;

use crate::devices::ProjectorModel;
use crate::geometry::{PatchTable, Surface};
use crate::imaging::Camera;
use crate::imaging::render::{Hit, ScreenRaycaster};
use crate::transport::visibility::OcclusionScene;

/// Sub-pixel rays per side of a pixel whose footprint is not shared out by area: one over
/// two cells wide in the parameters, with a corner shadowed or off the screens, or one too
/// thin to cover any cell.
const SUPERSAMPLING: u32 = 8;

/// Where one projector pixel's light lands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelFootprint {
    /// The surface point the pixel's centre ray meets.
    pub hit: Hit,
    /// That point in the world, metres.
    pub position: DVec3,
    /// The surface's unit normal there.
    pub normal: DVec3,
    /// Full-white irradiance at the point.
    pub gain: f64,
    /// Full-white flux of the pixel, W.
    pub flux: f64,
    /// The patch the centre ray meets.
    pub patch: u32,
}

impl PixelFootprint {
    /// The area of the screen the pixel lights, m² (flux over irradiance).
    pub fn area(&self) -> f64 {
        self.flux / self.gain
    }
}

/// The footprints of every pixel of one projector, and the shares of their flux each
/// patch receives.
#[derive(Clone, Debug)]
pub struct ProjectorFootprints {
    /// The projector's resolution (width, height).
    pub resolution: (u32, u32),
    /// Row-major from the top-left; `None` where the pixel's light reaches no patch.
    pub pixels: Vec<Option<PixelFootprint>>,
    /// `(patch, share)` of each pixel's flux: pixel `i`'s are
    /// `shares[share_start[i]..share_start[i + 1]]`.
    shares: Vec<(u32, f32)>,
    share_start: Vec<u32>,
}

/// The shares of a quadrilateral (corners in order, in grid units: cell `(i, j)` spans
/// `[i, i + 1] x [j, j + 1]`) that fall in each cell of a `columns` x `rows` grid, relative
/// to the quadrilateral's own area. Parts outside the grid are lost, except across the
/// columns of a grid that `wraps` (around a sphere).
fn cell_shares(
    quad: &[[f64; 2]; 4],
    columns: u32,
    rows: u32,
    wraps: bool,
) -> Vec<((u32, u32), f32)> {
    let total = polygon_area(quad);
    if total <= 0.0 {
        return Vec::new();
    }
    let (lo, hi) = quad.iter().fold(
        ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
        |(lo, hi), p| {
            (
                [lo[0].min(p[0]), lo[1].min(p[1])],
                [hi[0].max(p[0]), hi[1].max(p[1])],
            )
        },
    );
    let range = |lo: f64, hi: f64, count: u32, wraps: bool| {
        let (first, last) = (lo.floor() as i64, hi.ceil() as i64 - 1);
        if wraps {
            first..=last
        } else {
            let top = i64::from(count) - 1;
            first.clamp(0, top)..=last.clamp(0, top)
        }
    };
    let mut shares = Vec::new();
    for j in range(lo[1], hi[1], rows, false) {
        for i in range(lo[0], hi[0], columns, wraps) {
            let mut polygon = quad.to_vec();
            for (axis, bound, keep_above) in [
                (0, i as f64, true),
                (0, (i + 1) as f64, false),
                (1, j as f64, true),
                (1, (j + 1) as f64, false),
            ] {
                polygon = clip(&polygon, axis, bound, keep_above);
            }
            let area = polygon_area(&polygon);
            // Slivers below a millionth of the footprint are rounding, not light.
            if area > 1e-6 * total {
                let column = i.rem_euclid(i64::from(columns)) as u32;
                shares.push(((column, j as u32), (area / total) as f32));
            }
        }
    }
    shares
}

/// Sutherland–Hodgman: the part of `polygon` with coordinate `axis` above (or below)
/// `bound`.
fn clip(polygon: &[[f64; 2]], axis: usize, bound: f64, keep_above: bool) -> Vec<[f64; 2]> {
    let inside = |p: &[f64; 2]| {
        if keep_above {
            p[axis] >= bound
        } else {
            p[axis] <= bound
        }
    };
    let mut out = Vec::with_capacity(polygon.len() + 2);
    for k in 0..polygon.len() {
        let (a, b) = (polygon[k], polygon[(k + 1) % polygon.len()]);
        if inside(&a) {
            out.push(a);
        }
        if inside(&a) != inside(&b) {
            let t = (bound - a[axis]) / (b[axis] - a[axis]);
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
        }
    }
    out
}

/// The area of a simple polygon (shoelace), whatever its orientation.
fn polygon_area(polygon: &[[f64; 2]]) -> f64 {
    let n = polygon.len();
    (0..n)
        .map(|k| {
            let (a, b) = (polygon[k], polygon[(k + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        .abs()
        * 0.5
}

/// What finding the footprints of one projector's pixels reads.
struct Tracer<'a> {
    patches: &'a PatchTable,
    caster: &'a ScreenRaycaster,
    projector: &'a ProjectorModel,
    camera: Camera,
    occlusion: Option<&'a OcclusionScene>,
}

impl Tracer<'_> {
    /// Where a ray's hit lands (its point and normal), `None` when it meets no screen or an
    /// occluder stands between the lens and the point.
    fn lands(&self, hit: Option<Hit>) -> Option<(Hit, DVec3, DVec3)> {
        let hit = hit?;
        let point = self.patches.surfaces[hit.surface as usize]
            .surface
            .point(hit.u, hit.v);
        let blocked = self
            .occlusion
            .is_some_and(|scene| scene.blocked(self.projector.position, point.position));
        (!blocked).then_some((hit, point.position, point.normal))
    }

    fn patch_of(&self, hit: &Hit) -> u32 {
        self.patches.patch_at(hit.surface as usize, hit.u, hit.v) as u32
    }

    /// The footprint of pixel `i` from its centre ray's hit.
    fn footprint(&self, i: usize, hit: Option<Hit>) -> Option<PixelFootprint> {
        let (hit, position, normal) = self.lands(hit)?;
        let gain = self.projector.irradiance_at(position, normal);
        let w = self.projector.resolution.0 as usize;
        let (column, row) = ((i % w) as u32, (i / w) as u32);
        (gain > 0.0).then(|| PixelFootprint {
            hit,
            position,
            normal,
            gain,
            flux: self.projector.pixel_flux(column, row),
            patch: self.patch_of(&hit),
        })
    }

    /// The shares of pixel `i` (centre footprint `centre`, corner rays `corners` in order):
    /// by area where its corners land on the centre's surface, by sub-pixel rays otherwise.
    fn shares(
        &self,
        i: usize,
        centre: &PixelFootprint,
        corners: [Option<Hit>; 4],
    ) -> Vec<(u32, f32)> {
        let grid = &self.patches.surfaces[centre.hit.surface as usize];
        let wraps = matches!(grid.surface, Surface::Sphere { .. });
        let (columns, rows) = (f64::from(grid.columns), f64::from(grid.rows));
        let on_surface = corners
            .iter()
            .all(|c| c.is_some_and(|c| c.surface == centre.hit.surface));
        let quad = on_surface.then(|| {
            corners.map(|c| {
                let c = c.expect("checked above");
                let mut u = c.u * columns;
                // Around a sphere, the corners lie on the centre's side of the seam.
                let centre_u = centre.hit.u * columns;
                if wraps && u - centre_u > 0.5 * columns {
                    u -= columns;
                } else if wraps && centre_u - u > 0.5 * columns {
                    u += columns;
                }
                [u, c.v * rows]
            })
        });
        // A footprint over two cells wide in the parameters (at a pole, where the parameters
        // are far from the surface's geometry), or with a corner in an occluder's shadow, is
        // sampled instead.
        let span = |q: &[[f64; 2]; 4], axis: usize| {
            let (lo, hi) = q
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                    (a.min(p[axis]), b.max(p[axis]))
                });
            hi - lo
        };
        match quad {
            Some(quad)
                if span(&quad, 0) <= 2.0
                    && span(&quad, 1) <= 2.0
                    && corners.iter().all(|&c| self.lands(c).is_some()) =>
            {
                let shares: Vec<(u32, f32)> = cell_shares(&quad, grid.columns, grid.rows, wraps)
                    .into_iter()
                    .map(|((ci, cj), share)| {
                        let patch =
                            grid.first_patch + cj as usize * grid.columns as usize + ci as usize;
                        (patch as u32, share)
                    })
                    .collect();
                // A degenerate (grazing) quadrilateral covers no cell: its light still lands.
                if shares.is_empty() {
                    self.sampled_shares(i)
                } else {
                    shares
                }
            }
            _ => self.sampled_shares(i),
        }
    }

    /// The shares of pixel `i` by [`SUPERSAMPLING`]² sub-pixel rays.
    fn sampled_shares(&self, i: usize) -> Vec<(u32, f32)> {
        let w = self.projector.resolution.0 as usize;
        let (column, row) = ((i % w) as f64, (i / w) as f64);
        let mut counts: Vec<(u32, u32)> = Vec::new();
        for sy in 0..SUPERSAMPLING {
            for sx in 0..SUPERSAMPLING {
                let px = column + (f64::from(sx) + 0.5) / f64::from(SUPERSAMPLING);
                let py = row + (f64::from(sy) + 0.5) / f64::from(SUPERSAMPLING);
                let Some((hit, ..)) = self.lands(self.caster.hit_at(&self.camera, px, py)) else {
                    continue;
                };
                let patch = self.patch_of(&hit);
                match counts.iter_mut().find(|(p, _)| *p == patch) {
                    Some((_, n)) => *n += 1,
                    None => counts.push((patch, 1)),
                }
            }
        }
        let samples = (SUPERSAMPLING * SUPERSAMPLING) as f32;
        counts
            .into_iter()
            .map(|(patch, n)| (patch, n as f32 / samples))
            .collect()
    }
}

/// One row of pixels' shares: where each pixel's begin in `shares`, and all of them.
struct RowShares {
    starts: Vec<u32>,
    shares: Vec<(u32, f32)>,
}

impl ProjectorFootprints {
    /// Finds every pixel's footprint. `centre_hits` are the screens' hits of the pixel
    /// centres (as [`ScreenRaycaster::hits`] gives them for the projector's camera).
    pub fn new(
        patches: &PatchTable,
        caster: &ScreenRaycaster,
        projector: &ProjectorModel,
        occlusion: Option<&OcclusionScene>,
        centre_hits: &[Option<Hit>],
    ) -> Self {
        let (w, h) = projector.resolution;
        let tracer = Tracer {
            patches,
            caster,
            projector,
            camera: Camera::of_projector(projector),
            occlusion,
        };
        let pixels: Vec<Option<PixelFootprint>> = centre_hits
            .par_iter()
            .enumerate()
            .map(|(i, hit)| tracer.footprint(i, *hit))
            .collect();
        // The rays through the pixels' corners, (w + 1) x (h + 1), row-major.
        let stride = w as usize + 1;
        let corner_hits: Vec<Option<Hit>> = (0..stride * (h as usize + 1))
            .into_par_iter()
            .map(|k| caster.hit_at(&tracer.camera, (k % stride) as f64, (k / stride) as f64))
            .collect();
        // Row by row, each row's shares in one list: a list per pixel would cost more than
        // its shares.
        let rows: Vec<RowShares> = (0..h as usize)
            .into_par_iter()
            .map(|row| {
                let mut starts = Vec::with_capacity(w as usize);
                let mut shares = Vec::new();
                for column in 0..w as usize {
                    let i = row * w as usize + column;
                    starts.push(shares.len() as u32);
                    if let Some(centre) = &pixels[i] {
                        let corner =
                            |dc: usize, dr: usize| corner_hits[(row + dr) * stride + column + dc];
                        shares.extend(tracer.shares(
                            i,
                            centre,
                            [corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)],
                        ));
                    }
                }
                RowShares { starts, shares }
            })
            .collect();
        drop(corner_hits);
        let total: usize = rows.iter().map(|row| row.shares.len()).sum();
        let mut shares = Vec::with_capacity(total);
        let mut share_start = Vec::with_capacity(pixels.len() + 1);
        for row in rows {
            let base = shares.len() as u32;
            share_start.extend(row.starts.iter().map(|&start| base + start));
            shares.extend(row.shares);
        }
        share_start.push(shares.len() as u32);
        Self {
            resolution: (w, h),
            pixels,
            shares,
            share_start,
        }
    }

    /// The `(patch, share)` pairs of pixel `i`'s flux.
    pub fn shares(&self, i: usize) -> &[(u32, f32)] {
        &self.shares[self.share_start[i] as usize..self.share_start[i + 1] as usize]
    }

    /// For every patch, the pixels that give it light, with their shares: the inverse of
    /// [`shares`](Self::shares).
    pub fn pixels_of_patches(&self, patches: usize) -> Vec<Vec<(u32, f32)>> {
        // Counted first: lists grown by pushing hold up to twice their shares.
        let mut counts = vec![0usize; patches];
        for &(patch, _) in &self.shares {
            counts[patch as usize] += 1;
        }
        let mut lists: Vec<Vec<(u32, f32)>> = counts.into_iter().map(Vec::with_capacity).collect();
        for i in 0..self.pixels.len() {
            for &(patch, share) in self.shares(i) {
                lists[patch as usize].push((i as u32, share));
            }
        }
        lists
    }

    /// The pixel whose light covers `point` (found by projecting it into the image), if
    /// that pixel's light does land there and not on some other part of the screens.
    pub fn pixel_at(&self, camera: &Camera, point: DVec3) -> Option<usize> {
        let (w, h) = self.resolution;
        let (px, py) = camera.project(point)?;
        if !(0.0..f64::from(w)).contains(&px) || !(0.0..f64::from(h)).contains(&py) {
            return None;
        }
        let i = py as usize * w as usize + px as usize;
        let footprint = self.pixels[i].as_ref()?;
        // Within a few footprints of the pixel's own point: not hidden behind other screen.
        (footprint.position.distance_squared(point) <= 16.0 * footprint.area()).then_some(i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_footprint_shares_the_cells_it_covers_by_area() {
        // Centred on the corner of four cells, a quarter in each.
        let quad = [[0.5, 0.5], [1.5, 0.5], [1.5, 1.5], [0.5, 1.5]];
        let shares = cell_shares(&quad, 4, 4, false);
        assert_eq!(shares.len(), 4);
        for (_, share) in &shares {
            assert!((share - 0.25).abs() < 1e-6);
        }
        // Half of it off the grid: only the half inside counts.
        let quad = [[-0.5, 0.0], [0.5, 0.0], [0.5, 1.0], [-0.5, 1.0]];
        let shares = cell_shares(&quad, 4, 4, false);
        assert_eq!(shares, vec![((0, 0), 0.5)]);
        // Around a sphere the half beyond column 0 lands in the last column.
        let mut shares = cell_shares(&quad, 4, 4, true);
        shares.sort_by_key(|s| s.0);
        assert_eq!(shares, vec![((0, 0), 0.5), ((3, 0), 0.5)]);
        // A slanted quadrilateral: the shares sum to 1.
        let quad = [[1.2, 1.1], [2.9, 1.4], [2.7, 2.8], [1.1, 2.3]];
        let sum: f32 = cell_shares(&quad, 4, 4, false).iter().map(|(_, s)| s).sum();
        assert!((sum - 1.0).abs() < 1e-5);
    }
}
