//! The projector outputs: one window per projector asked for (borderless, full screen on a
//! chosen monitor, or windowed at the projector's resolution), each showing exactly the
//! image composed for its projector (`projector_NAME.png`, pixel for pixel: a quad filling
//! the window's camera frustum with the image as its nearest-sampled texture, on a render
//! layer of its own). Test patterns (white, black, a grid) replace it for alignment.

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

/// Render layer of the first projector window's quad (the next windows use the layers
/// after it).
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

/// Which projector a window shows, and where: `NAME=PLACEMENT`, or `PLACEMENT` alone for
/// the scene's first projector.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WindowRequest {
    /// The projector's name (`None`: the first one).
    pub projector: Option<String>,
    /// Placement of its window.
    pub placement: Placement,
}

/// One projector window's settings and entities.
#[derive(Clone, Debug)]
pub struct ProjectorWindow {
    /// The projector it shows (`None`: the first one).
    pub projector: Option<String>,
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
    /// With a movie on the timeline: the frame whose image the window shows.
    movie_frame: Option<usize>,
}

impl ProjectorWindow {
    /// Settings for a window to be opened.
    pub fn new(request: WindowRequest) -> Self {
        Self {
            projector: request.projector,
            placement: request.placement,
            pattern: Pattern::Image,
            window: None,
            camera: None,
            quad: None,
            images: None,
            image: None,
            movie_frame: None,
        }
    }

    /// The projector this window shows, among the scene's.
    fn shows<'a>(&self, projectors: &'a Query<&Projector>) -> Option<&'a Projector> {
        match &self.projector {
            Some(name) => projectors.iter().find(|p| &p.def.name == name),
            None => projectors.iter().min_by_key(|p| p.order),
        }
    }
}

/// The projector windows.
#[derive(Resource, Clone, Debug, Default)]
pub struct ProjectorOutputs {
    /// One per projector asked for, in the order asked.
    pub windows: Vec<ProjectorWindow>,
}

impl ProjectorOutputs {
    /// Windows to be opened.
    pub fn new(requests: impl IntoIterator<Item = WindowRequest>) -> Self {
        Self {
            windows: requests.into_iter().map(ProjectorWindow::new).collect(),
        }
    }
}

/// Adds the projector windows when a [`ProjectorOutputs`] resource is present.
pub struct ProjectorOutputPlugin;

