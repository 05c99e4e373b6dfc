//! Validation of a parsed scene and its conversion into the model's types.
//!
//! Every value is checked before any heavy work starts, in file order, and the first
//! problem is reported with the file and the field path (`screens[0].shape.wall_width`).
//! The cheap checks come first; the memory the scene will need is estimated from the
//! declared counts before any patch or LED is generated, so an absurd scene is refused
//! without allocating it.

use glam::DVec3;
use std::collections::HashSet;

use super::memory::{DeclaredLeds, MemoryEstimate};
use super::{
    BlendDef, CaveFace, IntensityDef, LedArrayDef, LedLayoutDef, LedSpreadDef, MaterialDef,
    OccluderDef, OperatorDef, ProjectionDef, ProjectorDef, SceneError, SceneFile, ShapeDef,
    ViewerDef,
};
use crate::model::devices::led::{self, Led, LedArray, LedSpread, LedWeights};
use crate::model::devices::{BlendMode, Intensity, PhcMaterial, ProjectorModel};
use crate::model::geometry::{CaveFaces, PatchTable, PlacedScreen, Pose, ScreenShape};
use crate::model::imaging::{Camera, Projection};
use crate::model::progress::{Cancelled, Progress};
use crate::model::transport::radiosity::SolverOptions;
use crate::model::transport::visibility::{Occluder, OcclusionScene};
use crate::model::transport::{Operator, OperatorChoice};

/// A validated scene in the model's terms: everything the pipeline needs, patches built.
#[derive(Debug)]
pub struct Installation {
    /// The scene's name.
    pub name: String,
    /// Where it came from (file path or the embedded default).
    pub origin: String,
    /// Screens in world coordinates.
    pub screens: Vec<PlacedScreen>,
    /// All patches.
    pub patches: PatchTable,
    /// Projectors.
    pub projectors: Vec<ProjectorModel>,
    /// The viewer camera the target is defined for.
    pub viewer: Camera,
    /// The photochromic coating.
    pub material: PhcMaterial,
    /// LED arrays, one per scene entry.
    pub led_arrays: Vec<LedArray>,
    /// Which scene entry and surface each array belongs to.
    pub led_info: Vec<LedArrayInfo>,
    /// Occluders.
    pub occluders: Vec<Occluder>,
    /// BVH of the occluders (`None` without occluders).
    pub occlusion: Option<OcclusionScene>,
    /// Forward-solver settings.
    pub solver: SolverOptions,
    /// How the form factors are stored (the scene's choice, or the default for its size).
    pub operator: OperatorChoice,
    /// The scene's white scale `s`, when it sets one.
    pub white_scale: Option<f64>,
    /// How a patch's light is split among the projectors.
    pub blend: BlendMode,
}

/// Where an LED array sits.
#[derive(Clone, Debug, PartialEq)]
pub struct LedArrayInfo {
    /// Surface name.
    pub surface: String,
    /// Surface index in the patch table.
    pub surface_index: usize,
}

impl Installation {
    /// Form factors of all patches, with occluders, stored as the scene chooses.
    pub fn form_factors(&self, progress: &Progress) -> Result<Operator, Cancelled> {
        Operator::build(
            &self.patches,
            self.occlusion.as_ref(),
            self.operator,
            progress,
        )
    }

    /// `G_x` of every patch for each projector.
    pub fn gains(&self) -> Vec<Vec<f64>> {
        self.projectors
            .iter()
            .map(|p| p.gains(&self.patches, self.occlusion.as_ref()))
            .collect()
    }

    /// Total number of LEDs.
    pub fn led_count(&self) -> usize {
        self.led_arrays.iter().map(|a| a.leds.len()).sum()
    }

    /// The influence `w_kx` of all LEDs, arrays in scene order.
    pub fn led_influence(&self) -> LedWeights {
        LedWeights::stacked(
            self.patches.len(),
            self.led_arrays
                .iter()
                .map(|array| led::influence(&self.patches, array)),
        )
    }

    /// Every LED with the surface name of its array, in index order.
    pub fn leds(&self) -> impl Iterator<Item = (&Led, &str)> {
        self.led_arrays
            .iter()
            .zip(&self.led_info)
            .flat_map(|(array, info)| array.leds.iter().map(|led| (led, info.surface.as_str())))
    }
}

/// Bytes of memory this machine can still hand out (`MemAvailable`), where known.
pub fn memory_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Budget used when the available memory cannot be read.
const FALLBACK_MEMORY: u64 = 8 << 30;

/// The longest name a screen or projector may have (names become file names).
const MAX_NAME: usize = 64;

pub(super) struct Checker<'a> {
    pub path: &'a str,
}

