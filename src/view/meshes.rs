//! Screen meshes showing the light the projector images deliver.
//!
//! Each surface becomes a grid mesh (two vertices per patch edge) with a texture of its
//! own. The textures are the delivered light sampled on a grid of texels over the surface
//! ([`DeliveredLight`](crate::model::delivery::DeliveredLight): the projector pixel that
//! covers each texel, the inter-reflected light and the coating's reflectance there), so
//! the 3D view is as sharp as the projector image, not the patches. The sampling runs on
//! the async pool whenever a new solution arrives ([`SurfaceLight`]); choosing another
//! quantity only recolours the texels.

use bevy::asset::RenderAssetUsages;
use bevy::camera::visibility::RenderLayers;
use bevy::image::ImageSampler;
use bevy::mesh::{Indices, PrimitiveTopology};
use bevy::prelude::*;
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat};
use bevy::tasks::{AsyncComputeTaskPool, Task, futures::check_ready};
use std::sync::Arc;

use crate::model::delivery::PointLight;
use crate::model::geometry::SurfaceGrid;
use crate::model::imaging::render::{self, Hit};
use crate::model::transport::visibility::Occluder;
use crate::sim::SimResults;
use crate::simulate::{self, Simulation, Simulator};

use super::ViewSettings;
use super::cameras::CameraMode;

/// Vertices per patch edge, minus one.
const SUBDIVISION: u32 = 2;
/// Texels per patch edge of the surface textures.
const TEXELS_PER_PATCH: u32 = 8;
/// The largest texture side.
const MAX_TEXELS: u32 = 1024;

/// What the screens are coloured by.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Quantity {
    /// The radiosity the viewer perceives (0–255 as in `perceived.png`).
    #[default]
    Perceived,
    /// The target, as the viewer should see it.
    Target,
    /// Photochromic reflectance.
    Reflectance,
    /// UV illuminance from the LEDs (normalised to its maximum).
    Uv,
    /// Projector input.
    ProjectorInput,
    /// Red where brighter than the target, green where darker.
    Difference,
    /// Pseudo-colour (viridis) of the perceived luminance.
    PseudoColour,
    /// Luminance with every projector at white, bounced light included (viridis, 0 to the
    /// largest).
    WhiteLuminance,
    /// The contrast reachable with a fully darkened coating (viridis, log scale).
    Contrast,
    /// The contrast reachable without the coating (the same scale).
    ContrastUncoated,
    /// The finest projector's pixels per centimetre (viridis, 0 to the largest).
    PixelDensity,
}

impl Quantity {
    /// Every quantity, in menu order.
    pub const ALL: [Quantity; 11] = [
        Quantity::Perceived,
        Quantity::Target,
        Quantity::Reflectance,
        Quantity::Uv,
        Quantity::ProjectorInput,
        Quantity::Difference,
        Quantity::PseudoColour,
        Quantity::WhiteLuminance,
        Quantity::Contrast,
        Quantity::ContrastUncoated,
        Quantity::PixelDensity,
    ];

    /// Menu label.
    pub fn label(self) -> &'static str {
        match self {
            Quantity::Perceived => "perceived radiosity",
            Quantity::Target => "target",
            Quantity::Reflectance => "reflectance",
            Quantity::Uv => "UV illuminance",
            Quantity::ProjectorInput => "projector input",
            Quantity::Difference => "difference to target",
            Quantity::PseudoColour => "pseudo-colour",
            Quantity::WhiteLuminance => "luminance at white (bounced light included)",
            Quantity::Contrast => "contrast reachable, coated",
            Quantity::ContrastUncoated => "contrast reachable, uncoated",
            Quantity::PixelDensity => "projector pixels per cm",
        }
    }
}

/// A mesh showing one surface; `slot` is the comparison column (`None`: the main view).
#[derive(Component, Clone, Debug)]
pub struct ScreenMesh {
    surface: usize,
    slot: Option<usize>,
    texture: Handle<Image>,
}

/// An occluder drawn in the main view.
#[derive(Component)]
pub struct OccluderMesh;