impl Plugin for ProjectorOutputPlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(
            Update,
            (
                open_windows,
                follow_projectors,
                update_images,
                show_patterns,
            )
                .chain(),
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

fn open_windows(
    mut commands: Commands,
    outputs: Option<ResMut<ProjectorOutputs>>,
    projectors: Query<&Projector>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    mut images: ResMut<Assets<Image>>,
) {
    let Some(mut outputs) = outputs else {
        return;
    };
    for (index, output) in outputs.windows.iter_mut().enumerate() {
        if output.window.is_some() {
            continue;
        }
        let Some(projector) = output.shows(&projectors) else {
            continue;
        };
        let (w, h) = projector.def.resolution;
        let mode = match output.placement {
            Placement::Fullscreen(monitor) => {
                WindowMode::BorderlessFullscreen(MonitorSelection::Index(monitor))
            }
            Placement::Windowed => WindowMode::Windowed,
        };
        let layer = RenderLayers::layer(PROJECTOR_LAYER + index);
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
                Name::new(format!("projector camera {}", projector.def.name)),
                Camera3d::default(),
                Camera {
                    order: 20 + index as isize,
                    clear_color: ClearColorConfig::Custom(Color::BLACK),
                    ..default()
                },
                RenderTarget::Window(WindowRef::Entity(window)),
                Tonemapping::None,
                DebandDither::Disabled,
                Msaa::Off,
                layer.clone(),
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
                Name::new(format!("projector test pattern {}", projector.def.name)),
                Mesh3d(meshes.add(Rectangle::new(1.0, 1.0))),
                MeshMaterial3d(handles[0].clone()),
                layer,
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
}

fn projection(def: &ProjectorDef) -> Projection {
    Projection::from(PerspectiveProjection {
        fov: (def.vertical_fov_deg().unwrap_or(30.0) as f32).to_radians(),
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
type Optics = (Option<f64>, (u32, u32));

fn follow_projectors(
    outputs: Option<Res<ProjectorOutputs>>,
    projectors: Query<&Projector>,
    mut cameras: Query<(&mut Transform, &mut Projection)>,
    mut projected_for: Local<Vec<(Entity, Optics)>>,
) {
    let Some(outputs) = outputs else {
        return;
    };
    for output in &outputs.windows {
        let (Some(projector), Some(camera)) = (output.shows(&projectors), output.camera) else {
            continue;
        };
        let Ok((mut transform, mut projection_component)) = cameras.get_mut(camera) else {
            continue;
        };
        let wanted = pose(&projector.def);
        if *transform != wanted {
            *transform = wanted;
        }
        let optics = (projector.def.vertical_fov_deg(), projector.def.resolution);
        if !projected_for.contains(&(camera, optics)) {
            *projection_component = projection(&projector.def);
            projected_for.retain(|(c, _)| *c != camera);
            projected_for.push((camera, optics));
        }
    }
}

/// Puts the newest solution's image of each window's projector on its quad's material,
/// or, with a movie on the timeline, the image of the frame shown (read from the movie's
/// `projector[_NAME]/` folder).
pub(crate) fn update_images(
    outputs: Option<ResMut<ProjectorOutputs>>,
    projectors: Query<&Projector>,
    results: Res<SimResults>,
    timeline: Option<Res<crate::sim::timeline::MovieTimeline>>,
    mut images: ResMut<Assets<Image>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
) {
    let (Some(mut outputs), Some(simulation)) = (outputs, &results.simulation) else {
        return;
    };
    if let Some(timeline) = timeline {
        let frame = timeline.frame();
        let count = projectors.iter().count();
        for output in &mut outputs.windows {
            if output.movie_frame == Some(frame) {
                continue;
            }
            let Some(projector) = output.shows(&projectors) else {
                continue;
            };
            let path = crate::sim::timeline::projector_frame_file(
                &timeline,
                &projector.def.name,
                count,
                frame,
            );
            match read_projector_frame(&path) {
                Ok(decoded) => {
                    let rgb = decoded.to_rgb8();
                    let (w, h) = rgb.dimensions();
                    let pixels: Vec<[u8; 3]> = rgb.pixels().map(|p| p.0).collect();
                    let material = projector_material(&mut images, &mut materials, (w, h), &pixels);
                    output.image = Some((material, simulation.clone()));
                }
                Err(error) => warn!("{}: {error}", path.display()),
            }
            output.movie_frame = Some(frame);
        }
        return;
    }
    for output in &mut outputs.windows {
        if output
            .image
            .as_ref()
            .is_some_and(|(_, shown)| Arc::ptr_eq(shown, simulation))
        {
            continue;
        }
        // Images are in scene order, the order the projectors' entities carry.
        let Some(composed) = output
            .shows(&projectors)
            .and_then(|p| simulation.delivery.images.get(p.order))
        else {
            continue;
        };
        let material = projector_material(
            &mut images,
            &mut materials,
            composed.resolution,
            &composed.pixels,
        );
        output.image = Some((material, simulation.clone()));
    }
}

/// An unlit, nearest-sampled material showing an 8-bit projector image.
fn projector_material(
    images: &mut Assets<Image>,
    materials: &mut Assets<StandardMaterial>,
    (w, h): (u32, u32),
    pixels: &[[u8; 3]],
) -> Handle<StandardMaterial> {
    {
        let data: Vec<u8> = pixels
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
        materials.add(StandardMaterial {
            base_color: Color::WHITE,
            base_color_texture: Some(images.add(image)),
            unlit: true,
            cull_mode: None,
            ..default()
        })
    }
}

fn show_patterns(
    outputs: Option<Res<ProjectorOutputs>>,
    projectors: Query<&Projector>,
    mut quads: Query<(
        &mut Visibility,
        &mut Transform,
        &mut MeshMaterial3d<StandardMaterial>,
    )>,
) {
    let Some(outputs) = outputs else {
        return;
    };
    for output in &outputs.windows {
        let Some(projector) = output.shows(&projectors) else {
            continue;
        };
        let (Some(quad), Some(materials)) = (output.quad, &output.images) else {
            continue;
        };
        let Ok((mut visibility, mut transform, mut material)) = quads.get_mut(quad) else {
            continue;
        };
        let wanted = if output.pattern == Pattern::Image && output.image.is_none() {
            Visibility::Hidden
        } else {
            Visibility::Visible
        };
        if *visibility != wanted {
            *visibility = wanted;
        }
        // A quad just in front of the lens that fills the camera's frustum exactly (the
        // camera's own, symmetric: the lens shift does not change what the window shows).
        let distance = 0.01f32;
        let fov_y = projector.def.vertical_fov_deg().unwrap_or(30.0) as f32;
        let height = 2.0 * distance * (fov_y.to_radians() * 0.5).tan();
        let width = height * projector.def.resolution.0 as f32 / projector.def.resolution.1 as f32;
        let placed =
            Transform::from_xyz(0.0, 0.0, -distance).with_scale(Vec3::new(width, height, 1.0));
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
}

/// A projector frame of a movie's timeline, decoded within the largest image's limits (the
/// folder's files may have been replaced since the movie wrote them).
fn read_projector_frame(path: &std::path::Path) -> image::ImageResult<image::DynamicImage> {
    let mut reader = image::ImageReader::open(path)?.with_guessed_format()?;
    reader.limits(crate::input::image_limits(crate::input::MAX_IMAGE_BYTES));
    reader.decode()
}
