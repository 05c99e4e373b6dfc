//! Cameras: the scene's viewer pose (what the target is defined for), orbit around the
//! installation, a free-fly walk-through, and a three-way comparison of the methods.

use bevy::camera::visibility::RenderLayers;
use bevy::camera::{CameraOutputMode, ScalingMode, Viewport};
use bevy::core_pipeline::tonemapping::{DebandDither, Tonemapping};
use bevy::input::mouse::{AccumulatedMouseMotion, AccumulatedMouseScroll};
use bevy::prelude::*;
use bevy::render::render_resource::BlendState;
use bevy::window::PrimaryWindow;
use bevy_egui::input::EguiWantsInput;
use bevy_egui::{EguiGlobalSettings, PrimaryEguiContext};

use crate::scene::{ProjectionDef, ViewerDef};
use crate::sim::{SimResults, Viewer};

use super::ViewSettings;

/// Which camera shows the scene.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum CameraMode {
    /// The scene's viewer pose and projection: framed exactly as `perceived.png`.
    Viewer,
    /// Orbit around the installation (drag to turn, scroll to zoom).
    #[default]
    Orbit,
    /// Free-fly walk-through (WASD, Q/E down/up, drag to look, scroll for speed).
    Walk,
    /// Direct, projection only and proposed side by side from the viewer pose.
    Compare,
}

impl CameraMode {
    /// Every mode, in menu order.
    pub const ALL: [CameraMode; 4] = [
        CameraMode::Viewer,
        CameraMode::Orbit,
        CameraMode::Walk,
        CameraMode::Compare,
    ];

    /// Menu label.
    pub fn label(self) -> &'static str {
        match self {
            CameraMode::Viewer => "viewer pose",
            CameraMode::Orbit => "orbit",
            CameraMode::Walk => "walk-through",
            CameraMode::Compare => "compare methods",
        }
    }
}

/// Pixels left free for the side panel in the comparison view.
pub const COMPARE_PANEL_WIDTH: u32 = 340;

/// The camera showing the installation in every mode but the comparison.
#[derive(Component)]
pub struct MainCamera;

/// One column of the comparison view.
#[derive(Component)]
pub struct CompareCamera(pub usize);

/// Orbit and walk state.
#[derive(Resource, Clone, Debug)]
pub struct CameraRig {
    /// Point orbited.
    pub focus: Vec3,
    /// Orbit distance.
    pub distance: f32,
    /// Orbit yaw, radians.
    pub yaw: f32,
    /// Orbit pitch, radians.
    pub pitch: f32,
    /// Walk position.
    pub position: Vec3,
    /// Walk yaw.
    pub walk_yaw: f32,
    /// Walk pitch.
    pub walk_pitch: f32,
    /// The scene the rig was fitted to.
    fitted: Option<String>,
}

impl Default for CameraRig {
    fn default() -> Self {
        Self {
            focus: Vec3::ZERO,
            distance: 1.0,
            yaw: 0.4,
            pitch: 0.25,
            position: Vec3::new(0.0, 0.0, 1.0),
            walk_yaw: 0.0,
            walk_pitch: 0.0,
            fitted: None,
        }
    }
}

fn base_camera(order: isize, active: bool) -> impl Bundle {
    (
        Camera3d::default(),
        Camera {
            order,
            is_active: active,
            ..default()
        },
        Tonemapping::None,
        DebandDither::Disabled,
        Msaa::Off,
    )
}

/// Spawns the main camera, the comparison cameras and the UI overlay camera.
pub fn spawn_cameras(mut commands: Commands, mut egui: ResMut<EguiGlobalSettings>) {
    egui.auto_create_primary_context = false;
    commands.spawn((
        Name::new("main camera"),
        base_camera(0, true),
        MainCamera,
        Transform::from_xyz(0.0, 0.0, 1.0),
    ));
    for slot in 0..3 {
        let mut camera = Camera {
            order: 1 + slot as isize,
            is_active: false,
            ..default()
        };
        if slot > 0 {
            camera.output_mode = CameraOutputMode::Write {
                blend_state: Some(BlendState::ALPHA_BLENDING),
                clear_color: ClearColorConfig::None,
            };
            camera.clear_color = ClearColorConfig::Custom(Color::NONE);
        }
        commands.spawn((
            Name::new(format!("comparison camera {slot}")),
            Camera3d::default(),
            camera,
            Tonemapping::None,
            DebandDither::Disabled,
            Msaa::Off,
            RenderLayers::layer(slot + 1),
            CompareCamera(slot),
        ));
    }
    commands.spawn((
        Name::new("UI camera"),
        PrimaryEguiContext,
        Camera3d::default(),
        Camera {
            order: 10,
            output_mode: CameraOutputMode::Write {
                blend_state: Some(BlendState::ALPHA_BLENDING),
                clear_color: ClearColorConfig::None,
            },
            clear_color: ClearColorConfig::Custom(Color::NONE),
            ..default()
        },
        Tonemapping::None,
        RenderLayers::none(),
    ));
}

