//! The patch table: every surface split into its grid of patches, struct-of-arrays.

use glam::DVec3;

use super::quadrature::gauss_legendre;
use super::shape::LocalSurface;
use super::{PlacedScreen, Surface};

/// One patched surface of a screen.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceGrid {
    /// `screen` or `screen/face`, unique within an installation.
    pub name: String,
    /// Index of the owning screen.
    pub screen: usize,
    /// The surface in world coordinates.
    pub surface: Surface,
    /// Patches along u.
    pub columns: u32,
    /// Patches along v.
    pub rows: u32,
    /// Index of the surface's first patch in the patch table.
    pub first_patch: usize,
}

impl SurfaceGrid {
    /// The patch indices of this surface.
    pub fn patch_range(&self) -> std::ops::Range<usize> {
        self.first_patch..self.first_patch + (self.columns * self.rows) as usize
    }
}

/// All patches of an installation, struct-of-arrays. Patches of one surface are
/// contiguous, in row-major order (`index = first + j * columns + i`).
#[derive(Clone, Debug, Default)]
pub struct PatchTable {
    /// The patched surfaces, in patch order.
    pub surfaces: Vec<SurfaceGrid>,
    /// Patch centre (the surface point at the middle of its parameter cell), metres.
    pub centres: Vec<DVec3>,
    /// Unit normal at the centre, toward the audience.
    pub normals: Vec<DVec3>,
    /// Exact patch area, square metres.
    pub areas: Vec<f64>,
    /// Index into `surfaces`.
    pub surface_of: Vec<u32>,
    /// Grid position `(i, j)` within the surface: i along u, j along v.
    pub grid: Vec<(u32, u32)>,
    /// Parameter cell `[u0, u1, v0, v1]` of each patch on its surface.
    pub cells: Vec<[f64; 4]>,
}

impl PatchTable {
    /// Splits every screen into its patches.
    pub fn build(screens: &[PlacedScreen]) -> Self {
        let mut table = PatchTable::default();
        for (screen_index, screen) in screens.iter().enumerate() {
            for LocalSurface {
                face,
                surface: local,
                columns,
                rows,
            } in screen.shape.local_surfaces()
            {
                let name = if face.is_empty() {
                    screen.name.clone()
                } else {
                    format!("{}/{face}", screen.name)
                };
                let surface = local.transformed(&screen.pose);
                let grid = SurfaceGrid {
                    name,
                    screen: screen_index,
                    surface,
                    columns,
                    rows,
                    first_patch: table.len(),
                };
                table.push_surface(grid);
            }
        }
        table
    }

    fn push_surface(&mut self, grid: SurfaceGrid) {
        let surface_index = self.surfaces.len() as u32;
        let (nu, nv) = (grid.columns, grid.rows);
        for j in 0..nv {
            for i in 0..nu {
                let cell = [
                    f64::from(i) / f64::from(nu),
                    f64::from(i + 1) / f64::from(nu),
                    f64::from(j) / f64::from(nv),
                    f64::from(j + 1) / f64::from(nv),
                ];
                let centre = grid
                    .surface
                    .point(0.5 * (cell[0] + cell[1]), 0.5 * (cell[2] + cell[3]));
                self.centres.push(centre.position);
                self.normals.push(centre.normal);
                self.areas
                    .push(grid.surface.area(cell[0], cell[1], cell[2], cell[3]));
                self.surface_of.push(surface_index);
                self.grid.push((i, j));
                self.cells.push(cell);
            }
        }
        self.surfaces.push(grid);
    }

    /// Number of patches.
    pub fn len(&self) -> usize {
        self.centres.len()
    }

    /// Whether there are no patches.
    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    /// The surface a patch lies on.
    pub fn surface(&self, patch: usize) -> &SurfaceGrid {
        &self.surfaces[self.surface_of[patch] as usize]
    }

    /// The patch of surface `surface` that contains the parameter point `(u, v)` (clamped to
    /// the surface).
    pub fn patch_at(&self, surface: usize, u: f64, v: f64) -> usize {
        let grid = &self.surfaces[surface];
        let cell = |t: f64, count: u32| {
            ((t * f64::from(count)) as i64).clamp(0, i64::from(count) - 1) as usize
        };
        grid.first_patch + cell(v, grid.rows) * grid.columns as usize + cell(u, grid.columns)
    }

    /// Whether the patch is flat.
    pub fn is_planar(&self, patch: usize) -> bool {
        self.surface(patch).surface.is_planar()
    }

    /// The corners of a patch, counter-clockwise as seen from its front, in (u, v) order
    /// (0,0), (1,0), (1,1), (0,1) of its cell. Exact for planar patches.
    pub fn corners(&self, patch: usize) -> [DVec3; 4] {
        let s = &self.surface(patch).surface;
        let [u0, u1, v0, v1] = self.cells[patch];
        [
            s.point(u0, v0).position,
            s.point(u1, v0).position,
            s.point(u1, v1).position,
            s.point(u0, v1).position,
        ]
    }

    /// Largest distance from the centre to a corner: the patch's size for deciding how
    /// finely to integrate.
    pub fn radius(&self, patch: usize) -> f64 {
        let c = self.centres[patch];
        self.corners(patch)
            .iter()
            .map(|p| p.distance(c))
            .fold(0.0, f64::max)
    }

