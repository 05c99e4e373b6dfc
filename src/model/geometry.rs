//! Screens, the smooth surfaces they are made of, and the patches those are split into.
//!
//! Conventions (shared with the renderer): metres, right-handed, +Y up, the audience on the
//! +Z side of a screen in its local frame. Every surface is a map from the unit square
//! (u, v) to space; `u` runs left to right as the audience sees it, `v` bottom to top (or
//! from the pole outward on spheres). Normals point toward the audience, i.e. into the
//! concave side.

use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_1_SQRT_2, PI, TAU};

use crate::quadrature::gauss_legendre;

/// Rigid placement of a screen (or any object) in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Translation, metres.
    pub position: DVec3,
    /// Rotation applied before the translation.
    pub rotation: DQuat,
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose {
    /// No rotation, no translation.
    pub const IDENTITY: Self = Self {
        position: DVec3::ZERO,
        rotation: DQuat::IDENTITY,
    };

    /// A pose from a position and yaw/pitch/roll in degrees (Y, then X, then Z axes).
    pub fn from_position_ypr_deg(position: DVec3, ypr_deg: DVec3) -> Self {
        let rotation = DQuat::from_euler(
            glam::EulerRot::YXZ,
            ypr_deg.x.to_radians(),
            ypr_deg.y.to_radians(),
            ypr_deg.z.to_radians(),
        );
        Self { position, rotation }
    }

    /// Maps a point from the local frame to the world.
    pub fn transform_point(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.position
    }

    /// Maps a direction from the local frame to the world.
    pub fn transform_vector(&self, v: DVec3) -> DVec3 {
        self.rotation * v
    }
}

/// A smooth piece of screen parameterised over the unit square.
#[derive(Clone, Debug, PartialEq)]
pub enum Surface {
    /// Planar parallelogram `origin + u * edge_u + v * edge_v`, normal along
    /// `edge_u x edge_v`.
    Rectangle {
        /// Corner at (u, v) = (0, 0).
        origin: DVec3,
        /// Edge along u.
        edge_u: DVec3,
        /// Edge along v.
        edge_v: DVec3,
    },
    /// Section of a cylinder seen from inside. Point at (u, v):
    /// `base + axis * v * height + radius * (cos phi * reference + sin phi * side)` with
    /// `phi = phi_start + u * phi_span`; the normal points toward the axis.
    Cylinder {
        /// A point on the axis at v = 0.
        base: DVec3,
        /// Unit axis direction (v grows along it).
        axis: DVec3,
        /// Unit radial direction at phi = 0.
        reference: DVec3,
        /// Unit radial direction at phi = 90 degrees (`axis x reference` or its negative).
        side: DVec3,
        /// Radius, metres.
        radius: f64,
        /// Height along the axis, metres.
        height: f64,
        /// Azimuth at u = 0, radians.
        phi_start: f64,
        /// Azimuth swept from u = 0 to u = 1, radians.
        phi_span: f64,
    },
    /// Zone of a sphere seen from inside. Point at (u, v):
    /// `centre + radius * (sin theta * (cos phi * reference + sin phi * side) + cos theta * pole)`
    /// with `phi = u * TAU`, `theta = theta_start + v * (theta_end - theta_start)`; the
    /// normal points toward the centre.
    Sphere {
        /// Centre of the sphere.
        centre: DVec3,
        /// Unit direction of theta = 0.
        pole: DVec3,
        /// Unit direction of phi = 0 on the equator.
        reference: DVec3,
        /// Unit direction of phi = 90 degrees on the equator.
        side: DVec3,
        /// Radius, metres.
        radius: f64,
        /// Polar angle at v = 0, radians.
        theta_start: f64,
        /// Polar angle at v = 1, radians.
        theta_end: f64,
    },
}

/// A point on a surface with its unit normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    /// Position, metres.
    pub position: DVec3,
    /// Unit normal toward the audience.
    pub normal: DVec3,
}

impl Surface {
    /// Whether the surface is flat (form factors between its own patches vanish).
    pub fn is_planar(&self) -> bool {
        matches!(self, Surface::Rectangle { .. })
    }

