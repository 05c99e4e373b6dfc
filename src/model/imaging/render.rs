//! Rendering per-patch quantities into camera images by ray casting: what the viewer
//! perceives, what the projector must be sent, the target as the viewer sees it.
//!
//! Each pixel's ray is cast once against a BVH of the patches (two triangles per patch) and
//! the hit is kept as a surface point `(surface, u, v)`; any number of fields can then be
//! shaded from the same hits. Shading is bilinear between patch centres over the surface's
//! grid (smooth across patches, clamped at surface borders, wrapped around spheres).

use glam::{DVec3, Vec3A};
use obvhs::{cwbvh::CwBvh, ray::Ray, ray::RayHit, triangle::Triangle};
use rayon::prelude::*;

use crate::field::RgbField;
use crate::geometry::bvh::traceable_cwbvh;
use crate::geometry::{PatchTable, Surface};
use crate::imaging::camera::Camera;

/// Where a pixel's ray meets the screens.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Index of the surface hit.
    pub surface: u32,
    /// Surface parameter along u.
    pub u: f64,
    /// Surface parameter along v.
    pub v: f64,
}

/// The screens as triangles, ready for ray casting.
pub struct ScreenRaycaster {
    bvh: CwBvh,
    triangles: Vec<Triangle>,
    /// Surface index and the (u, v) parameters of each triangle's vertices.
    parameters: Vec<(u32, [[f64; 2]; 3])>,
    /// The patch each triangle is half of.
    patch_of: Vec<u32>,
}

impl std::fmt::Debug for ScreenRaycaster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScreenRaycaster")
            .field("triangles", &self.triangles.len())
            .finish()
    }
}

fn to_vec3a(v: DVec3) -> Vec3A {
    Vec3A::new(v.x as f32, v.y as f32, v.z as f32)
}

/// A triangle's vertices in f64.
fn vertices(triangle: &Triangle) -> [DVec3; 3] {
    [triangle.v0, triangle.v1, triangle.v2].map(|v| DVec3::new(v.x.into(), v.y.into(), v.z.into()))
}

/// The Gram determinant `|e1|^2 |e2|^2 - (e1 . e2)^2` of a triangle's edges from its first
/// vertex (four times its squared area): zero, or below rounding, for a degenerate one.
fn barycentric_denominator(triangle: &Triangle) -> f64 {
    let [a, b, c] = vertices(triangle);
    let (e1, e2) = (b - a, c - a);
    let (d11, d12, d22) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
    let denominator = d11 * d22 - d12 * d12;
    if denominator > 1e-12 * d11 * d22 {
        denominator
    } else {
        0.0
    }
}

impl ScreenRaycaster {
    /// Builds the BVH over every patch.
    pub fn new(patches: &PatchTable) -> Self {
        let mut triangles = Vec::with_capacity(2 * patches.len());
        let mut parameters = Vec::with_capacity(2 * patches.len());
        let mut patch_of = Vec::with_capacity(2 * patches.len());
        for x in 0..patches.len() {
            let c = patches.corners(x);
            let [u0, u1, v0, v1] = patches.cells[x];
            let uv = [[u0, v0], [u1, v0], [u1, v1], [u0, v1]];
            for [a, b, d] in [[0, 1, 2], [0, 2, 3]] {
                let triangle = Triangle {
                    v0: to_vec3a(c[a]),
                    v1: to_vec3a(c[b]),
                    v2: to_vec3a(c[d]),
                };
                // A patch at a pole (a dome's or a sphere's) is a triangle or a point: its
                // degenerate half cannot be hit, and a ray grazing it would have no
                // barycentric coordinates.
                if barycentric_denominator(&triangle) > 0.0 {
                    triangles.push(triangle);
                    parameters.push((patches.surface_of[x], [uv[a], uv[b], uv[d]]));
                    patch_of.push(x as u32);
                }
            }
        }
        let bvh = traceable_cwbvh(&triangles);
        Self {
            bvh,
            triangles,
            parameters,
            patch_of,
        }
    }

