//! The scene file: what an installation is made of, as the user writes it (RON, serde).
//!
//! [`SceneFile`] mirrors the file one to one (angles in degrees, colours as `(r, g, b)`),
//! [`load`] reads and parses it with errors that name the file, line and column, and
//! [`SceneFile::build`] validates every value and turns it into the model's types (an
//! [`Installation`]), refusing bad values before any work starts.

mod build;
mod memory;
mod path;

pub use build::{Installation, LedArrayInfo};
pub use memory::memory_available;
pub use path::{FieldPath, PathError};

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The scene `cargo run` opens when given none: the paper's corner.
pub const DEFAULT_SCENE: &str = include_str!("../../scenes/corner.ron");
/// The name reported for [`DEFAULT_SCENE`].
pub const DEFAULT_SCENE_NAME: &str = "<embedded scenes/corner.ron>";

/// A whole scene file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename = "Scene")]
pub struct SceneFile {
    /// Short name for reports and window titles.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// The screens, each split into patches.
    pub screens: Vec<ScreenDef>,
    /// The projectors lighting them.
    pub projectors: Vec<ProjectorDef>,
    /// Where the audience looks from: defines how the target maps onto the patches.
    pub viewer: ViewerDef,
    /// The photochromic coating of every screen.
    pub material: MaterialDef,
    /// UV LED arrays behind the screens.
    #[serde(default)]
    pub leds: Vec<LedArrayDef>,
    /// Things in the room that block light.
    #[serde(default)]
    pub occluders: Vec<OccluderDef>,
    /// Forward-solver settings.
    #[serde(default)]
    pub solver: SolverDef,
    /// The white scale `s` (radiosity of target white); default `r_max * median G_x`.
    #[serde(default)]
    pub white_scale: Option<f64>,
    /// How a patch's light is split among the projectors that reach it.
    #[serde(default, skip_serializing_if = "BlendDef::is_feathered")]
    pub blend: BlendDef,
}

/// How a patch's light is split among the projectors that reach it: `Feathered` (edge
/// blending, the default) or `Optimal(misregistration_px: 1.0)` (the split least hurt by
/// projectors that many pixels off their calibration, rms in each direction).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum BlendDef {
    /// Feathered weights, with water filling where a projector runs out of headroom.
    #[default]
    Feathered,
    /// The split with the least expected misregistration error.
    Optimal {
        /// Projector pixels rms per direction, in (0, 100].
        #[serde(default = "default_misregistration_px")]
        misregistration_px: f64,
    },
}

impl BlendDef {
    /// Whether this is the default blend (not written to scene files).
    pub fn is_feathered(&self) -> bool {
        *self == Self::Feathered
    }
}

fn default_misregistration_px() -> f64 {
    1.0
}

/// The blend named on the command line (`--blend`), overriding the scene's.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BlendKind {
    /// Feathered weights (edge blending).
    Feathered,
    /// The split least hurt by misregistration (the scene's misregistration, or 1 pixel).
    Optimal,
}

/// A screen: shape, patch counts, pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename = "Screen")]
pub struct ScreenDef {
    /// Unique name; surfaces are called `name` or `name/face`.
    pub name: String,
    /// Geometry and patch counts.
    pub shape: ShapeDef,
    /// Position of the local origin, metres.
    #[serde(default)]
    pub position: [f64; 3],
    /// Yaw, pitch, roll in degrees (about Y, then X, then Z).
    #[serde(default)]
    pub rotation_deg: [f64; 3],
}

/// Screen shapes; sizes in metres, angles in degrees.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum ShapeDef {
    /// Two walls meeting at 90 degrees; `columns` across both walls.
    Corner {
        /// Width of each wall.
        wall_width: f64,
        /// Height.
        height: f64,
        /// Patches across both walls (even).
        columns: u32,
        /// Patches up.
        rows: u32,
    },
    /// Up to five inner faces of a box open toward the audience.
    Cave {
        /// Extent along X.
        width: f64,
        /// Extent along Y.
        height: f64,
        /// Extent along Z.
        depth: f64,
        /// Which faces exist (any of front, left, right, floor, ceiling).
        faces: Vec<CaveFace>,
        /// Patches per metre along every edge.
        patches_per_metre: f64,
    },
    /// Section of a cylinder, concave side toward the audience.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Height.
        height: f64,
        /// Opening angle, degrees.
        angle_deg: f64,
        /// Patches around.
        columns: u32,
        /// Patches up.
        rows: u32,
    },
    /// Spherical cap, concave side toward the audience (90 degrees: a hemisphere).
    Dome {
        /// Radius.
        radius: f64,
        /// Polar angle of the rim, degrees.
        cap_angle_deg: f64,
        /// Patches around the pole.
        columns: u32,
        /// Patches from pole to rim.
        rows: u32,
    },
    /// Closed sphere seen from inside (the furnace test geometry).
    Sphere {
        /// Radius.
        radius: f64,
        /// Patches around.
        columns: u32,
        /// Patches pole to pole.
        rows: u32,
    },
}