/// The delivered light and the target on one surface's texels, row 0 at the top (v = 1).
#[derive(Clone, Debug)]
pub struct TexelGrid {
    width: u32,
    height: u32,
    light: Vec<PointLight>,
    /// The target (0–255) as the viewer should see each texel.
    target: Vec<[f64; 3]>,
    /// Radiosity to the 0–255 scale.
    scale: f64,
    /// The largest UV illuminance of the solution.
    uv_peak: f64,
    /// The design maps on the 0–255 scale of their images: white luminance, contrast
    /// coated and uncoated, pixel density.
    design: Vec<[f64; 4]>,
}

/// The texel grids of every surface for the simulations the view shows.
#[derive(Resource, Default)]
pub struct SurfaceLight {
    /// The simulations sampled: the main one, then the comparison's columns.
    sampled: Vec<Arc<Simulation>>,
    /// Per simulation, per surface.
    grids: Vec<Vec<TexelGrid>>,
    task: Option<(Vec<Arc<Simulation>>, Task<Vec<Vec<TexelGrid>>>)>,
    /// Counts the grids that arrived (meshes recolour when it changes).
    generation: u64,
}

impl SurfaceLight {
    /// Whether the textures show `simulation`.
    pub fn shows(&self, simulation: &Arc<Simulation>) -> bool {
        self.sampled
            .first()
            .is_some_and(|s| Arc::ptr_eq(s, simulation))
    }
}

#[derive(Default)]
pub struct BuiltFor {
    simulator: Option<Arc<Simulator>>,
    compare: bool,
}

pub fn rebuild_meshes(
    mut commands: Commands,
    results: Res<SimResults>,
    settings: Res<ViewSettings>,
    existing: Query<Entity, Or<(With<ScreenMesh>, With<OccluderMesh>)>>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    mut images: ResMut<Assets<Image>>,
    mut built: Local<BuiltFor>,
) {
    let Some(simulator) = &results.simulator else {
        return;
    };
    let compare = settings.camera == CameraMode::Compare;
    if built
        .simulator
        .as_ref()
        .is_some_and(|s| Arc::ptr_eq(s, simulator))
        && built.compare == compare
    {
        return;
    }
    for entity in &existing {
        commands.entity(entity).despawn();
    }
    let slots: Vec<Option<usize>> = if compare {
        vec![Some(0), Some(1), Some(2)]
    } else {
        vec![None]
    };
    let installation = &simulator.transport.installation;
    for slot in slots {
        for (surface, grid) in installation.patches.surfaces.iter().enumerate() {
            let (w, h) = texture_size(grid);
            let texture = images.add(blank_texture(w, h));
            let material = materials.add(StandardMaterial {
                base_color: Color::WHITE,
                base_color_texture: Some(texture.clone()),
                unlit: true,
                cull_mode: None,
                ..default()
            });
            commands.spawn((
                Name::new(format!("mesh of {}", grid.name)),
                Mesh3d(meshes.add(surface_mesh(grid))),
                MeshMaterial3d(material),
                Transform::IDENTITY,
                RenderLayers::layer(slot.map_or(0, |s| s + 1)),
                ScreenMesh {
                    surface,
                    slot,
                    texture,
                },
            ));
        }
    }
    // Occluders (a visitor, furniture) as grey solids in the main view.
    let grey = materials.add(StandardMaterial {
        base_color: Color::srgb(0.35, 0.35, 0.38),
        unlit: true,
        ..default()
    });
    for occluder in &installation.occluders {
        commands.spawn((
            Name::new("occluder"),
            Mesh3d(meshes.add(occluder_mesh(occluder))),
            MeshMaterial3d(grey.clone()),
            Transform::IDENTITY,
            OccluderMesh,
        ));
    }
    built.simulator = Some(simulator.clone());
    built.compare = compare;
}

/// Texels of a surface's texture: [`TEXELS_PER_PATCH`] per patch edge, at most
/// [`MAX_TEXELS`] a side.
fn texture_size(grid: &SurfaceGrid) -> (u32, u32) {
    (
        (grid.columns * TEXELS_PER_PATCH).clamp(1, MAX_TEXELS),
        (grid.rows * TEXELS_PER_PATCH).clamp(1, MAX_TEXELS),
    )
}

fn blank_texture(width: u32, height: u32) -> Image {
    let mut image = Image::new(
        Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
        TextureDimension::D2,
        vec![0; (width * height * 4) as usize],
        TextureFormat::Rgba8UnormSrgb,
        RenderAssetUsages::default(),
    );
    image.sampler = ImageSampler::linear();
    image
}