    /// Position and normal at (u, v).
    pub fn point(&self, u: f64, v: f64) -> SurfacePoint {
        match *self {
            Surface::Rectangle {
                origin,
                edge_u,
                edge_v,
            } => SurfacePoint {
                position: origin + edge_u * u + edge_v * v,
                normal: edge_u.cross(edge_v).normalize(),
            },
            Surface::Cylinder {
                base,
                axis,
                reference,
                side,
                radius,
                height,
                phi_start,
                phi_span,
            } => {
                let phi = phi_start + u * phi_span;
                let radial = reference * phi.cos() + side * phi.sin();
                SurfacePoint {
                    position: base + axis * (v * height) + radial * radius,
                    normal: -radial,
                }
            }
            Surface::Sphere {
                centre,
                pole,
                reference,
                side,
                radius,
                theta_start,
                theta_end,
            } => {
                let phi = u * TAU;
                let theta = theta_start + v * (theta_end - theta_start);
                let dir =
                    (reference * phi.cos() + side * phi.sin()) * theta.sin() + pole * theta.cos();
                SurfacePoint {
                    position: centre + dir * radius,
                    normal: -dir,
                }
            }
        }
    }

    /// Area element |dP/du x dP/dv| at (u, v).
    pub fn area_density(&self, _u: f64, v: f64) -> f64 {
        match *self {
            Surface::Rectangle { edge_u, edge_v, .. } => edge_u.cross(edge_v).length(),
            Surface::Cylinder {
                radius,
                height,
                phi_span,
                ..
            } => radius * phi_span.abs() * height,
            Surface::Sphere {
                radius,
                theta_start,
                theta_end,
                ..
            } => {
                let theta = theta_start + v * (theta_end - theta_start);
                radius * radius * TAU * (theta_end - theta_start).abs() * theta.sin().abs()
            }
        }
    }

    /// Exact area of the parameter rectangle [u0, u1] x [v0, v1].
    pub fn area(&self, u0: f64, u1: f64, v0: f64, v1: f64) -> f64 {
        match *self {
            Surface::Rectangle { .. } | Surface::Cylinder { .. } => {
                self.area_density(0.0, 0.0) * (u1 - u0) * (v1 - v0)
            }
            Surface::Sphere {
                radius,
                theta_start,
                theta_end,
                ..
            } => {
                let t0 = theta_start + v0 * (theta_end - theta_start);
                let t1 = theta_start + v1 * (theta_end - theta_start);
                radius * radius * TAU * (u1 - u0) * (t0.cos() - t1.cos()).abs()
            }
        }
    }

    /// Lengths in metres of the surface along u and v, measured through its middle: the
    /// coordinates LED layouts are given in.
    pub fn extent(&self) -> (f64, f64) {
        match *self {
            Surface::Rectangle { edge_u, edge_v, .. } => (edge_u.length(), edge_v.length()),
            Surface::Cylinder {
                radius,
                height,
                phi_span,
                ..
            } => (radius * phi_span.abs(), height),
            Surface::Sphere {
                radius,
                theta_start,
                theta_end,
                ..
            } => {
                let mid = 0.5 * (theta_start + theta_end);
                (
                    radius * TAU * mid.sin().abs(),
                    radius * (theta_end - theta_start).abs(),
                )
            }
        }
    }

    /// Applies a pose to the surface.
    pub fn transformed(&self, pose: &Pose) -> Surface {
        let p = |x: DVec3| pose.transform_point(x);
        let d = |x: DVec3| pose.transform_vector(x);
        match *self {
            Surface::Rectangle {
                origin,
                edge_u,
                edge_v,
            } => Surface::Rectangle {
                origin: p(origin),
                edge_u: d(edge_u),
                edge_v: d(edge_v),
            },
            Surface::Cylinder {
                base,
                axis,
                reference,
                side,
                radius,
                height,
                phi_start,
                phi_span,
            } => Surface::Cylinder {
                base: p(base),
                axis: d(axis),
                reference: d(reference),
                side: d(side),
                radius,
                height,
                phi_start,
                phi_span,
            },
            Surface::Sphere {
                centre,
                pole,
                reference,
                side,
                radius,
                theta_start,
                theta_end,
            } => Surface::Sphere {
                centre: p(centre),
                pole: d(pole),
                reference: d(reference),
                side: d(side),
                radius,
                theta_start,
                theta_end,
            },
        }
    }
}