/// A face of a CAVE.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub enum CaveFace {
    Front,
    Left,
    Right,
    Floor,
    Ceiling,
}

/// A projector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename = "Projector")]
pub struct ProjectorDef {
    /// Unique name.
    pub name: String,
    /// Lens position, metres.
    pub position: [f64; 3],
    /// A point on the optical axis.
    pub look_at: [f64; 3],
    /// Roughly up in the image.
    #[serde(default = "default_up")]
    pub up: [f64; 3],
    /// Vertical field of view, degrees (or give `throw_ratio`).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        with = "plain_option"
    )]
    pub fov_y_deg: Option<f64>,
    /// Throw ratio, distance over image width, as data sheets give it (or give
    /// `fov_y_deg`).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        with = "plain_option"
    )]
    pub throw_ratio: Option<f64>,
    /// Lens shift: the image centre's offset from the optical axis in image widths (right)
    /// and heights (up); data sheets give it in percent (`[0, 0.5]`: 50 % up, the image's
    /// bottom edge on the axis).
    #[serde(default, skip_serializing_if = "is_zero_shift")]
    pub lens_shift: [f64; 2],
    /// Image size in pixels.
    pub resolution: (u32, u32),
    /// Display gamma.
    #[serde(default = "default_gamma")]
    pub gamma: f64,
    /// Fraction of full light at input 0.
    #[serde(default)]
    pub black_level: f64,
    /// Radiant intensity along the optical axis at full white, W/sr (or give `lumens`).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        with = "plain_option"
    )]
    pub power: Option<f64>,
    /// Light output at full white in ANSI lumens (or give `power`): the on-axis intensity
    /// follows from the lens and the intensity profile, in candela, and the radiosity is
    /// then in lm/m^2.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        with = "plain_option"
    )]
    pub lumens: Option<f64>,
    /// How the intensity varies over the image: `FlatField` (flux even over the image, as
    /// real projectors; the default) or `Constant` (the same in every direction, the
    /// paper's model).
    #[serde(default)]
    pub intensity: IntensityDef,
    /// Brightness at the image corners relative to the centre, in (0, 1], as data sheets
    /// give it (1: no falloff).
    #[serde(default = "default_uniformity")]
    pub uniformity: f64,
}

/// How a projector's intensity varies over its image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum IntensityDef {
    /// Flux spread evenly over the image plane (intensity grows as 1 / cos^3 off axis).
    #[default]
    FlatField,
    /// The same intensity in every direction of the frustum.
    Constant,
}

/// The viewer (audience) camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename = "Viewer")]
pub struct ViewerDef {
    /// Eye position, metres.
    pub position: [f64; 3],
    /// A point looked at.
    pub look_at: [f64; 3],
    /// Roughly up.
    #[serde(default = "default_up")]
    pub up: [f64; 3],
    /// Projection.
    pub projection: ProjectionDef,
    /// Size of the perceived image in pixels.
    pub resolution: (u32, u32),
}

/// Camera projection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum ProjectionDef {
    /// Parallel projection (the paper's protocol); `height` metres of the view plane.
    Orthographic {
        /// Height of the view, metres.
        height: f64,
    },
    /// Pinhole; vertical field of view in degrees.
    Perspective {
        /// Vertical field of view, degrees.
        fov_y_deg: f64,
    },
}

/// The photochromic material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename = "Material")]
pub struct MaterialDef {
    /// Reflectance with no UV, per channel, in (0, 1).
    pub r_max: [f64; 3],
    /// Reflectance under saturating UV, per channel, in (0, r_max).
    pub r_min: [f64; 3],
    /// Ratio `a / b` of the darkening and recovery rates per unit of UV illuminance: the
    /// illuminance `1 / sensitivity` takes the reflectance half way to `r_min`.
    pub sensitivity: f64,
    /// Time to switch fully, seconds (the paper's PhC: about 60 s).
    #[serde(default)]
    pub switching_time_s: Option<f64>,
}

/// A UV LED array behind one surface.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename = "LedArray")]
pub struct LedArrayDef {
    /// The surface it sits behind: `screen` or `screen/face` (e.g. `corner/left`).
    pub surface: String,
    /// Where the LEDs are.
    pub layout: LedLayoutDef,
    /// Distance behind the screen, metres.
    pub depth: f64,
    /// How each LED's light spreads.
    pub spread: LedSpreadDef,
    /// UV illuminance at the foot point at full drive.
    #[serde(default = "default_peak")]
    pub peak: f64,
}