/// A grid mesh over one surface, [`SUBDIVISION`] vertices per patch edge, with the texture
/// coordinates of its texel grid (row 0 at v = 1).
fn surface_mesh(grid: &SurfaceGrid) -> Mesh {
    let (nu, nv) = (grid.columns * SUBDIVISION, grid.rows * SUBDIVISION);
    let mut positions = Vec::with_capacity(((nu + 1) * (nv + 1)) as usize);
    let mut normals = Vec::with_capacity(positions.capacity());
    let mut uvs = Vec::with_capacity(positions.capacity());
    for j in 0..=nv {
        for i in 0..=nu {
            let (u, v) = (f64::from(i) / f64::from(nu), f64::from(j) / f64::from(nv));
            let p = grid.surface.point(u, v);
            positions.push(p.position.as_vec3().to_array());
            normals.push(p.normal.as_vec3().to_array());
            uvs.push([u as f32, 1.0 - v as f32]);
        }
    }
    let mut indices = Vec::with_capacity((6 * nu * nv) as usize);
    for j in 0..nv {
        for i in 0..nu {
            let a = j * (nu + 1) + i;
            let (b, c, d) = (a + 1, a + nu + 2, a + nu + 1);
            indices.extend_from_slice(&[a, b, c, a, c, d]);
        }
    }
    Mesh::new(
        PrimitiveTopology::TriangleList,
        RenderAssetUsages::default(),
    )
    .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, positions)
    .with_inserted_attribute(Mesh::ATTRIBUTE_NORMAL, normals)
    .with_inserted_attribute(Mesh::ATTRIBUTE_UV_0, uvs)
    .with_inserted_indices(Indices::U32(indices))
}

/// An occluder as a flat-shaded triangle mesh.
fn occluder_mesh(occluder: &Occluder) -> Mesh {
    let positions: Vec<[f32; 3]> = occluder
        .triangles()
        .iter()
        .flat_map(|t| t.iter().map(|p| p.as_vec3().to_array()))
        .collect();
    Mesh::new(
        PrimitiveTopology::TriangleList,
        RenderAssetUsages::default(),
    )
    .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, positions)
    .with_computed_flat_normals()
}

/// Starts sampling the delivered light of the shown simulations when they change, and
/// collects the result.
pub fn sample_surface_light(results: Res<SimResults>, mut light: ResMut<SurfaceLight>) {
    let (Some(simulator), Some(simulation)) = (&results.simulator, &results.simulation) else {
        return;
    };
    let mut wanted = vec![simulation.clone()];
    wanted.extend(results.comparison.iter().cloned());
    let same = |a: &[Arc<Simulation>], b: &[Arc<Simulation>]| {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| Arc::ptr_eq(x, y))
    };
    if same(&light.sampled, &wanted) {
        return;
    }
    if let Some((for_simulations, task)) = &mut light.task
        && same(for_simulations, &wanted)
    {
        if let Some(grids) = check_ready(task) {
            light.task = None;
            light.sampled = wanted;
            light.grids = grids;
            light.generation += 1;
        }
        return;
    }
    let (simulator, simulations) = (simulator.clone(), wanted.clone());
    let task = AsyncComputeTaskPool::get().spawn(async move {
        simulations
            .iter()
            .map(|simulation| texel_grids(&simulator, simulation))
            .collect()
    });
    light.task = Some((wanted, task));
}