/// Which inner faces of a CAVE exist.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CaveFaces {
    /// The face opposite the open side.
    pub front: bool,
    /// The face at -X.
    pub left: bool,
    /// The face at +X.
    pub right: bool,
    /// The face at y = 0.
    pub floor: bool,
    /// The face at y = height.
    pub ceiling: bool,
}

impl CaveFaces {
    /// All five faces.
    pub const ALL: Self = Self {
        front: true,
        left: true,
        right: true,
        floor: true,
        ceiling: true,
    };
}

/// The shape of a screen in its local frame.
#[derive(Clone, Debug, PartialEq)]
pub enum ScreenShape {
    /// Two rectangular walls meeting at a vertical edge at 90 degrees, opening toward +Z;
    /// `columns` patches across both walls (half on each), `rows` up each wall.
    Corner {
        /// Width of each wall, metres.
        wall_width: f64,
        /// Height of both walls, metres.
        height: f64,
        /// Patches across both walls together (even).
        columns: u32,
        /// Patches up each wall.
        rows: u32,
    },
    /// Inner faces of a box x in [-w/2, w/2], y in [0, h], z in [-d, 0], open toward +Z.
    Cave {
        /// Extent along X, metres.
        width: f64,
        /// Extent along Y, metres.
        height: f64,
        /// Extent along Z, metres.
        depth: f64,
        /// The faces that exist.
        faces: CaveFaces,
        /// Patches per metre along each face edge (at least one patch per edge).
        patches_per_metre: f64,
    },
    /// Cylinder section around the Y axis, centred on -Z, concave side toward +Z.
    Cylinder {
        /// Radius, metres.
        radius: f64,
        /// Height, metres.
        height: f64,
        /// Opening angle, radians (at most a full turn).
        angle: f64,
        /// Patches around.
        columns: u32,
        /// Patches up.
        rows: u32,
    },
    /// Spherical cap around -Z (pole at (0, 0, -radius)), opening toward +Z; a hemisphere for
    /// a cap angle of 90 degrees. The centre of the sphere is the local origin.
    Dome {
        /// Radius, metres.
        radius: f64,
        /// Polar angle of the rim, radians (0 < angle <= pi).
        cap_angle: f64,
        /// Patches around the pole.
        columns: u32,
        /// Patches from the pole to the rim.
        rows: u32,
    },
    /// A closed sphere around the local origin, seen from inside (the furnace test).
    Sphere {
        /// Radius, metres.
        radius: f64,
        /// Patches around.
        columns: u32,
        /// Patches from pole to pole.
        rows: u32,
    },
}

/// A named screen: shape plus pose.
#[derive(Clone, Debug, PartialEq)]
pub struct Screen {
    /// Name used in files and the UI.
    pub name: String,
    /// Geometry in the local frame.
    pub shape: ScreenShape,
    /// Placement in the world.
    pub pose: Pose,
}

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