impl Checker<'_> {
    pub fn fail(&self, field: impl Into<String>, message: impl Into<String>) -> SceneError {
        SceneError::Invalid {
            path: self.path.to_string(),
            field: field.into(),
            message: message.into(),
        }
    }

    fn positive(&self, field: String, value: f64) -> Result<(), SceneError> {
        if value.is_finite() && value > MAX_METRES {
            Err(self.fail(
                field,
                format!(
                    "must be at most {MAX_METRES:e} metres, got {}",
                    crate::input::shown(value)
                ),
            ))
        } else if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(self.fail(
                field,
                format!(
                    "must be a positive number of metres, got {}",
                    crate::input::shown(value)
                ),
            ))
        }
    }

    fn within(
        &self,
        field: String,
        value: f64,
        lo: f64,
        hi: f64,
        what: &str,
    ) -> Result<(), SceneError> {
        if value.is_finite() && value > lo && value <= hi {
            Ok(())
        } else {
            Err(self.fail(
                field,
                format!("must be {what}, got {}", crate::input::shown(value)),
            ))
        }
    }

    fn count(&self, field: String, value: u32) -> Result<(), SceneError> {
        if value == 0 {
            Err(self.fail(field, "must be at least 1 patch"))
        } else {
            Ok(())
        }
    }

    fn finite(&self, field: String, values: &[f64]) -> Result<(), SceneError> {
        if values.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(self.fail(field, format!("must be finite, got {values:?}")))
        }
    }

    /// An image size: at least 1 x 1, at most [`MAX_PIXELS_ACROSS`] on a side.
    fn resolution(&self, field: String, (width, height): (u32, u32)) -> Result<(), SceneError> {
        if width == 0 || height == 0 {
            return Err(self.fail(field, "must be at least 1 x 1 pixels"));
        }
        if width.max(height) > MAX_PIXELS_ACROSS {
            return Err(self.fail(
                field,
                format!(
                    "must be at most {MAX_PIXELS_ACROSS} pixels on a side, got {width} x {height}"
                ),
            ));
        }
        Ok(())
    }

    /// Yaw, pitch and roll in degrees: finite, and within a million degrees.
    fn angles(&self, field: String, angles: [f64; 3]) -> Result<DVec3, SceneError> {
        self.bounded(field, angles, 1e6, "degrees either way")
    }

    fn point(&self, field: String, p: [f64; 3]) -> Result<DVec3, SceneError> {
        self.bounded(field, p, MAX_METRES, "m of the origin on each axis")
    }

    /// Three finite numbers of magnitude at most `bound` (`unit` says of what).
    fn bounded(
        &self,
        field: String,
        values: [f64; 3],
        bound: f64,
        unit: &str,
    ) -> Result<DVec3, SceneError> {
        self.finite(field.clone(), &values)?;
        if values.iter().any(|v| v.abs() > bound) {
            return Err(self.fail(
                field,
                format!(
                    "must lie within {bound:e} {unit}, got [{}]",
                    values.map(crate::input::shown).join(", ")
                ),
            ));
        }
        Ok(DVec3::from_array(values))
    }

    fn orientation(
        &self,
        field: &str,
        position: [f64; 3],
        look_at: [f64; 3],
        up: [f64; 3],
    ) -> Result<(DVec3, DVec3, DVec3), SceneError> {
        let p = self.point(format!("{field}.position"), position)?;
        let t = self.point(format!("{field}.look_at"), look_at)?;
        let u = self.point(format!("{field}.up"), up)?;
        let forward = t - p;
        if forward.length() < 1e-9 {
            return Err(self.fail(format!("{field}.look_at"), "must differ from position"));
        }
        if forward.normalize().cross(u).length() < 1e-6 {
            return Err(self.fail(
                format!("{field}.up"),
                "must not be parallel to the viewing direction",
            ));
        }
        Ok((p, t, u))
    }

    /// A name that becomes part of file names and CSV fields: short, of letters, digits,
    /// spaces, `-`, `_` and `.`, not starting with a dot, and unique among its kind.
    fn name(
        &self,
        field: String,
        name: &str,
        taken: &mut HashSet<String>,
    ) -> Result<(), SceneError> {
        let allowed = |c: char| c.is_ascii_alphanumeric() || matches!(c, ' ' | '-' | '_' | '.');
        let problem = if name.trim().is_empty() {
            Some("must not be empty".to_string())
        } else if name.chars().count() > MAX_NAME {
            Some(format!("must be at most {MAX_NAME} characters long"))
        } else if name.starts_with('.') {
            Some("must not start with '.'".to_string())
        } else if let Some(c) = name.chars().find(|&c| !allowed(c)) {
            Some(format!(
                "may hold only letters, digits, spaces, '-', '_' and '.', not {c:?} (names become file names)"
            ))
        } else if !taken.insert(name.to_string()) {
            Some("is used twice (names become file names and must be unique)".to_string())
        } else {
            None
        };
        match problem {
            Some(problem) => Err(self.fail(
                field,
                format!("`{}` {problem}", crate::input::excerpt(name)),
            )),
            None => Ok(()),
        }
    }
}

