//! Validation of a parsed scene and its conversion into the model's types.
//!
//! Every value is checked before any heavy work starts, in file order, and the first
//! problem is reported with the file and the field path (`screens[0].shape.wall_width`).
//! The cheap checks come first; the memory the scene will need is estimated from the
//! declared counts before any patch or LED is generated, so an absurd scene is refused
//! without allocating it.
//!
//! The checks are grouped by what they check: [`checker`] holds the field-level checks
//! every part shares (numbers, points, names), [`shapes`] the screens and their patches,
//! [`devices`] the coating, viewer, projectors and occluders, [`leds`] the LED arrays.
//! This module runs them in order and builds the [`Installation`].

mod checker;
mod devices;
mod leds;
mod shapes;

pub(super) use checker::Checker;

use std::collections::{BTreeMap, HashMap};

use glam::DVec3;

use self::devices::{brightness, material, occluder, projector, viewer};
use self::leds::{
    coincident_leds, declared_leds, led_spread, place_leds, spot_warnings, surface_named,
};
use self::shapes::{check_patch_sizes, check_screens_apart, shape};
use super::memory::{DeclaredLeds, MemoryEstimate};
use super::{BlendDef, OperatorDef, SceneError, SceneFile};
use crate::model::devices::led::{self, Led, LedArray, LedSpread, LedWeights};
use crate::model::devices::{BlendMode, PhcMaterial, ProjectorModel};
use crate::model::geometry::{PatchTable, PlacedScreen, Pose};
use crate::model::imaging::Camera;
use crate::model::imaging::render::ScreenRaycaster;
use crate::model::progress::{Cancelled, Progress};
use crate::model::transport::radiosity::SolverOptions;
use crate::model::transport::visibility::{Occluder, OcclusionScene, ScreenShading};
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
    /// `G_x` of every patch for each projector, in scene order (computed by the checks,
    /// which refuse a projector that lights no patch, and kept for the pipeline).
    pub gains: Vec<Vec<f64>>,
    /// What the checks found odd but not wrong (a surface no projector lights or facing
    /// away from the viewer inside its image, LEDs that reach no patch, a loose solver
    /// tolerance), one sentence each: the commands show them as warnings.
    pub warnings: Vec<String>,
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
    /// A digest of what the installation builds that a movie's screen depends on (its
    /// screens, projectors, viewer, coating, LEDs, occluders, white scale and blend), from
    /// the exact (shortest round-trip) text of its parts; not its name or where it was
    /// read from. A movie's state and report keep it, to refuse another scene's.
    pub fn digest(&self) -> String {
        let parts = format!(
            "{:?}|{:?}|{:?}|{:?}|{:?}|{:?}|{:?}|{:?}",
            self.screens,
            self.projectors,
            self.viewer,
            self.material,
            self.led_arrays,
            self.occluders,
            self.white_scale,
            self.blend,
        );
        let crc = crc::Crc::<u64>::new(&crc::CRC_64_ECMA_182);
        format!("{:016x}", crc.checksum(parts.as_bytes()))
    }

    /// A digest of everything a simulation of the installation depends on: its
    /// [`digest`](Self::digest), its solver and operator settings and its projectors'
    /// gains. Two scenes written differently (`28` and `28.0`, a grey and its three
    /// equal channels) that build the same have the same.
    pub fn simulation_digest(&self) -> u64 {
        let parts = format!(
            "{}|{:?}|{:?}|{:?}",
            self.digest(),
            self.solver,
            self.operator,
            self.gains
        );
        crc::Crc::<u64>::new(&crc::CRC_64_ECMA_182).checksum(parts.as_bytes())
    }
    /// Form factors of all patches, with occluders, stored as the scene chooses.
    pub fn form_factors(&self, progress: &Progress) -> Result<Operator, Cancelled> {
        Operator::build(
            &self.patches,
            self.occlusion.as_ref(),
            self.operator,
            progress,
        )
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

/// A forward-solver tolerance above which the solved radiosity may differ from the exact
/// one by a level of 255 or so (the error is about the tolerance over `1 - r`).
const LOOSE_SOLVER_TOLERANCE: f64 = 1e-3;

/// The tightest forward-solver tolerance a scene may ask for: the residual's rounding
/// floor in double precision (1e-16 on the corner, more on larger scenes) with room to
/// spare.
const TIGHTEST_SOLVER_TOLERANCE: f64 = 1e-12;

/// Budget used when the available memory cannot be read.
const FALLBACK_MEMORY: u64 = 8 << 30;

/// The range of the brightness and light scales a scene may give (a projector's power or
/// lumens, the white scale, an LED's peak): far wider than any installation needs, and
/// narrow enough that their squares and products, which the optimisation forms, stay
/// finite and normal in double precision.
pub(super) const SCALE_RANGE: std::ops::RangeInclusive<f64> = 1e-9..=1e12;

/// The widest image a projector or the viewer may have, in pixels on a side: four times
/// a 16K image (larger ones run out of memory anyway, which the estimate then says).
pub(super) const MAX_PIXELS_ACROSS: u32 = 65536;

/// The largest coordinate or length in a scene, in metres: a thousand kilometres, far
/// beyond any installation and well inside the range of the single-precision rays that
/// test the occluders (a mesh vertex at 1e39 m overflowed them).
pub(super) const MAX_METRES: f64 = 1e6;

/// The tightest far-field tolerance of the compressed operator: the precision of the f32
/// it stores.
pub const MIN_COMPRESSION_TOLERANCE: f64 = 1e-7;

/// The largest coating sensitivity: a quarter of a million times the paper's coating (4).
/// Far beyond it the reflectance's derivative in the drive underflows, and the LEDs would
/// stay off without a word.
pub(super) const MAX_SENSITIVITY: f64 = 1e6;

/// The surfaces that no projector lights, and those that face away from the viewer while
/// lying in its image: legal, but their patches take part in the per-patch figures.
fn surface_warnings(patches: &PatchTable, gains: &[Vec<f64>], viewer: &Camera) -> Vec<String> {
    let mut warnings = Vec::new();
    for grid in &patches.surfaces {
        let range = grid.patch_range();
        if range.clone().all(|x| gains.iter().all(|g| g[x] == 0.0)) {
            warnings.push(format!(
                "surface `{}` is lit by no projector (it faces away from them, lies outside their images, or is hidden by occluders or other screens): it stays dark, yet its {} patches count in the per-patch MSE",
                grid.name,
                range.len()
            ));
        }
        if range.clone().any(|x| viewer.in_image(patches.centres[x]))
            && !range
                .clone()
                .any(|x| viewer.sees_front(patches.centres[x], patches.normals[x]))
        {
            warnings.push(format!(
                "surface `{}` faces away from the viewer, yet lies in its image: the target is mapped onto it through whatever is in front, though no one sees it (turn the screen round with rotation_deg if its front was meant for the audience)",
                grid.name
            ));
        }
    }
    warnings
}

/// Fewer of a projector's pixels than this on a patch (2 x 2) and its image cannot give the
/// patches their own light: the patch solution assumes each patch's light is set on its
/// own. Measured on the corner (`camera`, `proposed`): 8 pixels a patch deliver the
/// reported MSE within 6 %, 5 within 16 %, 3 are 26 % off, 1.3 nearly three times (README).
pub const MIN_PIXELS_PER_PATCH: f64 = 4.0;

/// Patches may fall short of [`MIN_PIXELS_PER_PATCH`] at the rim of a projector's reach
/// (grazing light) or at a dome's pole (slivers: 2 % of the shipped dome's area at 512 x 512)
/// without a warning; over more than this fraction of the area it lights, the delivered
/// light is no longer the patch solution's.
const COARSE_AREA_FRACTION: f64 = 0.05;

/// The projectors whose pixels are too coarse for the patches they light: there the image
/// cannot deliver what the patch solution promises, and `delivered_mse` will say so.
fn coarse_projectors(
    projectors: &[ProjectorModel],
    patches: &PatchTable,
    gains: &[Vec<f64>],
) -> Vec<String> {
    let mut warnings = Vec::new();
    for (i, (projector, gain)) in projectors.iter().zip(gains).enumerate() {
        // Per lit patch: its area and how many pixels cover it.
        let lit: Vec<(f64, f64)> = (0..patches.len())
            .filter(|&x| gain[x] > 0.0)
            .filter_map(|x| {
                let size = projector.pixel_size_at(patches.centres[x], patches.normals[x])?;
                (size > 0.0).then(|| (patches.areas[x], patches.areas[x] / (size * size)))
            })
            .collect();
        let area: f64 = lit.iter().map(|(a, _)| a).sum();
        let (coarse, coarse_area) = lit
            .iter()
            .filter(|(_, pixels)| *pixels < MIN_PIXELS_PER_PATCH)
            .fold((0, 0.0), |(n, sum), (a, _)| (n + 1, sum + a));
        if coarse_area > COARSE_AREA_FRACTION * area {
            let fewest = lit.iter().map(|(_, p)| *p).fold(f64::INFINITY, f64::min);
            warnings.push(format!(
                "projectors[{i}]: `{}` puts fewer than {MIN_PIXELS_PER_PATCH} of its pixels (2 x 2) on {coarse} of the {} patches it lights ({} % of their area; {} pixels at the fewest), so its image cannot give each patch its own light and delivers less than the patch solution (`delivered_mse` in the report says how much); raise its resolution, or use larger patches (the shape's columns and rows, or patches_per_metre)",
                projector.name,
                lit.len(),
                (100.0 * coarse_area / area).round(),
                crate::input::shown((fewest * 100.0).round() / 100.0)
            ));
        }
    }
    warnings
}

/// The surfaces a box occluder cuts through: the patches whose centres lie inside it are
/// hidden from the projectors, the viewer and the other patches, yet count in the
/// per-patch figures.
fn occluders_cutting_screens(occluders: &[Occluder], patches: &PatchTable) -> Vec<String> {
    let mut warnings = Vec::new();
    for (i, occluder) in occluders.iter().enumerate() {
        for grid in &patches.surfaces {
            let inside = grid
                .patch_range()
                .filter(|&x| occluder.holds(patches.centres[x]))
                .count();
            if inside > 0 {
                warnings.push(format!(
                    "occluders[{i}], a box, cuts through surface `{}`: {inside} of its {} patch centres lie inside the box, so they get no light and exchange none, yet count in the per-patch MSE; move the box off the screen or make it smaller",
                    grid.name,
                    grid.patch_range().len()
                ));
            }
        }
    }
    warnings
}

/// Takes the light off the patches that another part of the screens hides from a
/// projector at `position` (the pixels' rays stop at the first screen they meet, so the
/// patch model must too); returns how many were lit before.
fn shade_by_screens(
    gain: &mut [f64],
    position: DVec3,
    patches: &PatchTable,
    screens: &ScreenRaycaster,
) -> usize {
    use rayon::prelude::*;
    gain.par_iter_mut()
        .enumerate()
        .filter(|(x, g)| **g > 0.0 && screens.blocked(position, patches, *x))
        .map(|(_, g)| *g = 0.0)
        .count()
}

/// The most pixels of the viewer's image [`backs_seen`] looks through, along each axis.
const BACK_SAMPLES: u32 = 64;

/// A warning when more than one in a hundred of the pixels of the viewer's image that meet
/// a screen meet it from behind (sampled on a grid of at most [`BACK_SAMPLES`] squared):
/// the viewer is outside a closed screen or behind one, and those pixels would show the
/// light of its front as if the screen were transparent.
fn backs_seen(viewer: &Camera, patches: &PatchTable, screens: &ScreenRaycaster) -> Option<String> {
    let (width, height) = viewer.resolution;
    let (columns, rows) = (width.min(BACK_SAMPLES), height.min(BACK_SAMPLES));
    let mut seen = 0usize;
    let mut backs: BTreeMap<u32, usize> = BTreeMap::new();
    for j in 0..rows {
        for i in 0..columns {
            let px = (f64::from(i) + 0.5) * f64::from(width) / f64::from(columns);
            let py = (f64::from(j) + 0.5) * f64::from(height) / f64::from(rows);
            let (origin, direction) = viewer.ray(px, py);
            let Some(hit) = screens.cast_ray(origin, direction) else {
                continue;
            };
            seen += 1;
            let normal = patches.surfaces[hit.surface as usize]
                .surface
                .point(hit.u, hit.v)
                .normal;
            if normal.dot(direction) > 0.0 {
                *backs.entry(hit.surface).or_default() += 1;
            }
        }
    }
    let back: usize = backs.values().sum();
    if back * 100 <= seen {
        return None;
    }
    let names: Vec<&str> = backs
        .keys()
        .map(|&s| patches.surfaces[s as usize].name.as_str())
        .collect();
    Some(format!(
        "viewer: {:.0} % of what it sees of the screens is their back ({}): it stands behind a screen or outside a closed one, and sees the light on the front as if through the screen",
        100.0 * back as f64 / seen as f64,
        names.join(", ")
    ))
}

/// How many of its spot's sigmas a Gaussian LED array may sit behind its surface before
/// the scene is warned about (the paper's corner: 10 mm behind, 6 mm spots).
const FAR_GAUSSIAN_DEPTH: f64 = 100.0;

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
    /// What the field checks found odd but not wrong.
    warnings: Vec<String>,
}