/// LED placement on a surface, in metres along u (left to right) and v (up).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum LedLayoutDef {
    /// Honeycomb, centred on the surface, moved by `offset`.
    Honeycomb {
        /// Distance between neighbours, metres.
        pitch: f64,
        /// LEDs per row.
        columns: u32,
        /// Rows.
        rows: u32,
        /// Shift of the whole pattern, metres.
        #[serde(default)]
        offset: (f64, f64),
    },
    /// `count` LEDs spread evenly over the whole surface in a honeycomb (the paper's 6 x 10
    /// at 60 on its corner): the layout a count study or `place-leds` compares against.
    Even {
        /// LEDs behind the surface.
        count: u32,
    },
    /// Explicit positions in surface coordinates, metres from the lower-left corner.
    Explicit {
        /// `(s, t)` per LED.
        positions: Vec<(f64, f64)>,
    },
}

/// LED point spread.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum LedSpreadDef {
    /// Isotropic Gaussian on the surface (the paper).
    Gaussian {
        /// Standard deviation, metres.
        sigma: f64,
    },
    /// Physical point source with a `cos^exponent` angular profile.
    PointSource {
        /// Angular exponent (1 = Lambertian).
        exponent: f64,
    },
}

/// An occluder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum OccluderDef {
    /// Axis-aligned box.
    Box {
        /// Minimum corner, metres.
        min: [f64; 3],
        /// Maximum corner, metres.
        max: [f64; 3],
    },
    /// Triangle mesh.
    Mesh {
        /// Vertices, metres.
        vertices: Vec<[f64; 3]>,
        /// Three vertex indices per triangle.
        triangles: Vec<[u32; 3]>,
    },
}

/// Forward-solver settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename = "Solver")]
pub struct SolverDef {
    /// Relative residual to reach.
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
    /// Iteration limit.
    #[serde(default = "default_max_iterations")]
    pub max_iterations: usize,
    /// How the form factors are stored.
    #[serde(default)]
    pub operator: OperatorDef,
}

impl Default for SolverDef {
    fn default() -> Self {
        Self {
            tolerance: default_tolerance(),
            max_iterations: default_max_iterations(),
            operator: OperatorDef::default(),
        }
    }
}

/// How the form factors are stored: `Auto` (dense below 4,000 patches, compressed from
/// there), `Dense`, or `Compressed(tolerance: 1e-4)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum OperatorDef {
    /// By patch count.
    #[default]
    Auto,
    /// The packed dense matrix (memory grows with the square of the patch count).
    Dense,
    /// The hierarchical matrix: near field exact, far field low-rank.
    Compressed {
        /// Relative error of each far-field block, in [1e-7, 0.01] (the blocks are f32).
        #[serde(default = "default_operator_tolerance")]
        tolerance: f64,
    },
}

/// The operator named on the command line (`--operator`), overriding the scene's.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OperatorKind {
    /// The packed dense matrix.
    Dense,
    /// The hierarchical matrix (at the scene's tolerance, or the default).
    Compressed,
}

impl OperatorKind {
    /// `current` with this kind: a compressed scene keeps its tolerance.
    pub fn applied_to(self, current: OperatorDef) -> OperatorDef {
        match (self, current) {
            (Self::Dense, _) => OperatorDef::Dense,
            (Self::Compressed, OperatorDef::Compressed { tolerance }) => {
                OperatorDef::Compressed { tolerance }
            }
            (Self::Compressed, _) => OperatorDef::Compressed {
                tolerance: default_operator_tolerance(),
            },
        }
    }
}

/// What a scene's form factors depend on: two scenes with equal keys share them.
#[derive(Clone, Debug, PartialEq)]
pub struct GeometryKey {
    screens: Vec<ScreenDef>,
    occluders: Vec<OccluderDef>,
    operator: OperatorDef,
}

impl SceneFile {
    /// The key of this scene's form factors.
    pub fn geometry(&self) -> GeometryKey {
        GeometryKey {
            screens: self.screens.clone(),
            occluders: self.occluders.clone(),
            operator: self.solver.operator,
        }
    }

    /// Applies `--blend`, when given: `optimal` keeps the scene's misregistration.
    pub fn override_blend(&mut self, kind: Option<BlendKind>) {
        self.blend = match (kind, self.blend) {
            (None, current) => current,
            (Some(BlendKind::Feathered), _) => BlendDef::Feathered,
            (Some(BlendKind::Optimal), current @ BlendDef::Optimal { .. }) => current,
            (Some(BlendKind::Optimal), BlendDef::Feathered) => BlendDef::Optimal {
                misregistration_px: default_misregistration_px(),
            },
        };
    }