fn shape(check: &Checker, field: &str, def: &ShapeDef) -> Result<ScreenShape, SceneError> {
    let f = |name: &str| format!("{field}.{name}");
    let grid = |columns, rows| {
        check.count(f("columns"), columns)?;
        check.count(f("rows"), rows)
    };
    Ok(match *def {
        ShapeDef::Corner {
            wall_width,
            height,
            columns,
            rows,
        } => {
            check.positive(f("wall_width"), wall_width)?;
            check.positive(f("height"), height)?;
            grid(columns, rows)?;
            if columns % 2 != 0 {
                return Err(check.fail(
                    f("columns"),
                    format!("counts patches across both walls and must be even, got {columns}"),
                ));
            }
            ScreenShape::Corner {
                wall_width,
                height,
                columns,
                rows,
            }
        }
        ShapeDef::Cave {
            width,
            height,
            depth,
            ref faces,
            patches_per_metre,
        } => {
            check.positive(f("width"), width)?;
            check.positive(f("height"), height)?;
            check.positive(f("depth"), depth)?;
            if !(patches_per_metre.is_finite() && patches_per_metre > 0.0) {
                return Err(check.fail(
                    f("patches_per_metre"),
                    format!(
                        "must be positive, got {}",
                        crate::input::shown(patches_per_metre)
                    ),
                ));
            }
            ScreenShape::Cave {
                width,
                height,
                depth,
                faces: cave_faces(check, field, faces)?,
                patches_per_metre,
            }
        }
        ShapeDef::Cylinder {
            radius,
            height,
            angle_deg,
            columns,
            rows,
        } => {
            check.positive(f("radius"), radius)?;
            check.positive(f("height"), height)?;
            check.within(
                f("angle_deg"),
                angle_deg,
                0.0,
                360.0,
                "an angle in (0, 360] degrees",
            )?;
            grid(columns, rows)?;
            ScreenShape::Cylinder {
                radius,
                height,
                angle: angle_deg.to_radians(),
                columns,
                rows,
            }
        }
        ShapeDef::Dome {
            radius,
            cap_angle_deg,
            columns,
            rows,
        } => {
            check.positive(f("radius"), radius)?;
            check.within(
                f("cap_angle_deg"),
                cap_angle_deg,
                0.0,
                180.0,
                "an angle in (0, 180] degrees",
            )?;
            grid(columns, rows)?;
            ScreenShape::Dome {
                radius,
                cap_angle: cap_angle_deg.to_radians(),
                columns,
                rows,
            }
        }
        ShapeDef::Sphere {
            radius,
            columns,
            rows,
        } => {
            check.positive(f("radius"), radius)?;
            grid(columns, rows)?;
            ScreenShape::Sphere {
                radius,
                columns,
                rows,
            }
        }
    })
}

fn cave_faces(check: &Checker, field: &str, faces: &[CaveFace]) -> Result<CaveFaces, SceneError> {
    if faces.is_empty() {
        return Err(check.fail(format!("{field}.faces"), "a CAVE needs at least one face"));
    }
    let mut set = CaveFaces {
        front: false,
        left: false,
        right: false,
        floor: false,
        ceiling: false,
    };
    for (i, face) in faces.iter().enumerate() {
        let slot = match face {
            CaveFace::Front => &mut set.front,
            CaveFace::Left => &mut set.left,
            CaveFace::Right => &mut set.right,
            CaveFace::Floor => &mut set.floor,
            CaveFace::Ceiling => &mut set.ceiling,
        };
        if *slot {
            return Err(check.fail(
                format!("{field}.faces[{i}]"),
                format!("{face:?} is listed twice"),
            ));
        }
        *slot = true;
    }
    Ok(set)
}

/// The model's photochromic material from the scene's.
fn material(check: &Checker, m: &MaterialDef) -> Result<PhcMaterial, SceneError> {
    for c in 0..3 {
        let (hi, lo) = (m.r_max[c], m.r_min[c]);
        if !(hi > 0.0 && hi < 1.0) {
            return Err(check.fail(
                format!("material.r_max[{c}]"),
                format!(
                    "reflectance must lie in (0, 1), got {}",
                    crate::input::shown(hi)
                ),
            ));
        }
        if !(lo > 0.0 && lo <= hi) {
            return Err(check.fail(
                format!("material.r_min[{c}]"),
                format!(
                    "reflectance must lie in (0, r_max = {}], got {}",
                    crate::input::shown(hi),
                    crate::input::shown(lo)
                ),
            ));
        }
    }
    if !(m.sensitivity.is_finite() && (0.0..=MAX_SENSITIVITY).contains(&m.sensitivity)) {
        return Err(check.fail(
            "material.sensitivity",
            format!(
                "must be a number in [0, {MAX_SENSITIVITY:e}], got {}",
                crate::input::shown(m.sensitivity)
            ),
        ));
    }
    if let Some(t) = m.switching_time_s
        && !(t.is_finite() && t > 0.0)
    {
        return Err(check.fail(
            "material.switching_time_s",
            format!("must be positive, got {}", crate::input::shown(t)),
        ));
    }
    Ok(PhcMaterial {
        r_max: m.r_max,
        r_min: m.r_min,
        sensitivity: m.sensitivity,
        // Switching fully takes about three time constants.
        recovery_rate: m.switching_time_s.map_or(1.0 / 20.0, |t| 3.0 / t),
    })
}