impl SceneFile {
    /// Validates the scene and builds its patches, projectors, LEDs and occluders. `origin`
    /// names the file in errors.
    pub fn build(&self, origin: &str) -> Result<Installation, SceneError> {
        self.build_with_memory(origin, super::memory_available().unwrap_or(FALLBACK_MEMORY))
    }

    /// [`build`](Self::build) against a given memory budget in bytes.
    pub fn build_with_memory(&self, origin: &str, memory: u64) -> Result<Installation, SceneError> {
        let check = Checker { path: origin };
        let valid = self.validate(&check, memory)?;
        self.memory_estimate(&valid).check(&check, memory)?;

        let patches = PatchTable::build(&valid.screens);
        check_patch_sizes(&check, &patches)?;
        check_screens_apart(&check, &valid.screens, &patches)?;
        let occlusion = OcclusionScene::for_installation(&valid.occluders, &patches);
        if valid.occluders.is_empty()
            && occlusion
                .as_ref()
                .is_some_and(OcclusionScene::has_screen_shading)
        {
            // Screens standing between others store their shadows' edges as occluders do.
            self.memory_estimate_with(&valid, true)
                .check(&check, memory)?;
        }
        let screens = ScreenRaycaster::new(&patches);
        let mut gains = Vec::new();
        let mut shadow_warnings = Vec::new();
        for (i, projector) in valid.projectors.iter().enumerate() {
            let mut gain = projector.gains(&patches, occlusion.as_ref());
            let shadowed = shade_by_screens(&mut gain, projector.position, &patches, &screens);
            if shadowed > 0 {
                shadow_warnings.push(format!(
                    "projectors[{i}]: {shadowed} patches in the image of `{}` and facing it lie behind another part of the screens from where it stands, so they get none of its light",
                    projector.name
                ));
            }
            if gain.iter().all(|&g| g == 0.0) {
                return Err(check.fail(
                    format!("projectors[{i}]"),
                    format!(
                        "projector `{}` sees no patch: check its position, look_at and fov_y_deg (patches must be inside its frustum, facing it, and hidden neither by occluders nor by other screens)",
                        projector.name
                    ),
                ));
            }
            gains.push(gain);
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
        let mut warnings = surface_warnings(&patches, &gains, viewer);
        warnings.extend(shadow_warnings);
        warnings.extend(backs_seen(viewer, &patches, &screens));
        warnings.extend(occluders_cutting_screens(&valid.occluders, &patches));
        warnings.extend(coarse_projectors(&valid.projectors, &patches, &gains));
        warnings.extend(valid.warnings);
        let mut led_arrays = Vec::new();
        let mut led_info = Vec::new();
        for (i, (def, spread)) in self.leds.iter().zip(valid.spreads).enumerate() {
            let field = format!("leds[{i}]");
            let surface_index = surface_named(&check, &field, &patches, &def.surface)?;
            let array = LedArray {
                leds: place_leds(&check, &field, def, &patches, surface_index)?,
                spread,
                peak: def.peak,
            };
            warnings.extend(spot_warnings(&field, &def.surface, &patches, &array));
            led_arrays.push(array);
            led_info.push(LedArrayInfo {
                surface: def.surface.clone(),
                surface_index,
            });
        }
        warnings.extend(coincident_leds(&led_arrays));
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
            gains,
            warnings,
        })
    }

    /// Every check that needs no patches, in file order.
    fn validate(&self, check: &Checker, memory: u64) -> Result<Validated, SceneError> {
        // Shown on terminals and in reports: an escape sequence would act there, and an
        // invisible character make it read as another name.
        if let Some(c) = self.name.chars().find(|&c| crate::input::is_hidden(c)) {
            return Err(check.fail(
                "name",
                format!(
                    "`{}` holds the control or invisible character '{}'; the scene's name is shown in terminals and reports",
                    crate::input::excerpt(&self.name),
                    crate::input::shown_char(c)
                ),
            ));
        }
        // Shown in the viewer's panel: lines are fine, what acts on or hides in text is not.
        if let Some(c) = self
            .description
            .chars()
            .find(|&c| c != '\n' && c != '\t' && crate::input::is_hidden(c))
        {
            return Err(check.fail(
                "description",
                format!(
                    "`{}` holds the control or invisible character '{}'",
                    crate::input::excerpt(&self.description),
                    crate::input::shown_char(c)
                ),
            ));
        }
        if self.screens.is_empty() {
            return Err(check.fail("screens", "a scene needs at least one screen"));
        }
        let mut names = HashMap::new();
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
        let mut warnings: Vec<String> = self.check_solver(check)?.into_iter().collect();
        let occluders = self
            .occluders
            .iter()
            .enumerate()
            .map(|(i, def)| occluder(check, i, def))
            .collect::<Result<Vec<_>, _>>()?;
        // The perceived image is of the screens alone: an eye inside a box would see none.
        if let Some(i) = occluders.iter().position(|o| o.holds(viewer.position)) {
            return Err(check.fail(
                "viewer.position",
                format!("lies inside occluders[{i}], a box, which would hide every screen from it"),
            ));
        }
        if self.projectors.is_empty() {
            return Err(check.fail("projectors", "a scene needs at least one projector"));
        }
        let mut names = HashMap::new();
        let mut projectors = Vec::new();
        for (i, def) in self.projectors.iter().enumerate() {
            check.name(format!("projectors[{i}].name"), &def.name, &mut names)?;
            projectors.push(projector(check, i, def)?);
            let first_step =
                def.black_level + (1.0 - def.black_level) * (1.0f64 / 255.0).powf(def.gamma);
            // At gamma 1 the first step is 0.4 % of white; past 1 % it shows.
            if def.gamma < 1.0 && first_step > 0.01 {
                warnings.push(format!(
                    "projectors[{i}].gamma: {} is below 1, so the 8-bit input's first step already gives {:.0} % of white: its images cannot give dark patches the fine levels the solution asks (measured projectors have a gamma of about 1.8 to 2.6; 1 for one linearised)",
                    crate::input::shown(def.gamma),
                    100.0 * first_step
                ));
            }
        }
        let (spreads, led_counts) = self.validate_leds(check, &mut warnings)?;
        let blend = self.blend_mode(check)?;
        Ok(Validated {
            warnings,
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

    /// Each LED array's spread and declared count, in file order; odd but legal depths go
    /// into `warnings`.
    fn validate_leds(
        &self,
        check: &Checker,
        warnings: &mut Vec<String>,
    ) -> Result<(Vec<LedSpread>, Vec<u64>), SceneError> {
        let mut spreads = Vec::new();
        let mut led_counts = Vec::new();
        for (i, def) in self.leds.iter().enumerate() {
            let field = format!("leds[{i}]");
            let spread = led_spread(check, &field, def)?;
            if let LedSpread::Gaussian { sigma } = spread
                && def.depth > FAR_GAUSSIAN_DEPTH * sigma
            {
                warnings.push(format!(
                    "{field}.depth: {} m behind the surface, {} times its spot's sigma ({} m): a Gaussian spot's size is its sigma whatever the depth, which only places the LEDs (leds.csv), so LEDs this far back would need optics to light such spots (a PointSource spread widens with the depth)",
                    crate::input::shown(def.depth),
                    // A sigma of a subnormal metre would make the ratio infinite.
                    if (def.depth / sigma).is_finite() {
                        crate::input::shown((def.depth / sigma).round())
                    } else {
                        "countless".to_string()
                    },
                    crate::input::shown(sigma)
                ));
            }
            spreads.push(spread);
            led_counts.push(declared_leds(check, &field, &def.layout)?);
        }
        Ok((spreads, led_counts))
    }

    /// What the scene is estimated to need in memory, built and run: about how much, and
    /// what needs it (the parts over a hundredth of the total, largest first). Checked by
    /// [`build`](Self::build), which refuses a scene that needs more than the machine has.
    /// `patches` are the scene's, where it was built already (they tell whether screens
    /// shade each other); without them the screens are laid out again.
    pub fn estimated_memory(
        &self,
        origin: &str,
        patches: Option<&PatchTable>,
    ) -> Result<String, SceneError> {
        let check = Checker { path: origin };
        let valid = self.validate(&check, u64::MAX)?;
        let estimate = self.memory_estimate(&valid);
        if !valid.occluders.is_empty() || valid.screens.len() < 2 {
            return Ok(estimate.summary());
        }
        // Screens standing between others store their shadows' edges as occluders do,
        // which only the patches tell; a scene too large to build is not laid out to
        // find out, and says so.
        let memory = super::memory_available().unwrap_or(FALLBACK_MEMORY);
        if estimate.check(&check, memory).is_err() {
            return Ok(format!(
                "{}; not counting the shadows of screens that may stand between others (too large to lay out on this machine)",
                estimate.summary()
            ));
        }
        let shaded_by_screens = match patches {
            Some(patches) => ScreenShading::build(patches).is_some(),
            None => ScreenShading::build(&PatchTable::build(&valid.screens)).is_some(),
        };
        Ok(if shaded_by_screens {
            self.memory_estimate_with(&valid, true).summary()
        } else {
            estimate.summary()
        })
    }

    fn memory_estimate(&self, valid: &Validated) -> MemoryEstimate {
        self.memory_estimate_with(valid, !valid.occluders.is_empty())
    }

    /// The estimate with the operator's shadows (`occluded`) or without.
    fn memory_estimate_with(&self, valid: &Validated, occluded: bool) -> MemoryEstimate {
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
            (valid.operator, occluded),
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
                // The blocks are stored in f32: a tolerance below its precision compresses
                // nothing (every block is kept exactly, 400 MB at 20,000 patches where the
                // estimate counts 32 MB), and the dense operator is exact.
                if !(MIN_COMPRESSION_TOLERANCE..=0.01).contains(&tolerance) {
                    return Err(check.fail(
                        "solver.operator.tolerance",
                        format!(
                            "must lie in [{}, 0.01] (the stored form factors are f32, precise to about 1e-7; for exact ones use `operator: Dense`), got {}",
                            crate::input::shown(MIN_COMPRESSION_TOLERANCE),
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

    /// The solver's settings; a loose tolerance is allowed, with a warning.
    fn check_solver(&self, check: &Checker) -> Result<Option<String>, SceneError> {
        if !(self.solver.tolerance > 0.0 && self.solver.tolerance < 1.0) {
            return Err(check.fail(
                "solver.tolerance",
                format!(
                    "must lie in (0, 1), got {}",
                    crate::input::shown(self.solver.tolerance)
                ),
            ));
        }
        if self.solver.tolerance < TIGHTEST_SOLVER_TOLERANCE {
            return Err(check.fail(
                "solver.tolerance",
                format!(
                    "{} is tighter than double precision reaches (a forward solve ends with a relative residual of 1e-16 to 1e-13, and would run out of iterations after all its work); give at least {}",
                    crate::input::shown(self.solver.tolerance),
                    crate::input::shown(TIGHTEST_SOLVER_TOLERANCE)
                ),
            ));
        }
        if self.solver.max_iterations == 0 {
            return Err(check.fail("solver.max_iterations", "must be at least 1"));
        }
        if let Some(s) = self.white_scale {
            brightness(check, "white_scale".into(), s)?;
        }
        let r = self.material.r_max.iter().copied().fold(0.0, f64::max);
        Ok((self.solver.tolerance > LOOSE_SOLVER_TOLERANCE).then(|| {
            format!(
                "solver.tolerance: {} is loose: a forward solve stopped there may leave the radiosity off by up to {} % of its value (the residual over 1 - r_max), enough to move the MSE; the default is 1e-6",
                crate::input::shown(self.solver.tolerance),
                crate::input::shown((1000.0 * self.solver.tolerance / (1.0 - r)).round() / 10.0),
            )
        }))
    }
}