    /// Applies `--operator`, when given.
    pub fn override_operator(&mut self, kind: Option<OperatorKind>) {
        if let Some(kind) = kind {
            self.solver.operator = kind.applied_to(self.solver.operator);
        }
    }
}

fn default_operator_tolerance() -> f64 {
    crate::model::transport::compressed::DEFAULT_TOLERANCE
}

impl ProjectorDef {
    /// The vertical field of view in degrees, from `fov_y_deg` or `throw_ratio` (`None`
    /// when neither is a usable number).
    pub fn vertical_fov_deg(&self) -> Option<f64> {
        let aspect = f64::from(self.resolution.0) / f64::from(self.resolution.1.max(1));
        self.fov_y_deg.or_else(|| {
            self.throw_ratio
                .filter(|t| t.is_finite() && *t > 0.0)
                .map(|t| (2.0 * (0.5 / (t * aspect)).atan()).to_degrees())
        })
    }
}

/// An optional number written as a plain number (`fov_y_deg: 30.0`), absent when `None`.
mod plain_option {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(value: &Option<f64>, serializer: S) -> Result<S::Ok, S::Error> {
        match value {
            Some(v) => serializer.serialize_f64(*v),
            None => serializer.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(
        deserializer: D,
    ) -> Result<Option<f64>, D::Error> {
        f64::deserialize(deserializer).map(Some)
    }
}

fn is_zero_shift(shift: &[f64; 2]) -> bool {
    *shift == [0.0, 0.0]
}

fn default_up() -> [f64; 3] {
    [0.0, 1.0, 0.0]
}
fn default_gamma() -> f64 {
    2.2
}
fn default_uniformity() -> f64 {
    1.0
}
fn default_peak() -> f64 {
    1.0
}
fn default_tolerance() -> f64 {
    1e-6
}
fn default_max_iterations() -> usize {
    1000
}

/// Why a scene could not be used. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{path}: cannot read the scene file: {cause}")]
    Io {
        /// The file.
        path: String,
        /// The cause (shown in the message, so not also a `source`).
        cause: std::io::Error,
    },
    /// The file is not valid RON for a scene.
    #[error("{path}:{line}:{column}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What the parser says.
        message: String,
    },
    /// A value is out of range or inconsistent.
    #[error("{path}: {field}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// Path of the offending field, e.g. `screens[0].shape.wall_width`.
        field: String,
        /// What is wrong with it.
        message: String,
    },
}

/// Reads and parses a scene file.
pub fn load(path: &Path) -> Result<SceneFile, SceneError> {
    let text = crate::input::read_text(path, crate::input::MAX_SCENE_BYTES).map_err(|cause| {
        SceneError::Io {
            path: path.display().to_string(),
            cause,
        }
    })?;
    parse(&text, &path.display().to_string())
}

/// Parses scene text; `origin` names it in errors.
pub fn parse(text: &str, origin: &str) -> Result<SceneFile, SceneError> {
    // Editors on Windows may begin a UTF-8 file with a byte-order mark.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    ron::from_str(text).map_err(|e| SceneError::Parse {
        path: origin.to_string(),
        line: e.span.start.line,
        column: e.span.start.col,
        message: e.code.to_string(),
    })
}

/// The embedded default scene.
pub fn default_scene() -> SceneFile {
    parse(DEFAULT_SCENE, DEFAULT_SCENE_NAME).expect("the embedded scene parses")
}

/// Loads `path`, or the embedded default scene when `None`; returns the scene and the name
/// to report it by.
pub fn load_or_default(path: Option<&Path>) -> Result<(SceneFile, String), SceneError> {
    match path {
        Some(p) => Ok((load(p)?, p.display().to_string())),
        None => Ok((default_scene(), DEFAULT_SCENE_NAME.to_string())),
    }
}

/// Writes a scene back as pretty RON (the UI's save).
pub fn save(scene: &SceneFile, path: &Path) -> Result<(), SceneError> {
    let text =
        ron::ser::to_string_pretty(scene, ron::ser::PrettyConfig::default()).map_err(|e| {
            SceneError::Invalid {
                path: path.display().to_string(),
                field: "<scene>".into(),
                message: e.to_string(),
            }
        })?;
    // Write beside the target and rename, so a failed save never destroys the old file.
    let temporary: PathBuf = path.with_extension("ron.saving");
    std::fs::write(&temporary, text)
        .and_then(|()| std::fs::rename(&temporary, path))
        .map_err(|cause| SceneError::Io {
            path: path.display().to_string(),
            cause,
        })
}