fn viewer(check: &Checker, v: &ViewerDef) -> Result<Camera, SceneError> {
    let (position, target, up) = check.orientation("viewer", v.position, v.look_at, v.up)?;
    check.resolution("viewer.resolution".into(), v.resolution)?;
    let projection = match v.projection {
        ProjectionDef::Orthographic { height } => {
            check.positive("viewer.projection.height".into(), height)?;
            Projection::Orthographic { height }
        }
        ProjectionDef::Perspective { fov_y_deg } => {
            check.within(
                "viewer.projection.fov_y_deg".into(),
                fov_y_deg,
                0.0,
                179.0,
                "an angle in (0, 179] degrees",
            )?;
            Projection::Perspective {
                fov_y: fov_y_deg.to_radians(),
                shift: (0.0, 0.0),
            }
        }
    };
    Ok(Camera::looking_at(
        position,
        target,
        up,
        projection,
        v.resolution,
    ))
}

fn projector(check: &Checker, i: usize, def: &ProjectorDef) -> Result<ProjectorModel, SceneError> {
    let field = format!("projectors[{i}]");
    let (position, target, up) = check.orientation(&field, def.position, def.look_at, def.up)?;
    check.resolution(format!("{field}.resolution"), def.resolution)?;
    let fov_y = lens(check, &field, def)?;
    check.within(format!("{field}.gamma"), def.gamma, 0.0, 10.0, "in (0, 10]")?;
    if !(def.black_level >= 0.0 && def.black_level < 1.0) {
        return Err(check.fail(
            format!("{field}.black_level"),
            format!(
                "must lie in [0, 1), got {}",
                crate::input::shown(def.black_level)
            ),
        ));
    }
    check.within(
        format!("{field}.uniformity"),
        def.uniformity,
        0.0,
        1.0,
        "a corner-to-centre brightness ratio in (0, 1]",
    )?;
    let mut model = ProjectorModel {
        name: def.name.clone(),
        position,
        rotation: Pose::looking_at(position, target, up),
        fov_y,
        resolution: def.resolution,
        gamma: def.gamma,
        black_level: def.black_level,
        power: 1.0,
        intensity: match def.intensity {
            IntensityDef::FlatField => Intensity::FlatField,
            IntensityDef::Constant => Intensity::Constant,
        },
        uniformity: def.uniformity,
        lens_shift: (def.lens_shift[0], def.lens_shift[1]),
    };
    model.power = power(check, &field, def, &model)?;
    Ok(model)
}

/// The vertical field of view (radians) of projector `field`'s lens, given as `fov_y_deg`
/// or `throw_ratio`, after checking that its shifted image stays in front of the lens.
fn lens(check: &Checker, field: &str, def: &ProjectorDef) -> Result<f64, SceneError> {
    let aspect = f64::from(def.resolution.0) / f64::from(def.resolution.1);
    let fov_y = match (def.fov_y_deg, def.throw_ratio) {
        (Some(fov_y_deg), None) => {
            check.within(
                format!("{field}.fov_y_deg"),
                fov_y_deg,
                0.0,
                179.0,
                "an angle in (0, 179] degrees",
            )?;
            fov_y_deg.to_radians()
        }
        (None, Some(throw_ratio)) => {
            check.within(
                format!("{field}.throw_ratio"),
                throw_ratio,
                0.01,
                100.0,
                "a distance-to-width ratio in (0.01, 100]",
            )?;
            ProjectorModel::fov_y_for_throw_ratio(throw_ratio, aspect)
        }
        (Some(_), Some(_)) => {
            return Err(check.fail(
                format!("{field}.throw_ratio"),
                "give either fov_y_deg or throw_ratio, not both",
            ));
        }
        (None, None) => {
            return Err(check.fail(
                format!("{field}.fov_y_deg"),
                "is missing: give the lens as fov_y_deg (degrees) or throw_ratio (distance over image width)",
            ));
        }
    };
    for (axis, shift) in ["right", "up"].iter().zip(def.lens_shift) {
        if !(shift.is_finite() && shift.abs() <= 2.0) {
            return Err(check.fail(
                format!("{field}.lens_shift"),
                format!(
                    "the {axis} shift must be in [-2, 2] image sizes, got {}",
                    crate::input::shown(shift)
                ),
            ));
        }
    }
    // The shifted image must stay in front of the lens.
    let half_tan = (0.5 * fov_y).tan();
    let widest = (def.lens_shift[0].abs() * 2.0 + 1.0) * half_tan * aspect;
    let tallest = (def.lens_shift[1].abs() * 2.0 + 1.0) * half_tan;
    if widest.atan().to_degrees() >= 89.5 || tallest.atan().to_degrees() >= 89.5 {
        return Err(check.fail(
            format!("{field}.lens_shift"),
            "moves the image's edge to 90 degrees off the axis or beyond: reduce the shift or the field of view",
        ));
    }
    Ok(fov_y)
}