fn viewer_projection(def: &ViewerDef) -> Projection {
    match def.projection {
        ProjectionDef::Orthographic { height } => Projection::from(OrthographicProjection {
            scaling_mode: ScalingMode::FixedVertical {
                viewport_height: height as f32,
            },
            ..OrthographicProjection::default_3d()
        }),
        ProjectionDef::Perspective { fov_y_deg } => Projection::from(PerspectiveProjection {
            fov: (fov_y_deg as f32).to_radians(),
            near: 0.001,
            ..default()
        }),
    }
}

fn viewer_transform(def: &ViewerDef) -> Transform {
    let [x, y, z] = def.position.map(|v| v as f32);
    let target = Vec3::from_array(def.look_at.map(|v| v as f32));
    let up = Vec3::from_array(def.up.map(|v| v as f32));
    Transform::from_xyz(x, y, z).looking_at(target, up)
}

/// Switches cameras on and off, sets their viewports and projections.
pub fn apply_camera_mode(
    settings: Res<ViewSettings>,
    window: Single<&Window, With<PrimaryWindow>>,
    viewers: Query<&Viewer>,
    mut main: Query<(&mut Camera, &mut Projection), (With<MainCamera>, Without<CompareCamera>)>,
    mut compare: Query<(&mut Camera, &mut Projection, &CompareCamera), Without<MainCamera>>,
    mut projected_for: Local<Option<(CameraMode, Option<ProjectionDef>)>>,
) {
    let compare_mode = settings.camera == CameraMode::Compare;
    let viewer = viewers.iter().next();
    // Projections depend only on the mode and the viewer's projection.
    let key = (settings.camera, viewer.map(|v| v.def.projection.clone()));
    let reproject = projected_for.as_ref() != Some(&key);
    *projected_for = Some(key);
    if let Ok((mut camera, mut projection)) = main.single_mut() {
        camera.is_active = !compare_mode;
        let wanted = match (settings.camera, viewer) {
            (CameraMode::Viewer, Some(v)) => viewer_projection(&v.def),
            _ => Projection::from(PerspectiveProjection {
                fov: 60f32.to_radians(),
                near: 0.001,
                ..default()
            }),
        };
        if reproject {
            *projection = wanted;
        }
    }
    let size = UVec2::new(window.physical_width(), window.physical_height());
    let aspect = viewer.map_or(1.0, |v| {
        v.def.resolution.0 as f32 / v.def.resolution.1 as f32
    });
    for (mut camera, mut projection, slot) in &mut compare {
        camera.is_active = compare_mode;
        if !compare_mode || size.x < 3 || size.y == 0 {
            continue;
        }
        // Three columns right of the panel, each with the viewer's aspect ratio.
        let left = if settings.hide_ui {
            0
        } else {
            COMPARE_PANEL_WIDTH.min(size.x / 2)
        };
        let width = ((size.x - left) / 3).max(1);
        let height = ((width as f32 / aspect) as u32).clamp(1, size.y);
        let width = ((height as f32 * aspect) as u32).clamp(1, width);
        let viewport = Viewport {
            physical_position: UVec2::new(left + width * slot.0 as u32, (size.y - height) / 2),
            physical_size: UVec2::new(width, height),
            ..default()
        };
        if camera
            .viewport
            .as_ref()
            .map(|v| (v.physical_position, v.physical_size))
            != Some((viewport.physical_position, viewport.physical_size))
        {
            camera.viewport = Some(viewport);
        }
        if let Some(v) = viewer
            && reproject
        {
            *projection = viewer_projection(&v.def);
        }
    }
}

/// Where the walk-through starts instead of the viewer's pose (`view --walk-from
/// X,Y,Z --walk-to X,Y,Z`, metres in scene coordinates).
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct WalkStart {
    /// The eye.
    pub from: Vec3,
    /// A point it looks at.
    pub to: Vec3,
}