    /// The first screen point along a ray (unit `direction`), if any.
    pub fn cast_ray(&self, origin: DVec3, direction: DVec3) -> Option<Hit> {
        let ray = Ray::new(to_vec3a(origin), to_vec3a(direction), 0.0, f32::INFINITY);
        let hit = self.first_hit(ray, None)?;
        let index = self.bvh.primitive_indices[hit.primitive_id as usize] as usize;
        let triangle = &self.triangles[index];
        // Barycentric coordinates of the hit point (obvhs' helper assumes unit-area
        // triangles), in f64.
        let point = origin + direction * f64::from(hit.t);
        let [a, b, c] = vertices(triangle);
        let (e1, e2, q) = (b - a, c - a, point - a);
        let (d11, d12, d22) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
        let (q1, q2) = (q.dot(e1), q.dot(e2));
        // Never zero: degenerate triangles are left out of the BVH.
        let denominator = d11 * d22 - d12 * d12;
        let b1 = ((d22 * q1 - d12 * q2) / denominator).clamp(0.0, 1.0);
        let b2 = ((d11 * q2 - d12 * q1) / denominator).clamp(0.0, 1.0 - b1);
        let b0 = 1.0 - b1 - b2;
        let (surface, p) = self.parameters[index];
        Some(Hit {
            surface,
            u: b0 * p[0][0] + b1 * p[1][0] + b2 * p[2][0],
            v: b0 * p[0][1] + b1 * p[1][1] + b2 * p[2][1],
        })
    }

    /// Whether a screen lies across the segment from `from` to patch `patch`: what keeps
    /// a projector's light off a patch behind another part of the screens. The segment
    /// ends on the patch's own flat triangles, where the pixels' rays meet it (at the
    /// centroid of the larger: a curved patch's centre lies a little behind them, and
    /// aimed at it a slanting ray would cross a neighbour's triangle first); those
    /// triangles are passed over.
    pub fn blocked(&self, from: DVec3, patches: &PatchTable, patch: usize) -> bool {
        let [a, b, c, d] = patches.corners(patch);
        let halves = [(a, b, c), (a, c, d)];
        let area = |&(p, q, r): &(DVec3, DVec3, DVec3)| (q - p).cross(r - p).length();
        let (p, q, r) = if area(&halves[0]) >= area(&halves[1]) {
            halves[0]
        } else {
            halves[1]
        };
        let toward = (p + q + r) / 3.0 - from;
        let length = toward.length();
        if length == 0.0 {
            return false;
        }
        // A millionth short of the patch: single precision cannot place a hit closer.
        let ray = Ray::new(
            to_vec3a(from),
            to_vec3a(toward / length),
            0.0,
            (length * (1.0 - 1e-6)) as f32,
        );
        self.first_hit(ray, Some(patch)).is_some()
    }

    /// The nearest triangle along `ray` within its span, passing over those of patch
    /// `except`.
    fn first_hit(&self, ray: Ray, except: Option<usize>) -> Option<RayHit> {
        let mut hit = RayHit::none();
        let found = self.bvh.ray_traverse(ray, &mut hit, |r, id| {
            let index = self.bvh.primitive_indices[id] as usize;
            if except == Some(self.patch_of[index] as usize) {
                f32::INFINITY
            } else {
                self.triangles[index].intersect(r)
            }
        });
        found.then_some(hit)
    }

    /// The screen point `camera` sees at pixel coordinates `(px, py)`. A ray along the
    /// shared edge of two triangles can slip between them; it is cast again a thousandth
    /// of a pixel aside, in two directions that no edge through the pixel can both lie
    /// along (a single diagonal nudge stays on a 45-degree edge).
    pub fn hit_at(&self, camera: &Camera, px: f64, py: f64) -> Option<Hit> {
        const NUDGES: [(f64, f64); 3] = [(0.0, 0.0), (1e-3, -0.37e-3), (-0.29e-3, 1e-3)];
        NUDGES.iter().find_map(|&(dx, dy)| {
            let (origin, direction) = camera.ray(px + dx, py + dy);
            self.cast_ray(origin, direction)
        })
    }

