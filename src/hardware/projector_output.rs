//! The projector output: a second window (borderless, full screen on a chosen monitor, or
//! windowed at the projector's resolution) showing exactly the image composed for the
//! projector (`projector.png`, pixel for pixel: a quad filling the frustum with the image
//! as its nearest-sampled texture). Test patterns (white, black, a grid) replace it for
//! alignment.

use bevy::asset::RenderAssetUsages;
use bevy::camera::RenderTarget;
use bevy::camera::visibility::RenderLayers;
use bevy::core_pipeline::tonemapping::{DebandDither, Tonemapping};
use bevy::prelude::*;
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat};
use bevy::window::{MonitorSelection, WindowMode, WindowRef, WindowResolution};

use bevy::image::ImageSampler;
use std::sync::Arc;

use crate::scene::ProjectorDef;
use crate::sim::{Projector, SimResults};
use crate::simulate::Simulation;

/// Render layer of the meshes and the pattern the projector window shows.
pub const PROJECTOR_LAYER: usize = 4;

/// What the projector window shows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Pattern {
    /// The compensated projector image.
    #[default]
    Image,
    /// Full white.
    White,
    /// Full black.
    Black,
    /// A white grid on black, every 64 pixels, with a cross at the centre.
    Grid,
}

impl Pattern {
    /// Every pattern, in menu order.
    pub const ALL: [Pattern; 4] = [
        Pattern::Image,
        Pattern::White,
        Pattern::Black,
        Pattern::Grid,
    ];

    /// Menu label.
    pub fn label(self) -> &'static str {
        match self {
            Pattern::Image => "projector image",
            Pattern::White => "white",
            Pattern::Black => "black",
            Pattern::Grid => "grid",
        }
    }
}

/// How the projector window is placed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Placement {
    /// Borderless full screen on monitor `n`.
    Fullscreen(usize),
    /// A window at the projector's resolution (for previews and tests).
    Windowed,
}

/// The projector window's settings and entities.
#[derive(Resource, Clone, Debug)]
pub struct ProjectorOutput {
    /// Placement of the window.
    pub placement: Placement,
    /// What it shows.
    pub pattern: Pattern,
    /// The window entity, once spawned.
    pub window: Option<Entity>,
    camera: Option<Entity>,
    quad: Option<Entity>,
    images: Option<[Handle<StandardMaterial>; 3]>,
    /// The projector image's material, and the solution it shows.
    image: Option<(Handle<StandardMaterial>, Arc<Simulation>)>,
}

impl ProjectorOutput {
    /// Settings for a window to be opened.
    pub fn new(placement: Placement) -> Self {
        Self {
            placement,
            pattern: Pattern::Image,
            window: None,
            camera: None,
            quad: None,
            images: None,
            image: None,
        }
    }
}

/// Adds the projector window when a [`ProjectorOutput`] resource is present.
pub struct ProjectorOutputPlugin;

impl Plugin for ProjectorOutputPlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(
            Update,
            (open_window, follow_projector, update_image, show_pattern).chain(),
        );
    }
}

fn grid_image(width: u32, height: u32) -> Image {
    let mut data = vec![0u8; (width * height * 4) as usize];
    for y in 0..height {
        for x in 0..width {
            let on_grid = x % 64 == 0 || y % 64 == 0 || x == width - 1 || y == height - 1;
            let on_cross = (x as i64 - i64::from(width / 2)).abs() <= 1
                || (y as i64 - i64::from(height / 2)).abs() <= 1;
            let v = if on_grid || on_cross { 255 } else { 0 };
            let i = ((y * width + x) * 4) as usize;
            data[i..i + 4].copy_from_slice(&[v, v, v, 255]);
        }
    }
    Image::new(
        Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
        TextureDimension::D2,
        data,
        TextureFormat::Rgba8UnormSrgb,
        RenderAssetUsages::default(),
    )
}

fn open_window(
    mut commands: Commands,
    output: Option<ResMut<ProjectorOutput>>,
    projectors: Query<&Projector>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    mut images: ResMut<Assets<Image>>,
) {
    let Some(mut output) = output else {
        return;
    };
    if output.window.is_some() {
        return;
    }
    let Some(projector) = projectors.iter().min_by_key(|p| p.order) else {
        return;
    };
    let (w, h) = projector.def.resolution;
    let mode = match output.placement {
        Placement::Fullscreen(monitor) => {
            WindowMode::BorderlessFullscreen(MonitorSelection::Index(monitor))
        }
        Placement::Windowed => WindowMode::Windowed,
    };
    let window = commands
        .spawn(Window {
            title: format!("interreflect projector {}", projector.def.name),
            resolution: WindowResolution::new(w, h).with_scale_factor_override(1.0),
            mode,
            decorations: false,
            resizable: false,
            ..default()
        })
        .id();
    let camera = commands
        .spawn((
            Name::new("projector camera"),
            Camera3d::default(),
            Camera {
                order: 20,
                clear_color: ClearColorConfig::Custom(Color::BLACK),
                ..default()
            },
            RenderTarget::Window(WindowRef::Entity(window)),
            Tonemapping::None,
            DebandDither::Disabled,
            Msaa::Off,
            RenderLayers::layer(PROJECTOR_LAYER),
            projection(&projector.def),
            pose(&projector.def),
        ))
        .id();
    let unlit = |base_color: Color, texture: Option<Handle<Image>>| StandardMaterial {
        base_color,
        base_color_texture: texture,
        unlit: true,
        cull_mode: None,
        ..default()
    };
    let handles = [
        materials.add(unlit(Color::WHITE, None)),
        materials.add(unlit(Color::BLACK, None)),
        materials.add(unlit(Color::WHITE, Some(images.add(grid_image(w, h))))),
    ];
    let quad = commands
        .spawn((
            Name::new("projector test pattern"),
            Mesh3d(meshes.add(Rectangle::new(1.0, 1.0))),
            MeshMaterial3d(handles[0].clone()),
            RenderLayers::layer(PROJECTOR_LAYER),
            Visibility::Hidden,
            Transform::IDENTITY,
        ))
        .id();
    commands.entity(camera).add_child(quad);
    output.window = Some(window);
    output.camera = Some(camera);
    output.quad = Some(quad);
    output.images = Some(handles);
}