/// Puts the viewer-pose cameras where the scene's viewer is, and fits the orbit and walk
/// rigs to a newly loaded installation (the walk at [`WalkStart`] when given).
pub fn frame_viewer(
    settings: Res<ViewSettings>,
    viewers: Query<&Viewer>,
    results: Res<SimResults>,
    walk_start: Option<Res<WalkStart>>,
    mut rig: ResMut<CameraRig>,
    mut cameras: Query<&mut Transform, Or<(With<MainCamera>, With<CompareCamera>)>>,
) {
    let Some(viewer) = viewers.iter().next() else {
        return;
    };
    if let Some(simulator) = &results.simulator {
        let name = simulator.transport.installation.name.clone();
        if rig.fitted.as_ref() != Some(&name) {
            let patches = &simulator.transport.installation.patches;
            let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
            for c in &patches.centres {
                let p = Vec3::from_array(c.as_vec3().to_array());
                lo = lo.min(p);
                hi = hi.max(p);
            }
            rig.focus = 0.5 * (lo + hi);
            rig.distance = 2.0 * (hi - lo).length().max(1e-3);
            let eye = match walk_start.as_deref() {
                Some(start) => {
                    Transform::from_translation(start.from).looking_at(start.to, Vec3::Y)
                }
                None => viewer_transform(&viewer.def),
            };
            rig.position = eye.translation;
            let forward = eye.forward();
            rig.walk_yaw = (-forward.x).atan2(-forward.z);
            rig.walk_pitch = forward.y.asin();
            rig.fitted = Some(name);
        }
    }
    if matches!(settings.camera, CameraMode::Viewer | CameraMode::Compare) {
        let viewer_pose = viewer_transform(&viewer.def);
        for mut transform in &mut cameras {
            *transform = viewer_pose;
        }
    }
}

/// Free-fly walk-through.
pub fn walk(
    mut settings: ResMut<ViewSettings>,
    time: Res<Time>,
    keys: Res<ButtonInput<KeyCode>>,
    mouse: Res<ButtonInput<MouseButton>>,
    motion: Res<AccumulatedMouseMotion>,
    scroll: Res<AccumulatedMouseScroll>,
    egui: Res<EguiWantsInput>,
    picker: Res<super::LedPicker>,
    mut rig: ResMut<CameraRig>,
    mut camera: Query<&mut Transform, With<MainCamera>>,
) {
    if settings.camera != CameraMode::Walk {
        return;
    }
    if !egui.wants_any_pointer_input() && !picker.dragging {
        if mouse.pressed(MouseButton::Left) || mouse.pressed(MouseButton::Right) {
            rig.walk_yaw -= 0.004 * motion.delta.x;
            rig.walk_pitch = (rig.walk_pitch - 0.004 * motion.delta.y).clamp(-1.5, 1.5);
        }
        if scroll.delta.y != 0.0 {
            settings.walk_speed =
                (settings.walk_speed * 1.15f32.powf(scroll.delta.y)).clamp(0.01, 20.0);
        }
    }
    let rotation = Quat::from_euler(EulerRot::YXZ, rig.walk_yaw, rig.walk_pitch, 0.0);
    if !egui.wants_any_keyboard_input() {
        let mut step = Vec3::ZERO;
        for (key, direction) in [
            (KeyCode::KeyW, Vec3::NEG_Z),
            (KeyCode::KeyS, Vec3::Z),
            (KeyCode::KeyA, Vec3::NEG_X),
            (KeyCode::KeyD, Vec3::X),
        ] {
            if keys.pressed(key) {
                step += rotation * direction;
            }
        }
        if keys.pressed(KeyCode::KeyE) {
            step += Vec3::Y;
        }
        if keys.pressed(KeyCode::KeyQ) {
            step -= Vec3::Y;
        }
        let boost = if keys.pressed(KeyCode::ShiftLeft) {
            4.0
        } else {
            1.0
        };
        rig.position += step.normalize_or_zero() * settings.walk_speed * boost * time.delta_secs();
    }
    if let Ok(mut transform) = camera.single_mut() {
        *transform = Transform::from_translation(rig.position).with_rotation(rotation);
    }
}

/// Orbit around the installation.
pub fn orbit(
    settings: Res<ViewSettings>,
    mouse: Res<ButtonInput<MouseButton>>,
    motion: Res<AccumulatedMouseMotion>,
    scroll: Res<AccumulatedMouseScroll>,
    egui: Res<EguiWantsInput>,
    picker: Res<super::LedPicker>,
    mut rig: ResMut<CameraRig>,
    mut camera: Query<&mut Transform, With<MainCamera>>,
) {
    if settings.camera != CameraMode::Orbit {
        return;
    }
    if !egui.wants_any_pointer_input() && !picker.dragging {
        if mouse.pressed(MouseButton::Left) || mouse.pressed(MouseButton::Right) {
            rig.yaw -= 0.005 * motion.delta.x;
            rig.pitch = (rig.pitch + 0.005 * motion.delta.y).clamp(-1.5, 1.5);
        }
        if scroll.delta.y != 0.0 {
            rig.distance = (rig.distance * 0.9f32.powf(scroll.delta.y)).max(1e-3);
        }
    }
    let offset = Quat::from_euler(EulerRot::YXZ, rig.yaw, -rig.pitch, 0.0)
        * Vec3::new(0.0, 0.0, rig.distance);
    if let Ok(mut transform) = camera.single_mut() {
        *transform = Transform::from_translation(rig.focus + offset).looking_at(rig.focus, Vec3::Y);
    }
}