/// The power (W/sr on the axis) of projector `field`, given as `power` or as `lumens`
/// (converted through `model`'s light distribution).
fn power(
    check: &Checker,
    field: &str,
    def: &ProjectorDef,
    model: &ProjectorModel,
) -> Result<f64, SceneError> {
    Ok(match (def.power, def.lumens) {
        (Some(power), None) => {
            brightness(check, format!("{field}.power"), power)?;
            power
        }
        (None, Some(lumens)) => {
            brightness(check, format!("{field}.lumens"), lumens)?;
            lumens / model.flux_per_unit_power()
        }
        (Some(_), Some(_)) => {
            return Err(check.fail(
                format!("{field}.lumens"),
                "give either power (W/sr on the axis) or lumens, not both",
            ));
        }
        (None, None) => {
            return Err(check.fail(
                format!("{field}.power"),
                "is missing: give the brightness as power (W/sr on the axis) or lumens",
            ));
        }
    })
}

/// The range of the brightness and light scales a scene may give (a projector's power or
/// lumens, the white scale, an LED's peak): far wider than any installation needs, and
/// narrow enough that their squares and products, which the optimisation forms, stay
/// finite and normal in double precision.
const SCALE_RANGE: std::ops::RangeInclusive<f64> = 1e-9..=1e12;

/// The widest image a projector or the viewer may have, in pixels on a side: four times
/// a 16K image (larger ones run out of memory anyway, which the estimate then says).
const MAX_PIXELS_ACROSS: u32 = 65536;

/// The largest coordinate or length in a scene, in metres: a thousand kilometres, far
/// beyond any installation and well inside the range of the single-precision rays that
/// test the occluders (a mesh vertex at 1e39 m overflowed them).
const MAX_METRES: f64 = 1e6;

/// The largest coating sensitivity: a quarter of a million times the paper's coating (4).
/// Far beyond it the reflectance's derivative in the drive underflows, and the LEDs would
/// stay off without a word.
const MAX_SENSITIVITY: f64 = 1e6;

/// A projector's brightness (or another light scale) must lie in [`SCALE_RANGE`].
fn brightness(check: &Checker, field: String, value: f64) -> Result<(), SceneError> {
    if SCALE_RANGE.contains(&value) {
        Ok(())
    } else if value.is_finite() && value > 0.0 {
        Err(check.fail(
            field,
            format!(
                "must lie between {:e} and {:e}, got {}",
                SCALE_RANGE.start(),
                SCALE_RANGE.end(),
                crate::input::shown(value)
            ),
        ))
    } else {
        Err(check.fail(
            field,
            format!("must be positive, got {}", crate::input::shown(value)),
        ))
    }
}

/// The spread of an LED array.
fn led_spread(check: &Checker, field: &str, def: &LedArrayDef) -> Result<LedSpread, SceneError> {
    check.positive(format!("{field}.depth"), def.depth)?;
    brightness(check, format!("{field}.peak"), def.peak)?;
    match def.spread {
        LedSpreadDef::Gaussian { sigma } => {
            check.positive(format!("{field}.spread.sigma"), sigma)?;
            Ok(LedSpread::Gaussian { sigma })
        }
        LedSpreadDef::PointSource { exponent } => {
            if !(exponent.is_finite() && exponent >= 0.0) {
                return Err(check.fail(
                    format!("{field}.spread.exponent"),
                    format!(
                        "must be non-negative, got {}",
                        crate::input::shown(exponent)
                    ),
                ));
            }
            Ok(LedSpread::PointSource { exponent })
        }
    }
}

/// The smallest a patch may be across, as a fraction of its distance from the origin.
/// Below it the differences of nearby points' coordinates, which the form factors between
/// neighbouring patches are computed from, have lost most of their digits.
const MIN_RELATIVE_PATCH_SIZE: f64 = 1e-6;