fn projection(def: &ProjectorDef) -> Projection {
    Projection::from(PerspectiveProjection {
        fov: (def.fov_y_deg as f32).to_radians(),
        aspect_ratio: def.resolution.0 as f32 / def.resolution.1 as f32,
        near: 0.001,
        ..default()
    })
}

fn pose(def: &ProjectorDef) -> Transform {
    let [x, y, z] = def.position.map(|v| v as f32);
    let target = Vec3::from_array(def.look_at.map(|v| v as f32));
    let up = Vec3::from_array(def.up.map(|v| v as f32));
    Transform::from_xyz(x, y, z).looking_at(target, up)
}

/// What a projector camera's projection depends on: vertical field of view, resolution.
type Optics = (f64, (u32, u32));

fn follow_projector(
    output: Option<Res<ProjectorOutput>>,
    projectors: Query<&Projector>,
    mut cameras: Query<(&mut Transform, &mut Projection)>,
    mut projected_for: Local<Option<(Entity, Optics)>>,
) {
    let (Some(output), Some(projector)) = (output, projectors.iter().min_by_key(|p| p.order))
    else {
        return;
    };
    let Some(camera) = output.camera else {
        return;
    };
    if let Ok((mut transform, mut projection_component)) = cameras.get_mut(camera) {
        let wanted = pose(&projector.def);
        if *transform != wanted {
            *transform = wanted;
        }
        let optics = (projector.def.fov_y_deg, projector.def.resolution);
        if *projected_for != Some((camera, optics)) {
            *projection_component = projection(&projector.def);
            *projected_for = Some((camera, optics));
        }
    }
}

/// Puts the newest solution's image for the first projector on the quad's material.
fn update_image(
    output: Option<ResMut<ProjectorOutput>>,
    results: Res<SimResults>,
    mut images: ResMut<Assets<Image>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
) {
    let (Some(mut output), Some(simulation)) = (output, &results.simulation) else {
        return;
    };
    if output
        .image
        .as_ref()
        .is_some_and(|(_, shown)| Arc::ptr_eq(shown, simulation))
    {
        return;
    }
    let Some(composed) = simulation.delivery.images.first() else {
        return;
    };
    let (w, h) = composed.resolution;
    let data: Vec<u8> = composed
        .pixels
        .iter()
        .flat_map(|&[r, g, b]| [r, g, b, 255])
        .collect();
    let mut image = Image::new(
        Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
        TextureDimension::D2,
        data,
        TextureFormat::Rgba8UnormSrgb,
        RenderAssetUsages::default(),
    );
    // Pixel for pixel: no filtering between the projector's pixels.
    image.sampler = ImageSampler::nearest();
    let material = materials.add(StandardMaterial {
        base_color: Color::WHITE,
        base_color_texture: Some(images.add(image)),
        unlit: true,
        cull_mode: None,
        ..default()
    });
    output.image = Some((material, simulation.clone()));
}

fn show_pattern(
    output: Option<Res<ProjectorOutput>>,
    projectors: Query<&Projector>,
    mut quads: Query<(
        &mut Visibility,
        &mut Transform,
        &mut MeshMaterial3d<StandardMaterial>,
    )>,
) {
    let (Some(output), Some(projector)) = (output, projectors.iter().min_by_key(|p| p.order))
    else {
        return;
    };
    let (Some(quad), Some(materials)) = (output.quad, &output.images) else {
        return;
    };
    let Ok((mut visibility, mut transform, mut material)) = quads.get_mut(quad) else {
        return;
    };
    let wanted = if output.pattern == Pattern::Image && output.image.is_none() {
        Visibility::Hidden
    } else {
        Visibility::Visible
    };
    if *visibility != wanted {
        *visibility = wanted;
    }
    // A quad just in front of the lens that fills the frustum exactly.
    let distance = 0.01f32;
    let height = 2.0 * distance * ((projector.def.fov_y_deg as f32).to_radians() * 0.5).tan();
    let width = height * projector.def.resolution.0 as f32 / projector.def.resolution.1 as f32;
    let placed = Transform::from_xyz(0.0, 0.0, -distance).with_scale(Vec3::new(width, height, 1.0));
    if *transform != placed {
        *transform = placed;
    }
    let handle = match (output.pattern, &output.image) {
        (Pattern::Image, Some((image, _))) => image,
        (Pattern::White | Pattern::Image, _) => &materials[0],
        (Pattern::Black, _) => &materials[1],
        (Pattern::Grid, _) => &materials[2],
    };
    if material.0 != *handle {
        material.0 = handle.clone();
    }
}