/// The delivered light and the target on the texels of every surface.
fn texel_grids(simulator: &Simulator, simulation: &Simulation) -> Vec<TexelGrid> {
    use rayon::prelude::*;
    let light = simulator.delivered_light(simulation);
    let installation = &simulator.transport.installation;
    let viewer = simulator.viewer();
    let (vw, vh) = viewer.resolution;
    let scale = 255.0 / simulator.white;
    let smooth_target = simulation.target.scaled(scale);
    let uv_peak = simulation
        .solution
        .uv
        .iter()
        .cloned()
        .fold(0.0, f64::max)
        .max(1e-12);
    let design = simulate::design::DesignMaps::new(simulator)
        .map(|maps| maps.display_fields())
        .ok();
    installation
        .patches
        .surfaces
        .iter()
        .enumerate()
        .map(|(surface, grid)| {
            let (width, height) = texture_size(grid);
            type Texel = ((PointLight, [f64; 3]), [f64; 4]);
            let texels: Vec<Texel> = (0..width * height)
                .into_par_iter()
                .map(|k| {
                    let (ti, tj) = (k % width, k / width);
                    let hit = Hit {
                        surface: surface as u32,
                        u: (f64::from(ti) + 0.5) / f64::from(width),
                        v: 1.0 - (f64::from(tj) + 0.5) / f64::from(height),
                    };
                    let point = grid.surface.point(hit.u, hit.v);
                    // The original target where the viewer sees the point, the patch-level
                    // target elsewhere.
                    let target = viewer
                        .sees_front(point.position, point.normal)
                        .then(|| viewer.project(point.position))
                        .flatten()
                        .map(|(px, py)| render::bilinear(&simulation.seen_target, vw, vh, px, py))
                        .unwrap_or_else(|| {
                            render::sample(&installation.patches, &smooth_target, &hit)
                        });
                    let maps = design.as_ref().map_or([0.0; 4], |fields| {
                        std::array::from_fn(|m| {
                            render::sample(&installation.patches, &fields[m], &hit)[0]
                        })
                    });
                    ((light.at(&hit), target), maps)
                })
                .collect();
            let (pairs, design_texels): (Vec<(PointLight, [f64; 3])>, Vec<[f64; 4]>) =
                texels.into_iter().unzip();
            let (light, target): (Vec<PointLight>, Vec<[f64; 3]>) = pairs.into_iter().unzip();
            TexelGrid {
                width,
                height,
                light,
                target,
                scale,
                uv_peak,
                design: design_texels,
            }
        })
        .collect()
}

impl TexelGrid {
    /// The texels of `quantity` as sRGB bytes, RGBA.
    fn colours(&self, quantity: Quantity) -> Vec<u8> {
        let perceived = |l: &PointLight| l.radiosity.map(|v| v * self.scale);
        let shown: Vec<[f64; 3]> = match quantity {
            Quantity::Perceived => self.light.iter().map(perceived).collect(),
            Quantity::Target => self.target.clone(),
            Quantity::Reflectance => self
                .light
                .iter()
                .map(|l| l.reflectance.map(|r| 255.0 * r))
                .collect(),
            Quantity::Uv => self
                .light
                .iter()
                .map(|l| [255.0 * l.uv / self.uv_peak; 3])
                .collect(),
            Quantity::ProjectorInput => self
                .light
                .iter()
                .map(|l| l.input.map(|p| 255.0 * p))
                .collect(),
            Quantity::Difference => simulate::difference_image(
                &self.light.iter().map(perceived).collect::<Vec<_>>(),
                &self.target,
            ),
            Quantity::PseudoColour => {
                simulate::pseudo_colour(&self.light.iter().map(perceived).collect::<Vec<_>>())
            }
            Quantity::WhiteLuminance
            | Quantity::Contrast
            | Quantity::ContrastUncoated
            | Quantity::PixelDensity => {
                let m = match quantity {
                    Quantity::WhiteLuminance => 0,
                    Quantity::Contrast => 1,
                    Quantity::ContrastUncoated => 2,
                    _ => 3,
                };
                let grey: Vec<[f64; 3]> = self.design.iter().map(|d| [d[m]; 3]).collect();
                simulate::pseudo_colour(&grey)
            }
        };
        shown
            .iter()
            .flat_map(|p| {
                let [r, g, b] = p.map(|v| v.round().clamp(0.0, 255.0) as u8);
                [r, g, b, 255]
            })
            .collect()
    }
}

/// Refills the textures when new grids arrive or another quantity is chosen.
pub fn recolour_meshes(
    light: Res<SurfaceLight>,
    settings: Res<ViewSettings>,
    screen_meshes: Query<&ScreenMesh>,
    added: Query<(), Added<ScreenMesh>>,
    mut images: ResMut<Assets<Image>>,
    mut shown: Local<Option<(u64, Quantity)>>,
) {
    let now = (light.generation, settings.quantity);
    if *shown == Some(now) && added.is_empty() {
        return;
    }
    if light.grids.is_empty() {
        return;
    }
    for mesh in &screen_meshes {
        let slot = mesh.slot.map_or(0, |s| s + 1);
        let Some(grid) = light.grids.get(slot).and_then(|g| g.get(mesh.surface)) else {
            continue;
        };
        if let Some(mut image) = images.get_mut(&mesh.texture)
            && image.width() == grid.width
            && image.height() == grid.height
        {
            image.data = Some(grid.colours(settings.quantity));
        }
    }
    *shown = Some(now);
}