impl ScreenShape {
    /// The surfaces of this shape in the local frame with their patch grids, each as
    /// `(face name or "", surface, columns, rows)`.
    pub fn local_surfaces(&self) -> Vec<(&'static str, Surface, u32, u32)> {
        match *self {
            ScreenShape::Corner {
                wall_width,
                height,
                columns,
                rows,
            } => {
                let left_dir = DVec3::new(-FRAC_1_SQRT_2, 0.0, FRAC_1_SQRT_2);
                let right_dir = DVec3::new(FRAC_1_SQRT_2, 0.0, FRAC_1_SQRT_2);
                let up = DVec3::Y * height;
                let per_wall = columns / 2;
                vec![
                    (
                        "left",
                        Surface::Rectangle {
                            origin: left_dir * wall_width,
                            edge_u: -left_dir * wall_width,
                            edge_v: up,
                        },
                        per_wall,
                        rows,
                    ),
                    (
                        "right",
                        Surface::Rectangle {
                            origin: DVec3::ZERO,
                            edge_u: right_dir * wall_width,
                            edge_v: up,
                        },
                        columns - per_wall,
                        rows,
                    ),
                ]
            }
            ScreenShape::Cave {
                width: w,
                height: h,
                depth: d,
                faces,
                patches_per_metre,
            } => {
                let count = |len: f64| ((len * patches_per_metre).round() as u32).max(1);
                let mut out = Vec::new();
                let mut face = |name, on: bool, origin: DVec3, eu: DVec3, ev: DVec3| {
                    if on {
                        let surface = Surface::Rectangle {
                            origin,
                            edge_u: eu,
                            edge_v: ev,
                        };
                        out.push((name, surface, count(eu.length()), count(ev.length())));
                    }
                };
                let hw = 0.5 * w;
                face(
                    "front",
                    faces.front,
                    DVec3::new(-hw, 0.0, -d),
                    DVec3::X * w,
                    DVec3::Y * h,
                );
                face(
                    "left",
                    faces.left,
                    DVec3::new(-hw, 0.0, 0.0),
                    DVec3::NEG_Z * d,
                    DVec3::Y * h,
                );
                face(
                    "right",
                    faces.right,
                    DVec3::new(hw, 0.0, -d),
                    DVec3::Z * d,
                    DVec3::Y * h,
                );
                face(
                    "floor",
                    faces.floor,
                    DVec3::new(-hw, 0.0, 0.0),
                    DVec3::X * w,
                    DVec3::NEG_Z * d,
                );
                face(
                    "ceiling",
                    faces.ceiling,
                    DVec3::new(-hw, h, -d),
                    DVec3::X * w,
                    DVec3::Z * d,
                );
                out
            }
            ScreenShape::Cylinder {
                radius,
                height,
                angle,
                columns,
                rows,
            } => vec![(
                "",
                Surface::Cylinder {
                    base: DVec3::ZERO,
                    axis: DVec3::Y,
                    reference: DVec3::NEG_Z,
                    side: DVec3::X,
                    radius,
                    height,
                    phi_start: -0.5 * angle,
                    phi_span: angle,
                },
                columns,
                rows,
            )],
            ScreenShape::Dome {
                radius,
                cap_angle,
                columns,
                rows,
            } => vec![("", sphere_zone(radius, 0.0, cap_angle), columns, rows)],
            ScreenShape::Sphere {
                radius,
                columns,
                rows,
            } => vec![("", sphere_zone(radius, 0.0, PI), columns, rows)],
        }
    }

    /// Number of patches the shape is split into.
    pub fn patch_count(&self) -> u64 {
        self.local_surfaces()
            .iter()
            .map(|(_, _, c, r)| u64::from(*c) * u64::from(*r))
            .sum()
    }
}

fn sphere_zone(radius: f64, theta_start: f64, theta_end: f64) -> Surface {
    // Pole toward -Z so the bowl opens toward the audience; phi runs counter-clockwise as
    // the audience sees it, starting at the top.
    Surface::Sphere {
        centre: DVec3::ZERO,
        pole: DVec3::NEG_Z,
        reference: DVec3::Y,
        side: DVec3::NEG_X,
        radius,
        theta_start,
        theta_end,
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
    pub fn build(screens: &[Screen]) -> Self {
        let mut table = PatchTable::default();
        for (screen_index, screen) in screens.iter().enumerate() {
            for (face, local, columns, rows) in screen.shape.local_surfaces() {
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

    fn corner() -> Screen {
        Screen {
            name: "corner".into(),
            shape: ScreenShape::Corner {
                wall_width: 0.07,
                height: 0.1,
                columns: 84,
                rows: 60,
            },
            pose: Pose::IDENTITY,
        }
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
            Screen {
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
            Screen {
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
        let sphere = Screen {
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
        let cave = Screen {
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
