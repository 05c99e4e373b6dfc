//! Validation of a parsed scene and its conversion into the model's types.

use glam::DVec3;
use std::collections::HashSet;

use super::{
    CaveFace, LedLayoutDef, LedSpreadDef, MaterialDef, OccluderDef, ProjectionDef, SceneError,
    SceneFile, ShapeDef, ViewerDef,
};
use crate::model::form_factor::{self, FormFactors};
use crate::model::geometry::{CaveFaces, PatchTable, Pose, Screen, ScreenShape};
use crate::model::led::{self, LedArray, LedSpread};
use crate::model::progress::{Cancelled, Progress};
use crate::model::projector::Projector;
use crate::model::radiosity::SolverOptions;
use crate::model::visibility::{Occluder, OcclusionScene};

/// A validated scene in the model's terms: everything the pipeline needs, patches built.
#[derive(Debug)]
pub struct Installation {
    /// The scene's name.
    pub name: String,
    /// Where it came from (file path or the embedded default).
    pub origin: String,
    /// The scene as written (kept for the UI and for saving).
    pub file: SceneFile,
    /// Screens in world coordinates.
    pub screens: Vec<Screen>,
    /// All patches.
    pub patches: PatchTable,
    /// Projectors.
    pub projectors: Vec<Projector>,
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
    /// Form factors of all patches, with occluders.
    pub fn form_factors(&self, progress: &Progress) -> Result<FormFactors, Cancelled> {
        form_factor::compute(&self.patches, self.occlusion.as_ref(), progress)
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

    /// The K x N influence matrix `w_kx` of all LEDs, arrays in scene order, row-major.
    pub fn led_influence(&self) -> Vec<f32> {
        self.led_arrays
            .iter()
            .flat_map(|array| led::influence(&self.patches, array))
            .collect()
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

fn gib(bytes: u128) -> String {
    format!("{:.1} GiB", bytes as f64 / f64::from(1u32 << 30))
}

struct Checker<'a> {
    path: &'a str,
}

impl Checker<'_> {
    fn fail(&self, field: impl Into<String>, message: impl Into<String>) -> SceneError {
        SceneError::Invalid {
            path: self.path.to_string(),
            field: field.into(),
            message: message.into(),
        }
    }

    fn positive(&self, field: String, value: f64) -> Result<(), SceneError> {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(self.fail(
                field,
                format!("must be a positive number of metres, got {value}"),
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
            Err(self.fail(field, format!("must be {what}, got {value}")))
        }
    }

    fn count(&self, field: String, value: u32) -> Result<(), SceneError> {
        if value == 0 {
            Err(self.fail(field, "must be at least 1 patch"))
        } else {
            Ok(())
        }
    }

    fn point(&self, field: String, p: [f64; 3]) -> Result<DVec3, SceneError> {
        if p.iter().all(|v| v.is_finite()) {
            Ok(DVec3::from_array(p))
        } else {
            Err(self.fail(field, format!("must be finite, got {p:?}")))
        }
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
}

fn shape(check: &Checker, field: &str, def: &ShapeDef) -> Result<ScreenShape, SceneError> {
    let f = |name: &str| format!("{field}.{name}");
    Ok(match *def {
        ShapeDef::Corner {
            wall_width,
            height,
            columns,
            rows,
        } => {
            check.positive(f("wall_width"), wall_width)?;
            check.positive(f("height"), height)?;
            check.count(f("columns"), columns)?;
            check.count(f("rows"), rows)?;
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
                    format!("must be positive, got {patches_per_metre}"),
                ));
            }
            if faces.is_empty() {
                return Err(check.fail(f("faces"), "a CAVE needs at least one face"));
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
            ScreenShape::Cave {
                width,
                height,
                depth,
                faces: set,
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
            check.count(f("columns"), columns)?;
            check.count(f("rows"), rows)?;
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
            check.count(f("columns"), columns)?;
            check.count(f("rows"), rows)?;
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
            check.count(f("columns"), columns)?;
            check.count(f("rows"), rows)?;
            ScreenShape::Sphere {
                radius,
                columns,
                rows,
            }
        }
    })
}

fn check_material(check: &Checker, m: &MaterialDef) -> Result<(), SceneError> {
    for c in 0..3 {
        let (hi, lo) = (m.r_max[c], m.r_min[c]);
        if !(hi > 0.0 && hi < 1.0) {
            return Err(check.fail(
                format!("material.r_max[{c}]"),
                format!("reflectance must lie in (0, 1), got {hi}"),
            ));
        }
        if !(lo > 0.0 && lo <= hi) {
            return Err(check.fail(
                format!("material.r_min[{c}]"),
                format!("reflectance must lie in (0, r_max = {hi}], got {lo}"),
            ));
        }
    }
    if !(m.sensitivity.is_finite() && m.sensitivity >= 0.0) {
        return Err(check.fail(
            "material.sensitivity",
            format!("must be a non-negative number, got {}", m.sensitivity),
        ));
    }
    if let Some(t) = m.switching_time_s
        && !(t.is_finite() && t > 0.0)
    {
        return Err(check.fail(
            "material.switching_time_s",
            format!("must be positive, got {t}"),
        ));
    }
    Ok(())
}

fn check_viewer(check: &Checker, v: &ViewerDef) -> Result<(), SceneError> {
    check.orientation("viewer", v.position, v.look_at, v.up)?;
    if v.resolution.0 == 0 || v.resolution.1 == 0 {
        return Err(check.fail("viewer.resolution", "must be at least 1 x 1 pixels"));
    }
    match v.projection {
        ProjectionDef::Orthographic { height } => {
            check.positive("viewer.projection.height".into(), height)
        }
        ProjectionDef::Perspective { fov_y_deg } => check.within(
            "viewer.projection.fov_y_deg".into(),
            fov_y_deg,
            0.0,
            179.0,
            "an angle in (0, 179] degrees",
        ),
    }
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
        if self.screens.is_empty() {
            return Err(check.fail("screens", "a scene needs at least one screen"));
        }
        let mut names = HashSet::new();
        let mut screens = Vec::new();
        for (i, def) in self.screens.iter().enumerate() {
            let field = format!("screens[{i}]");
            if def.name.trim().is_empty() || def.name.contains('/') {
                return Err(check.fail(
                    format!("{field}.name"),
                    "must be non-empty and contain no '/'",
                ));
            }
            if !names.insert(def.name.clone()) {
                return Err(check.fail(
                    format!("{field}.name"),
                    format!("`{}` is used by another screen", def.name),
                ));
            }
            let position = check.point(format!("{field}.position"), def.position)?;
            let rotation = check.point(format!("{field}.rotation_deg"), def.rotation_deg)?;
            screens.push(Screen {
                name: def.name.clone(),
                shape: shape(&check, &format!("{field}.shape"), &def.shape)?,
                pose: Pose::from_position_ypr_deg(position, rotation),
            });
        }
        let patch_count: u64 = screens.iter().map(|s| s.shape.patch_count()).sum();
        let needed = FormFactors::dense_bytes(patch_count);
        if needed > u128::from(memory) {
            return Err(check.fail(
                "screens",
                format!(
                    "{patch_count} patches need a {patch_count} x {patch_count} form-factor matrix of {}, but only {} of memory is available; use fewer patches",
                    gib(needed),
                    gib(u128::from(memory))
                ),
            ));
        }

        check_material(&check, &self.material)?;
        check_viewer(&check, &self.viewer)?;
        if !(self.solver.tolerance > 0.0 && self.solver.tolerance < 1.0) {
            return Err(check.fail(
                "solver.tolerance",
                format!("must lie in (0, 1), got {}", self.solver.tolerance),
            ));
        }
        if self.solver.max_iterations == 0 {
            return Err(check.fail("solver.max_iterations", "must be at least 1"));
        }
        if let Some(s) = self.white_scale
            && !(s.is_finite() && s > 0.0)
        {
            return Err(check.fail("white_scale", format!("must be positive, got {s}")));
        }

        let occluders = self
            .occluders
            .iter()
            .enumerate()
            .map(|(i, def)| occluder(&check, i, def))
            .collect::<Result<Vec<_>, _>>()?;

        let patches = PatchTable::build(&screens);
        let occlusion = OcclusionScene::build(&occluders);

        if self.projectors.is_empty() {
            return Err(check.fail("projectors", "a scene needs at least one projector"));
        }
        let mut projectors = Vec::new();
        for (i, def) in self.projectors.iter().enumerate() {
            let field = format!("projectors[{i}]");
            let (position, target, up) =
                check.orientation(&field, def.position, def.look_at, def.up)?;
            check.within(
                format!("{field}.fov_y_deg"),
                def.fov_y_deg,
                0.0,
                179.0,
                "an angle in (0, 179] degrees",
            )?;
            if def.resolution.0 == 0 || def.resolution.1 == 0 {
                return Err(check.fail(
                    format!("{field}.resolution"),
                    "must be at least 1 x 1 pixels",
                ));
            }
            check.within(format!("{field}.gamma"), def.gamma, 0.0, 10.0, "in (0, 10]")?;
            if !(def.black_level >= 0.0 && def.black_level < 1.0) {
                return Err(check.fail(
                    format!("{field}.black_level"),
                    format!("must lie in [0, 1), got {}", def.black_level),
                ));
            }
            if !(def.power.is_finite() && def.power > 0.0) {
                return Err(check.fail(
                    format!("{field}.power"),
                    format!("must be positive, got {}", def.power),
                ));
            }
            let projector = Projector {
                name: def.name.clone(),
                position,
                rotation: Projector::look_rotation(position, target, up),
                fov_y: def.fov_y_deg.to_radians(),
                resolution: def.resolution,
                gamma: def.gamma,
                black_level: def.black_level,
                power: def.power,
            };
            if projector
                .gains(&patches, occlusion.as_ref())
                .iter()
                .all(|&g| g == 0.0)
            {
                return Err(check.fail(
                    field,
                    format!(
                        "projector `{}` sees no patch: check its position, look_at and fov_y_deg (patches must be inside its frustum, facing it and unoccluded)",
                        def.name
                    ),
                ));
            }
            projectors.push(projector);
        }

        let mut led_arrays = Vec::new();
        let mut led_info = Vec::new();
        for (i, def) in self.leds.iter().enumerate() {
            let field = format!("leds[{i}]");
            let Some(surface_index) = patches.surfaces.iter().position(|s| s.name == def.surface)
            else {
                let known: Vec<&str> = patches.surfaces.iter().map(|s| s.name.as_str()).collect();
                return Err(check.fail(
                    format!("{field}.surface"),
                    format!(
                        "no surface called `{}`; the scene has: {}",
                        def.surface,
                        known.join(", ")
                    ),
                ));
            };
            check.positive(format!("{field}.depth"), def.depth)?;
            if !(def.peak.is_finite() && def.peak > 0.0) {
                return Err(check.fail(
                    format!("{field}.peak"),
                    format!("must be positive, got {}", def.peak),
                ));
            }
            let spread = match def.spread {
                LedSpreadDef::Gaussian { sigma } => {
                    check.positive(format!("{field}.spread.sigma"), sigma)?;
                    LedSpread::Gaussian { sigma }
                }
                LedSpreadDef::PointSource { exponent } => {
                    if !(exponent.is_finite() && exponent >= 0.0) {
                        return Err(check.fail(
                            format!("{field}.spread.exponent"),
                            format!("must be non-negative, got {exponent}"),
                        ));
                    }
                    LedSpread::PointSource { exponent }
                }
            };
            let (length_u, length_v) = patches.surfaces[surface_index].surface.extent();
            let leds = match &def.layout {
                LedLayoutDef::Honeycomb {
                    pitch,
                    columns,
                    rows,
                    offset,
                } => {
                    check.positive(format!("{field}.layout.pitch"), *pitch)?;
                    if *columns == 0 || *rows == 0 {
                        return Err(check.fail(
                            format!("{field}.layout"),
                            "needs at least one column and one row",
                        ));
                    }
                    let leds = led::honeycomb(
                        &patches,
                        surface_index,
                        *pitch,
                        *columns,
                        *rows,
                        *offset,
                        def.depth,
                    );
                    let wanted = (*columns * *rows) as usize;
                    if leds.len() < wanted {
                        return Err(check.fail(
                            format!("{field}.layout"),
                            format!(
                                "{} of the {wanted} LEDs fall outside `{}` ({length_u:.4} x {length_v:.4} m): LEDs must be behind the screen; reduce pitch, columns or rows",
                                wanted - leds.len(),
                                def.surface
                            ),
                        ));
                    }
                    leds
                }
                LedLayoutDef::Explicit { positions } => {
                    if positions.is_empty() {
                        return Err(check.fail(format!("{field}.layout.positions"), "lists no LED"));
                    }
                    positions
                        .iter()
                        .enumerate()
                        .map(|(k, &(s, t))| {
                            led::led_at(&patches, surface_index, s, t, def.depth).ok_or_else(|| {
                                check.fail(
                                    format!("{field}.layout.positions[{k}]"),
                                    format!(
                                        "({s}, {t}) is not behind `{}`, whose surface spans (0..{length_u:.4}, 0..{length_v:.4}) m",
                                        def.surface
                                    ),
                                )
                            })
                        })
                        .collect::<Result<Vec<_>, _>>()?
                }
            };
            led_arrays.push(LedArray {
                leds,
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
            file: self.clone(),
            screens,
            patches,
            projectors,
            led_arrays,
            led_info,
            occluders,
            occlusion,
            solver: SolverOptions {
                tolerance: self.solver.tolerance,
                max_iterations: self.solver.max_iterations,
            },
        })
    }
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