    /// Tensor Gauss–Legendre points of a patch: `(position, normal, weight)`, weights summing
    /// to the patch's exact area.
    pub fn quadrature(&self, patch: usize, order_u: usize, order_v: usize) -> Vec<SamplePoint> {
        let s = &self.surface(patch).surface;
        let [u0, u1, v0, v1] = self.cells[patch];
        let (ru, rv) = (gauss_legendre(order_u), gauss_legendre(order_v));
        let mut points = Vec::with_capacity(order_u * order_v);
        let mut total = 0.0;
        for (&tv, &wv) in rv.nodes.iter().zip(&rv.weights) {
            let v = v0 + tv * (v1 - v0);
            for (&tu, &wu) in ru.nodes.iter().zip(&ru.weights) {
                let u = u0 + tu * (u1 - u0);
                let p = s.point(u, v);
                let weight = wu * wv * s.area_density(u, v) * (u1 - u0) * (v1 - v0);
                total += weight;
                points.push(SamplePoint {
                    position: p.position,
                    normal: p.normal,
                    weight,
                });
            }
        }
        // The rule integrates the area element to within a few ulps on flat and cylindrical
        // patches; on spheres it is off by O(h^(2n)), which this removes, so that the
        // weights always add up to the patch's exact area.
        let scale = self.areas[patch] / total;
        for point in &mut points {
            point.weight *= scale;
        }
        points
    }

    /// Total area, square metres.
    pub fn total_area(&self) -> f64 {
        self.areas.iter().sum()
    }
}

/// One quadrature point on a patch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SamplePoint {
    /// Position, metres.
    pub position: DVec3,
    /// Unit normal.
    pub normal: DVec3,
    /// Area weight, square metres.
    pub weight: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CaveFaces, Pose, ScreenShape};
    use glam::DVec3;
    use std::f64::consts::PI;

    fn corner() -> PlacedScreen {
        PlacedScreen::paper_corner(84, 60)
    }

    #[test]
    fn corner_walls_are_perpendicular_and_face_the_audience() {
        let table = PatchTable::build(&[corner()]);
        assert_eq!(table.len(), 84 * 60);
        assert_eq!(table.surfaces.len(), 2);
        let left = table.normals[0];
        let right = table.normals[table.len() - 1];
        assert!(left.dot(right).abs() < 1e-12);
        assert!(left.z > 0.0 && right.z > 0.0);
        assert!((table.total_area() - 2.0 * 0.07 * 0.1).abs() < 1e-12);
        // The walls meet: the last left column and the first right column share x = 0.
        let left_edge = table.corners(41)[1];
        let right_edge = table.corners(table.surfaces[1].first_patch)[0];
        assert!(left_edge.distance(right_edge) < 1e-12);
    }

    #[test]
    fn curved_normals_point_into_the_concave_side() {
        let screens = [
            PlacedScreen {
                name: "cyl".into(),
                shape: ScreenShape::Cylinder {
                    radius: 2.0,
                    height: 1.0,
                    angle: PI,
                    columns: 16,
                    rows: 4,
                },
                pose: Pose::IDENTITY,
            },
            PlacedScreen {
                name: "dome".into(),
                shape: ScreenShape::Dome {
                    radius: 1.5,
                    cap_angle: 0.5 * PI,
                    columns: 16,
                    rows: 8,
                },
                pose: Pose::IDENTITY,
            },
        ];
        let table = PatchTable::build(&screens);
        for x in 0..table.len() {
            let towards_axis = match table.surface(x).surface {
                Surface::Cylinder { .. } => {
                    -DVec3::new(table.centres[x].x, 0.0, table.centres[x].z)
                }
                _ => -table.centres[x],
            };
            assert!(table.normals[x].dot(towards_axis.normalize()) > 0.999);
        }
    }

    #[test]
    fn exact_areas_add_up() {
        let sphere = PlacedScreen {
            name: "s".into(),
            shape: ScreenShape::Sphere {
                radius: 2.0,
                columns: 12,
                rows: 9,
            },
            pose: Pose::from_position_ypr_deg(DVec3::new(1.0, 2.0, 3.0), DVec3::new(10., 20., 30.)),
        };
        let table = PatchTable::build(&[sphere]);
        assert!((table.total_area() - 4.0 * PI * 4.0).abs() < 1e-9);
        for x in 0..table.len() {
            let q: f64 = table.quadrature(x, 3, 3).iter().map(|p| p.weight).sum();
            assert!((q - table.areas[x]).abs() < 1e-12 * table.areas[x].max(1.0));
        }
    }

    #[test]
    fn cave_faces_close_a_box() {
        let cave = PlacedScreen {
            name: "cave".into(),
            shape: ScreenShape::Cave {
                width: 3.0,
                height: 2.5,
                depth: 3.0,
                faces: CaveFaces::ALL,
                patches_per_metre: 4.0,
            },
            pose: Pose::IDENTITY,
        };
        let table = PatchTable::build(&[cave]);
        assert_eq!(table.surfaces.len(), 5);
        let centre = DVec3::new(0.0, 1.25, -1.5);
        for x in 0..table.len() {
            assert!(table.normals[x].dot(centre - table.centres[x]) > 0.0);
        }
        let area = 3.0 * 2.5 + 2.0 * 3.0 * 2.5 + 2.0 * 3.0 * 3.0;
        assert!((table.total_area() - area).abs() < 1e-9);
    }
}