/// Paints the movie timeline's frame onto the main view's screens at patch level (its
/// perceived light, reflectance or UV; the other quantities stay the solution's), after
/// the solution's colours: whenever the frame, the quantity or those colours change.
pub fn show_timeline_frame(
    timeline: Option<Res<crate::sim::timeline::MovieTimeline>>,
    live: Option<Res<crate::sim::timeline::LiveMovie>>,
    results: Res<SimResults>,
    light: Res<SurfaceLight>,
    settings: Res<ViewSettings>,
    screen_meshes: Query<&ScreenMesh>,
    mut images: ResMut<Assets<Image>>,
    mut shown: Local<Option<(usize, Quantity, u64)>>,
) {
    let Some(simulator) = &results.simulator else {
        return;
    };
    let patches = &simulator.transport.installation.patches;
    if light.grids.is_empty() {
        return;
    }
    // What changes when a new frame comes: the timeline's frame index, or the count of
    // live frames computed.
    let timeline = timeline.filter(|t| t.patches == patches.len());
    let live_status = live
        .as_ref()
        .and_then(|l| l.player.as_ref())
        .map(|(_, player)| player.status());
    let frame = match (&timeline, &live_status) {
        (Some(timeline), _) => timeline.frame(),
        (None, Some(status)) => status.computed,
        (None, None) => return,
    };
    let key = (frame, settings.quantity, light.generation);
    if *shown == Some(key) {
        return;
    }
    let fields = match (&timeline, live_status) {
        (Some(timeline), _) => timeline.fields(frame, &simulator.transport.led_weights),
        (None, Some(status)) => match status.shown.filter(|f| f.radiosity.len() == patches.len()) {
            Some(latest) => (
                latest.radiosity.clone(),
                latest.reflectance.clone(),
                latest.uv.clone(),
            ),
            None => return,
        },
        (None, None) => return,
    };
    *shown = Some(key);
    paint(
        patches,
        settings.quantity,
        fields,
        &screen_meshes,
        &mut images,
    );
}

/// Fills the main view's textures with a movie frame's `(radiosity, reflectance, uv)` per
/// patch, as `quantity` shows them (the other quantities keep the solution's colours).
fn paint(
    patches: &crate::model::geometry::PatchTable,
    quantity: Quantity,
    (radiosity, reflectance, uv): (crate::model::RgbField, crate::model::RgbField, Vec<f64>),
    screen_meshes: &Query<&ScreenMesh>,
    images: &mut Assets<Image>,
) {
    use rayon::prelude::*;
    let field = match quantity {
        Quantity::Perceived => radiosity,
        Quantity::PseudoColour => radiosity,
        Quantity::Reflectance => reflectance.scaled(255.0),
        Quantity::Uv => {
            let peak = uv.iter().copied().fold(0.0, f64::max).max(1e-12);
            crate::model::RgbField::from_fn(uv.len(), |_, x| 255.0 * uv[x] / peak)
        }
        _ => return,
    };
    for mesh in screen_meshes.iter().filter(|m| m.slot.is_none()) {
        let Some(mut image) = images.get_mut(&mesh.texture) else {
            continue;
        };
        let (width, height) = (image.width(), image.height());
        let texels: Vec<[f64; 3]> = (0..width * height)
            .into_par_iter()
            .map(|k| {
                let hit = Hit {
                    surface: mesh.surface as u32,
                    u: (f64::from(k % width) + 0.5) / f64::from(width),
                    v: 1.0 - (f64::from(k / width) + 0.5) / f64::from(height),
                };
                render::sample(patches, &field, &hit)
            })
            .collect();
        let shown = if quantity == Quantity::PseudoColour {
            simulate::pseudo_colour(&texels)
        } else {
            texels
        };
        image.data = Some(
            shown
                .iter()
                .flat_map(|p| {
                    let [r, g, b] = p.map(|v| v.round().clamp(0.0, 255.0) as u8);
                    [r, g, b, 255]
                })
                .collect(),
        );
    }
}