/// Refuses a screen whose smallest patch is below [`MIN_RELATIVE_PATCH_SIZE`].
fn check_patch_sizes(check: &Checker, patches: &PatchTable) -> Result<(), SceneError> {
    for surface in &patches.surfaces {
        let first = surface.first_patch;
        let count = surface.columns as usize * surface.rows as usize;
        let Some((x, size)) = (first..first + count)
            .map(|x| (x, patches.areas[x].sqrt()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
        else {
            continue;
        };
        let distance = patches.centres[x].length();
        let large_enough = size > 0.0 && size >= MIN_RELATIVE_PATCH_SIZE * distance.max(size);
        if !large_enough {
            return Err(check.fail(
                format!("screens[{}].shape", surface.screen),
                format!(
                    "`{}` has patches {}, {distance:.3} m from the origin: too small for the form factors between them to be computed (at least {MIN_RELATIVE_PATCH_SIZE:e} of that distance across); make the screen larger or its patches fewer",
                    surface.name,
                    if size > 0.0 {
                        format!("{size:.3e} m across")
                    } else {
                        "of no area".into()
                    }
                ),
            ));
        }
    }
    Ok(())
}

/// The number of LEDs a layout declares, checked for sense but not yet placed.
fn declared_leds(check: &Checker, field: &str, layout: &LedLayoutDef) -> Result<u64, SceneError> {
    match layout {
        LedLayoutDef::Honeycomb {
            pitch,
            columns,
            rows,
            offset,
        } => {
            check.positive(format!("{field}.layout.pitch"), *pitch)?;
            check.finite(format!("{field}.layout.offset"), &[offset.0, offset.1])?;
            if *columns == 0 || *rows == 0 {
                return Err(check.fail(
                    format!("{field}.layout"),
                    "needs at least one column and one row",
                ));
            }
            Ok(u64::from(*columns) * u64::from(*rows))
        }
        LedLayoutDef::Even { count } => {
            if *count == 0 {
                return Err(check.fail(format!("{field}.layout.count"), "must be at least 1 LED"));
            }
            Ok(u64::from(*count))
        }
        LedLayoutDef::Explicit { positions } => {
            if positions.is_empty() {
                return Err(check.fail(format!("{field}.layout.positions"), "lists no LED"));
            }
            for (k, &(s, t)) in positions.iter().enumerate() {
                check.finite(format!("{field}.layout.positions[{k}]"), &[s, t])?;
            }
            Ok(positions.len() as u64)
        }
    }
}

/// Places the LEDs of one array behind surface `surface_index`.
fn place_leds(
    check: &Checker,
    field: &str,
    def: &LedArrayDef,
    patches: &PatchTable,
    surface_index: usize,
) -> Result<Vec<Led>, SceneError> {
    let (length_u, length_v) = patches.surfaces[surface_index].surface.extent();
    match &def.layout {
        LedLayoutDef::Honeycomb {
            pitch,
            columns,
            rows,
            offset,
        } => {
            let leds = led::honeycomb(
                patches,
                surface_index,
                *pitch,
                *columns,
                *rows,
                *offset,
                def.depth,
            );
            let wanted = u64::from(*columns) * u64::from(*rows);
            let outside = wanted - leds.len() as u64;
            if outside > 0 {
                return Err(check.fail(
                    format!("{field}.layout"),
                    format!(
                        "{outside} of the {wanted} LEDs fall outside `{}` ({length_u:.4} x {length_v:.4} m): LEDs must be behind the screen; reduce pitch, columns or rows",
                        def.surface
                    ),
                ));
            }
            Ok(leds)
        }
        LedLayoutDef::Even { count } => Ok(led::even_positions(length_u, length_v, *count)
            .into_iter()
            .filter_map(|(s, t)| led::led_at(patches, surface_index, s, t, def.depth))
            .collect()),
        LedLayoutDef::Explicit { positions } => positions
            .iter()
            .enumerate()
            .map(|(k, &(s, t))| {
                led::led_at(patches, surface_index, s, t, def.depth).ok_or_else(|| {
                    check.fail(
                        format!("{field}.layout.positions[{k}]"),
                        format!(
                            "({s}, {t}) is not behind `{}`, whose surface spans (0..{length_u:.4}, 0..{length_v:.4}) m",
                            def.surface
                        ),
                    )
                })
            })
            .collect(),
    }
}

/// The index of the surface called `name`, or an error listing the surfaces there are.
fn surface_named(
    check: &Checker,
    field: &str,
    patches: &PatchTable,
    name: &str,
) -> Result<usize, SceneError> {
    patches
        .surfaces
        .iter()
        .position(|s| s.name == name)
        .ok_or_else(|| {
            let known: Vec<&str> = patches.surfaces.iter().map(|s| s.name.as_str()).collect();
            check.fail(
                format!("{field}.surface"),
                format!(
                    "no surface called `{name}`; the scene has: {}",
                    known.join(", ")
                ),
            )
        })
}

fn occluder(check: &Checker, i: usize, def: &OccluderDef) -> Result<Occluder, SceneError> {
    let field = format!("occluders[{i}]");
    match def {
        OccluderDef::Box { min, max } => {
            let lo = check.point(format!("{field}.min"), *min)?;
            let hi = check.point(format!("{field}.max"), *max)?;
            if !(lo.cmplt(hi).all()) {
                return Err(check.fail(
                    format!("{field}.max"),
                    format!("must exceed min on every axis: min {min:?}, max {max:?}"),
                ));
            }
            Ok(Occluder::Box { min: lo, max: hi })
        }
        OccluderDef::Mesh {
            vertices,
            triangles,
        } => {
            let vertices = vertices
                .iter()
                .enumerate()
                .map(|(k, v)| check.point(format!("{field}.vertices[{k}]"), *v))
                .collect::<Result<Vec<_>, _>>()?;
            if let Some((k, t)) = triangles
                .iter()
                .enumerate()
                .find(|(_, t)| t.iter().any(|&v| v as usize >= vertices.len()))
            {
                return Err(check.fail(
                    format!("{field}.triangles[{k}]"),
                    format!(
                        "{t:?} refers to a vertex beyond the {} given",
                        vertices.len()
                    ),
                ));
            }
            Ok(Occluder::Mesh {
                vertices,
                triangles: triangles.clone(),
            })
        }
    }
}

/// What validation produced before the patches exist.
struct Validated {
    screens: Vec<PlacedScreen>,
    projectors: Vec<ProjectorModel>,
    viewer: Camera,
    material: PhcMaterial,
    occluders: Vec<Occluder>,
    spreads: Vec<LedSpread>,
    led_counts: Vec<u64>,
    operator: OperatorChoice,
    blend: BlendMode,
}

impl SceneFile {
    /// Validates the scene and builds its patches, projectors, LEDs and occluders. `origin`
    /// names the file in errors.
    pub fn build(&self, origin: &str) -> Result<Installation, SceneError> {
        self.build_with_memory(origin, memory_available().unwrap_or(FALLBACK_MEMORY))
    }

    /// [`build`](Self::build) against a given memory budget in bytes.
    pub fn build_with_memory(&self, origin: &str, memory: u64) -> Result<Installation, SceneError> {
        let check = Checker { path: origin };
        let valid = self.validate(&check, memory)?;
        self.memory_estimate(&valid).check(&check, memory)?;

        let patches = PatchTable::build(&valid.screens);
        check_patch_sizes(&check, &patches)?;
        let occlusion = OcclusionScene::build(&valid.occluders);
        for (i, projector) in valid.projectors.iter().enumerate() {
            if projector
                .gains(&patches, occlusion.as_ref())
                .iter()
                .all(|&g| g == 0.0)
            {
                return Err(check.fail(
                    format!("projectors[{i}]"),
                    format!(
                        "projector `{}` sees no patch: check its position, look_at and fov_y_deg (patches must be inside its frustum, facing it and unoccluded)",
                        projector.name
                    ),
                ));
            }
        }
        // Seen: in the image, facing the viewer, and not behind an occluder (a viewer
        // walled in by a mesh would otherwise report a perfect image of no pixels).
        let viewer = &valid.viewer;
        if !(0..patches.len()).any(|x| {
            let centre = patches.centres[x];
            viewer.sees_front(centre, patches.normals[x])
                && viewer.project(centre).is_some_and(|(px, py)| {
                    occlusion
                        .as_ref()
                        .is_none_or(|o| !o.blocked(viewer.ray(px, py).0, centre))
                })
        }) {
            return Err(check.fail(
                "viewer",
                "the viewer sees no patch: check its position, look_at, projection and the occluders (patches must be in its image, face it and not be hidden)",
            ));
        }
        let mut led_arrays = Vec::new();
        let mut led_info = Vec::new();
        for (i, (def, spread)) in self.leds.iter().zip(valid.spreads).enumerate() {
            let field = format!("leds[{i}]");
            let surface_index = surface_named(&check, &field, &patches, &def.surface)?;
            led_arrays.push(LedArray {
                leds: place_leds(&check, &field, def, &patches, surface_index)?,
                spread,
                peak: def.peak,
            });
            led_info.push(LedArrayInfo {
                surface: def.surface.clone(),
                surface_index,
            });
        }
        Ok(Installation {
            name: self.name.clone(),
            origin: origin.to_string(),
            screens: valid.screens,
            patches,
            projectors: valid.projectors,
            viewer: valid.viewer,
            material: valid.material,
            led_arrays,
            led_info,
            occluders: valid.occluders,
            occlusion,
            solver: SolverOptions {
                tolerance: self.solver.tolerance,
                max_iterations: self.solver.max_iterations,
            },
            operator: valid.operator,
            white_scale: self.white_scale,
            blend: valid.blend,
        })
    }

    /// Every check that needs no patches, in file order.
    fn validate(&self, check: &Checker, memory: u64) -> Result<Validated, SceneError> {
        // Shown on terminals and in reports: an escape sequence would act there.
        if let Some(c) = self.name.chars().find(|c| c.is_control()) {
            return Err(check.fail(
                "name",
                format!(
                    "`{}` holds the control character {c:?}; the scene's name is shown in terminals and reports",
                    crate::input::excerpt(&self.name.escape_debug().to_string())
                ),
            ));
        }
        if self.screens.is_empty() {
            return Err(check.fail("screens", "a scene needs at least one screen"));
        }
        let mut names = HashSet::new();
        let mut screens = Vec::new();
        for (i, def) in self.screens.iter().enumerate() {
            let field = format!("screens[{i}]");
            check.name(format!("{field}.name"), &def.name, &mut names)?;
            let position = check.point(format!("{field}.position"), def.position)?;
            let rotation = check.angles(format!("{field}.rotation_deg"), def.rotation_deg)?;
            screens.push(PlacedScreen {
                name: def.name.clone(),
                shape: shape(check, &format!("{field}.shape"), &def.shape)?,
                pose: Pose::from_position_ypr_deg(position, rotation),
            });
        }
        let patch_count = screens
            .iter()
            .map(|s| s.shape.patch_count())
            .fold(0, u64::saturating_add);
        let operator = self.operator_choice(check, patch_count)?;
        let occluded = !self.occluders.is_empty();
        MemoryEstimate::check_form_factors(check, operator, (patch_count, occluded), memory)?;
        let material = material(check, &self.material)?;
        let viewer = viewer(check, &self.viewer)?;
        self.check_solver(check)?;
        let occluders = self
            .occluders
            .iter()
            .enumerate()
            .map(|(i, def)| occluder(check, i, def))
            .collect::<Result<Vec<_>, _>>()?;
        // The perceived image is of the screens alone: an eye inside a box would see none.
        if let Some(i) = occluders.iter().position(|o| match o {
            Occluder::Box { min, max } => {
                viewer.position.cmpgt(*min).all() && viewer.position.cmplt(*max).all()
            }
            Occluder::Mesh { .. } => false,
        }) {
            return Err(check.fail(
                "viewer.position",
                format!("lies inside occluders[{i}], a box, which would hide every screen from it"),
            ));
        }
        if self.projectors.is_empty() {
            return Err(check.fail("projectors", "a scene needs at least one projector"));
        }
        let mut names = HashSet::new();
        let mut projectors = Vec::new();
        for (i, def) in self.projectors.iter().enumerate() {
            check.name(format!("projectors[{i}].name"), &def.name, &mut names)?;
            projectors.push(projector(check, i, def)?);
        }
        let mut spreads = Vec::new();
        let mut led_counts = Vec::new();
        for (i, def) in self.leds.iter().enumerate() {
            let field = format!("leds[{i}]");
            spreads.push(led_spread(check, &field, def)?);
            led_counts.push(declared_leds(check, &field, &def.layout)?);
        }
        let blend = self.blend_mode(check)?;
        Ok(Validated {
            blend,
            operator,
            screens,
            projectors,
            viewer,
            material,
            occluders,
            spreads,
            led_counts,
        })
    }

    /// What the scene is estimated to need in memory, built and run: about how much, and
    /// what needs it (the parts over a hundredth of the total, largest first). Checked by
    /// [`build`](Self::build), which refuses a scene that needs more than the machine has.
    pub fn estimated_memory(&self, origin: &str) -> Result<String, SceneError> {
        let valid = self.validate(&Checker { path: origin }, u64::MAX)?;
        Ok(self.memory_estimate(&valid).summary())
    }

    fn memory_estimate(&self, valid: &Validated) -> MemoryEstimate {
        let led_arrays: Vec<DeclaredLeds> = self
            .leds
            .iter()
            .zip(&valid.led_counts)
            .zip(&valid.spreads)
            .map(|((def, &count), &spread)| DeclaredLeds {
                surface: def.surface.as_str(),
                count,
                spread,
            })
            .collect();
        MemoryEstimate::of(
            (valid.operator, !valid.occluders.is_empty()),
            &valid.screens,
            &led_arrays,
            &valid.viewer,
            &valid.projectors,
        )
    }

    /// The operator the scene asks for, `Auto` resolved by its patch count.
    fn operator_choice(&self, check: &Checker, patches: u64) -> Result<OperatorChoice, SceneError> {
        Ok(match self.solver.operator {
            OperatorDef::Auto => {
                OperatorChoice::automatic(usize::try_from(patches).unwrap_or(usize::MAX))
            }
            OperatorDef::Dense => OperatorChoice::Dense,
            OperatorDef::Compressed { tolerance } => {
                if !(tolerance > 0.0 && tolerance <= 0.01) {
                    return Err(check.fail(
                        "solver.operator.tolerance",
                        format!(
                            "must lie in (0, 0.01], got {}",
                            crate::input::shown(tolerance)
                        ),
                    ));
                }
                OperatorChoice::Compressed { tolerance }
            }
        })
    }

    fn blend_mode(&self, check: &Checker) -> Result<BlendMode, SceneError> {
        Ok(match self.blend {
            BlendDef::Feathered => BlendMode::Feathered,
            BlendDef::Optimal { misregistration_px } => {
                if !(misregistration_px > 0.0 && misregistration_px <= 100.0) {
                    return Err(check.fail(
                        "blend.misregistration_px",
                        format!(
                            "must lie in (0, 100] pixels, got {}",
                            crate::input::shown(misregistration_px)
                        ),
                    ));
                }
                BlendMode::Optimal { misregistration_px }
            }
        })
    }

    fn check_solver(&self, check: &Checker) -> Result<(), SceneError> {
        if !(self.solver.tolerance > 0.0 && self.solver.tolerance < 1.0) {
            return Err(check.fail(
                "solver.tolerance",
                format!(
                    "must lie in (0, 1), got {}",
                    crate::input::shown(self.solver.tolerance)
                ),
            ));
        }
        if self.solver.max_iterations == 0 {
            return Err(check.fail("solver.max_iterations", "must be at least 1"));
        }
        if let Some(s) = self.white_scale {
            brightness(check, "white_scale".into(), s)?;
        }
        Ok(())
    }
}
