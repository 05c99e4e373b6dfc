//! Screen shapes (corner, CAVE, cylinder, dome, sphere) and the surfaces each is made of,
//! in the screen's local frame.

use glam::DVec3;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_1_SQRT_2, PI};

use super::{Pose, Surface};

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
    /// The front face alone: a flat wall.
    pub const FRONT: Self = Self {
        front: true,
        left: false,
        right: false,
        floor: false,
        ceiling: false,
    };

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
pub struct PlacedScreen {
    /// Name used in files and the UI.
    pub name: String,
    /// Geometry in the local frame.
    pub shape: ScreenShape,
    /// Placement in the world.
    pub pose: Pose,
}

impl PlacedScreen {
    /// The paper's tabletop corner (two 7 cm x 10 cm walls at a right angle, at the origin)
    /// with `columns` across both walls and `rows` up them: the fixture of many tests.
    pub fn paper_corner(columns: u32, rows: u32) -> Self {
        Self {
            name: "corner".into(),
            shape: ScreenShape::Corner {
                wall_width: 0.07,
                height: 0.1,
                columns,
                rows,
            },
            pose: Pose::IDENTITY,
        }
    }

    /// A flat `width` x `height` screen (a CAVE's front face, one metre in front of
    /// `pose`'s origin, x in [-width/2, width/2] and y in [0, height] of its frame), facing
    /// +Z there: the fixture of the shading tests.
    #[cfg(test)]
    pub(crate) fn panel(
        name: &str,
        (width, height): (f64, f64),
        per_metre: f64,
        pose: Pose,
    ) -> Self {
        Self {
            name: name.into(),
            shape: ScreenShape::Cave {
                width,
                height,
                depth: 1.0,
                faces: super::CaveFaces::FRONT,
                patches_per_metre: per_metre,
            },
            pose,
        }
    }
}

/// One surface of a shape in the shape's local frame, with its patch grid.
#[derive(Clone, Debug, PartialEq)]
pub struct LocalSurface {
    /// Face name (`left`, `front`, ...), empty for single-surface shapes.
    pub face: &'static str,
    /// The surface in the local frame.
    pub surface: Surface,
    /// Patches along u.
    pub columns: u32,
    /// Patches along v.
    pub rows: u32,
}

impl ScreenShape {
    /// The surfaces of this shape in the local frame with their patch grids.
    pub fn local_surfaces(&self) -> Vec<LocalSurface> {
        let single = |surface, columns, rows| {
            vec![LocalSurface {
                face: "",
                surface,
                columns,
                rows,
            }]
        };
        match *self {
            ScreenShape::Corner {
                wall_width,
                height,
                columns,
                rows,
            } => corner_surfaces(wall_width, height, columns, rows),
            ScreenShape::Cave {
                width,
                height,
                depth,
                faces,
                patches_per_metre,
            } => cave_surfaces(width, height, depth, faces, patches_per_metre),
            ScreenShape::Cylinder {
                radius,
                height,
                angle,
                columns,
                rows,
            } => single(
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
            ),
            ScreenShape::Dome {
                radius,
                cap_angle,
                columns,
                rows,
            } => single(sphere_zone(radius, 0.0, cap_angle), columns, rows),
            ScreenShape::Sphere {
                radius,
                columns,
                rows,
            } => single(sphere_zone(radius, 0.0, PI), columns, rows),
        }
    }

    /// Number of patches the shape is split into, `u64::MAX` when it is more (the memory
    /// check then refuses it, where a sum that wrapped would let it through).
    pub fn patch_count(&self) -> u64 {
        self.local_surfaces()
            .iter()
            .map(|s| u64::from(s.columns) * u64::from(s.rows))
            .fold(0, u64::saturating_add)
    }
}

/// The two walls of a corner: `columns` across both (half on each), meeting at x = 0.
fn corner_surfaces(wall_width: f64, height: f64, columns: u32, rows: u32) -> Vec<LocalSurface> {
    let left_dir = DVec3::new(-FRAC_1_SQRT_2, 0.0, FRAC_1_SQRT_2);
    let right_dir = DVec3::new(FRAC_1_SQRT_2, 0.0, FRAC_1_SQRT_2);
    let up = DVec3::Y * height;
    let per_wall = columns / 2;
    vec![
        LocalSurface {
            face: "left",
            surface: Surface::Rectangle {
                origin: left_dir * wall_width,
                edge_u: -left_dir * wall_width,
                edge_v: up,
            },
            columns: per_wall,
            rows,
        },
        LocalSurface {
            face: "right",
            surface: Surface::Rectangle {
                origin: DVec3::ZERO,
                edge_u: right_dir * wall_width,
                edge_v: up,
            },
            columns: columns - per_wall,
            rows,
        },
    ]
}

/// The existing inner faces of the box x in [-w/2, w/2], y in [0, h], z in [-d, 0].
fn cave_surfaces(
    w: f64,
    h: f64,
    d: f64,
    faces: CaveFaces,
    patches_per_metre: f64,
) -> Vec<LocalSurface> {
    let count = |len: f64| ((len * patches_per_metre).round() as u32).max(1);
    let hw = 0.5 * w;
    let all = [
        (
            "front",
            faces.front,
            DVec3::new(-hw, 0.0, -d),
            DVec3::X * w,
            DVec3::Y * h,
        ),
        (
            "left",
            faces.left,
            DVec3::new(-hw, 0.0, 0.0),
            DVec3::NEG_Z * d,
            DVec3::Y * h,
        ),
        (
            "right",
            faces.right,
            DVec3::new(hw, 0.0, -d),
            DVec3::Z * d,
            DVec3::Y * h,
        ),
        (
            "floor",
            faces.floor,
            DVec3::new(-hw, 0.0, 0.0),
            DVec3::X * w,
            DVec3::NEG_Z * d,
        ),
        (
            "ceiling",
            faces.ceiling,
            DVec3::new(-hw, h, -d),
            DVec3::X * w,
            DVec3::Z * d,
        ),
    ];
    all.into_iter()
        .filter(|&(_, on, ..)| on)
        .map(|(face, _, origin, edge_u, edge_v)| LocalSurface {
            face,
            surface: Surface::Rectangle {
                origin,
                edge_u,
                edge_v,
            },
            columns: count(edge_u.length()),
            rows: count(edge_v.length()),
        })
        .collect()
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