    /// The hit of every pixel of `camera`, row-major from the top-left.
    pub fn hits(&self, camera: &Camera) -> Vec<Option<Hit>> {
        let (w, h) = camera.resolution;
        (0..w as usize * h as usize)
            .into_par_iter()
            .map(|i| {
                let (px, py) = ((i % w as usize) as f64 + 0.5, (i / w as usize) as f64 + 0.5);
                self.hit_at(camera, px, py)
            })
            .collect()
    }
}

/// The four patches whose values a surface point interpolates between, with their
/// bilinear weights (summing to 1): the patch centres around it on its surface's grid,
/// clamped at the surface's borders and wrapped around spheres.
pub fn taps(patches: &PatchTable, hit: &Hit) -> [(usize, f64); 4] {
    let grid = &patches.surfaces[hit.surface as usize];
    let (cols, rows) = (grid.columns as i64, grid.rows as i64);
    let wraps = matches!(grid.surface, Surface::Sphere { .. });
    let gu = hit.u * cols as f64 - 0.5;
    let gv = hit.v * rows as f64 - 0.5;
    let (i0, j0) = (gu.floor() as i64, gv.floor() as i64);
    let (fu, fv) = (gu - i0 as f64, gv - j0 as f64);
    // Integer division is slow, and this runs for every pixel of every image: the columns
    // need wrapping only just outside the grid.
    let column = |i: i64| {
        if (0..cols).contains(&i) {
            i
        } else if wraps {
            i.rem_euclid(cols)
        } else {
            i.clamp(0, cols - 1)
        }
    };
    let row = |j: i64| grid.first_patch + (j.clamp(0, rows - 1) * cols) as usize;
    let (left, right) = (column(i0) as usize, column(i0 + 1) as usize);
    let (top, bottom) = (row(j0), row(j0 + 1));
    [
        (top + left, (1.0 - fu) * (1.0 - fv)),
        (top + right, fu * (1.0 - fv)),
        (bottom + left, (1.0 - fu) * fv),
        (bottom + right, fu * fv),
    ]
}

/// Smoothly interpolated value of a per-patch field at a surface point.
pub fn sample(patches: &PatchTable, field: &RgbField, hit: &Hit) -> [f64; 3] {
    interpolate(&taps(patches, hit), field)
}

/// A per-patch field's value at a point with the bilinear weights `taps` (as [`taps`] gives
/// them): for a point whose weights are known already.
pub fn interpolate(taps: &[(usize, f64); 4], field: &RgbField) -> [f64; 3] {
    std::array::from_fn(|c| taps.iter().map(|&(x, w)| w * field[c][x]).sum())
}

/// Bilinear sample of a row-major image at pixel coordinates (centres at +0.5), clamped at
/// the borders.
pub fn bilinear(image: &[[f64; 3]], width: u32, height: u32, px: f64, py: f64) -> [f64; 3] {
    let (w, h) = (i64::from(width), i64::from(height));
    let (gx, gy) = (px - 0.5, py - 0.5);
    let (x0, y0) = (gx.floor() as i64, gy.floor() as i64);
    let (fx, fy) = (gx - x0 as f64, gy - y0 as f64);
    let at = |x: i64, y: i64| image[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize];
    std::array::from_fn(|c| {
        (1.0 - fx) * (1.0 - fy) * at(x0, y0)[c]
            + fx * (1.0 - fy) * at(x0 + 1, y0)[c]
            + (1.0 - fx) * fy * at(x0, y0 + 1)[c]
            + fx * fy * at(x0 + 1, y0 + 1)[c]
    })
}

/// Renders a per-patch field through precomputed hits; pixels that see no screen get
/// `background`.
pub fn shade(
    patches: &PatchTable,
    hits: &[Option<Hit>],
    field: &RgbField,
    background: [f64; 3],
) -> Vec<[f64; 3]> {
    hits.par_iter()
        .map(|hit| match hit {
            Some(h) => sample(patches, field, h),
            None => background,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{PlacedScreen, Pose, ScreenShape};
    use crate::imaging::camera::Projection;

    /// Inside a closed sphere every patch is in sight; from outside, the far half is
    /// behind the near one; a corner seen from in front hides nothing.
    /// The patches of one screen of `shape`, unmoved.
    fn one_screen(shape: ScreenShape) -> PatchTable {
        PatchTable::build(&[PlacedScreen {
            name: "screen".into(),
            shape,
            pose: Pose::IDENTITY,
        }])
    }

    #[test]
    fn only_screens_in_the_way_block_a_patch_never_its_own_triangles() {
        let sphere = one_screen(ScreenShape::Dome {
            radius: 1.0,
            cap_angle: std::f64::consts::PI,
            columns: 24,
            rows: 12,
        });
        let caster = ScreenRaycaster::new(&sphere);
        let centre = sphere.centres.iter().sum::<DVec3>() / sphere.len() as f64;
        assert!((0..sphere.len()).all(|x| !caster.blocked(centre, &sphere, x)));
        let outside = centre + DVec3::new(0.3, 0.2, 5.0);
        let toward = (outside - centre).normalize();
        let mut far = 0;
        for x in 0..sphere.len() {
            let side = (sphere.centres[x] - centre).dot(toward);
            if side < -0.2 {
                assert!(caster.blocked(outside, &sphere, x), "patch {x}");
                far += 1;
            }
            if side > 0.2 {
                assert!(!caster.blocked(outside, &sphere, x), "patch {x}");
            }
        }
        assert!(far > 80, "{far}");

        let corner = one_screen(ScreenShape::Corner {
            wall_width: 1.0,
            height: 1.0,
            columns: 20,
            rows: 10,
        });
        let caster = ScreenRaycaster::new(&corner);
        let front = DVec3::new(0.1, 0.5, 3.0);
        assert!((0..corner.len()).all(|x| !caster.blocked(front, &corner, x)));

        // The inside of a full cylinder is convex: from anywhere in it, every patch is in
        // sight, also through tall thin cells met at a slant, whose centres lie well
        // behind their flat triangles.
        let cylinder = one_screen(ScreenShape::Cylinder {
            radius: 3.0,
            height: 3.0,
            angle: std::f64::consts::TAU,
            columns: 36,
            rows: 100,
        });
        let caster = ScreenRaycaster::new(&cylinder);
        let middle = cylinder.centres.iter().sum::<DVec3>() / cylinder.len() as f64;
        for offset in [
            DVec3::ZERO,
            DVec3::new(1.5, 0.3, 0.0),
            DVec3::new(-0.7, 1.2, 2.1),
            DVec3::new(2.5, -1.4, 0.9),
        ] {
            let from = middle + offset;
            let blocked = (0..cylinder.len())
                .filter(|&x| caster.blocked(from, &cylinder, x))
                .count();
            assert_eq!(blocked, 0, "from {from}");
        }
    }

    #[test]
    fn a_linear_field_renders_as_itself() {
        let patches = PatchTable::build(&[PlacedScreen {
            name: "corner".into(),
            shape: ScreenShape::Corner {
                wall_width: 1.0,
                height: 1.0,
                columns: 20,
                rows: 10,
            },
            pose: Pose::IDENTITY,
        }]);
        // Field = height of the patch centre: bilinear interpolation reproduces it exactly
        // away from the top and bottom rows.
        let ys: Vec<f64> = patches.centres.iter().map(|c| c.y).collect();
        let field = RgbField::grey(&ys);
        let camera = Camera::looking_at(
            DVec3::new(0.0, 0.5, 3.0),
            DVec3::new(0.0, 0.5, 0.0),
            DVec3::Y,
            Projection::Orthographic { height: 1.2 },
            (120, 100),
        );
        let caster = ScreenRaycaster::new(&patches);
        let hits = caster.hits(&camera);
        let image = shade(&patches, &hits, &field, [-1.0; 3]);
        let mut checked = 0;
        for (i, hit) in hits.iter().enumerate() {
            let (px, py) = ((i % 120) as f64 + 0.5, (i / 120) as f64 + 0.5);
            let (origin, _) = camera.ray(px, py);
            if let Some(h) = hit {
                let y = patches.surfaces[h.surface as usize]
                    .surface
                    .point(h.u, h.v)
                    .position
                    .y;
                if (0.05..0.95).contains(&y) {
                    assert!(
                        (image[i][0] - y).abs() < 1e-3,
                        "pixel {i}: {} vs {y}",
                        image[i][0]
                    );
                    assert!((origin.y - y).abs() < 1e-3);
                    checked += 1;
                }
            } else {
                assert_eq!(image[i], [-1.0; 3]);
            }
        }
        assert!(checked > 5000, "{checked}");
    }

    /// A dome closed to a sphere has degenerate patches at both poles; rays through the
    /// poles and the pixel corners around them still find a point of the screen.
    #[test]
    fn rays_through_a_closed_domes_poles_hit_the_screen() {
        let patches = PatchTable::build(&[PlacedScreen {
            name: "dome".into(),
            shape: ScreenShape::Dome {
                radius: 0.07,
                cap_angle: std::f64::consts::PI,
                columns: 84,
                rows: 60,
            },
            pose: Pose::IDENTITY,
        }]);
        let caster = ScreenRaycaster::new(&patches);
        // Along the axis onto each pole, and a projector's view of the closed side.
        let views = [
            (DVec3::new(0.0, 0.0, 1.0), DVec3::ZERO),
            (DVec3::new(0.0, 0.0, -1.0), DVec3::ZERO),
            (DVec3::new(0.0, 0.05, 0.45), DVec3::new(0.0, 0.05, 0.0)),
        ];
        for (position, target) in views {
            let camera = Camera::looking_at(
                position,
                target,
                DVec3::Y,
                Projection::Perspective {
                    fov_y: 16f64.to_radians(),
                    shift: (0.0, 0.0),
                },
                (256, 192),
            );
            let mut hits = 0;
            for py in 0..=192 {
                for px in 0..=256 {
                    if let Some(hit) = caster.hit_at(&camera, f64::from(px), f64::from(py)) {
                        assert!(hit.u.is_finite() && hit.v.is_finite(), "{hit:?}");
                        hits += 1;
                    }
                }
            }
            assert!(hits > 1000, "{hits} hits from {position}");
        }
    }

    #[test]
    fn taps_wrap_around_a_sphere_and_clamp_at_a_border() {
        let screen = |shape| PlacedScreen {
            name: "s".into(),
            shape,
            pose: Pose::IDENTITY,
        };
        let patches = PatchTable::build(&[
            screen(ScreenShape::Sphere {
                radius: 1.0,
                columns: 8,
                rows: 4,
            }),
            screen(ScreenShape::Corner {
                wall_width: 1.0,
                height: 1.0,
                columns: 8,
                rows: 4,
            }),
        ]);
        let grid = &patches.surfaces[1];
        let (f, columns, rows) = (grid.first_patch, grid.columns as usize, grid.rows as usize);
        let indices = |surface: u32, u: f64, v: f64| -> Vec<usize> {
            taps(&patches, &Hit { surface, u, v })
                .iter()
                .map(|&(x, _)| x)
                .collect()
        };
        // Left of the first column's centre: the last column is the left neighbour.
        assert_eq!(indices(0, 0.01, 0.3), vec![7, 0, 15, 8]);
        // Right of the last column's centre: the first column is the right neighbour.
        assert_eq!(indices(0, 0.99, 0.3), vec![7, 0, 15, 8]);
        // The same points on a screen that does not wrap take their own column twice.
        let (last, row) = (f + columns - 1, columns);
        assert_eq!(indices(1, 0.01, 0.3), vec![f, f, f + row, f + row]);
        assert_eq!(
            indices(1, 0.99, 0.3),
            vec![last, last, last + row, last + row]
        );
        // Above the top row's centre and below the bottom's, the rows clamp.
        let (u, bottom) = (1.7 / columns as f64, f + (rows - 1) * row);
        assert_eq!(indices(1, u, 0.01), vec![f + 1, f + 2, f + 1, f + 2]);
        assert_eq!(
            indices(1, u, 0.99),
            vec![bottom + 1, bottom + 2, bottom + 1, bottom + 2]
        );
        let weights: f64 = taps(
            &patches,
            &Hit {
                surface: 0,
                u: 0.37,
                v: 0.61,
            },
        )
        .iter()
        .map(|&(_, w)| w)
        .sum();
        assert!((weights - 1.0).abs() < 1e-12);
    }
}
