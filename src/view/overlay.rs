//! Gizmos: each projector's frustum (in its own colour, lens shift included), the UV LEDs behind the screens (brighter the harder
//! they are driven), and the viewer's pose.

use bevy::prelude::*;

use crate::scene::{ProjectionDef, ProjectorDef, ViewerDef};
use crate::sim::{Projector, UvLed, Viewer};

use super::ViewSettings;
use super::cameras::CameraMode;

fn v3(a: [f64; 3]) -> Vec3 {
    Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32)
}

/// The four corners of a pinhole's image at `distance` along its axis, the image centre
/// moved off the axis by `shift` (image widths right, heights up: a lens shift).
fn frustum_corners(
    position: Vec3,
    look_at: Vec3,
    up: Vec3,
    (fov_y, aspect): (f32, f32),
    shift: Vec2,
    distance: f32,
) -> [Vec3; 4] {
    let forward = (look_at - position).normalize_or_zero();
    let right = forward.cross(up).normalize_or_zero();
    let true_up = right.cross(forward);
    let half_h = distance * (0.5 * fov_y).tan();
    let half_w = half_h * aspect;
    let centre = position
        + forward * distance
        + right * (2.0 * half_w * shift.x)
        + true_up * (2.0 * half_h * shift.y);
    [
        centre - right * half_w - true_up * half_h,
        centre + right * half_w - true_up * half_h,
        centre + right * half_w + true_up * half_h,
        centre - right * half_w + true_up * half_h,
    ]
}

/// The colour projector `order` is drawn in: its frustum, its panel, its window title.
pub fn projector_colour(order: usize) -> Color {
    const PALETTE: [(f32, f32, f32); 8] = [
        (1.0, 0.85, 0.2),
        (0.2, 0.9, 0.4),
        (1.0, 0.4, 0.3),
        (0.4, 0.6, 1.0),
        (0.95, 0.45, 0.95),
        (0.3, 0.95, 0.95),
        (1.0, 0.6, 0.1),
        (0.75, 0.75, 0.75),
    ];
    let (r, g, b) = PALETTE[order % PALETTE.len()];
    Color::srgb(r, g, b)
}

fn draw_projector(gizmos: &mut Gizmos, def: &ProjectorDef, colour: Color) {
    let (position, look_at) = (v3(def.position), v3(def.look_at));
    let distance = (look_at - position).length();
    let aspect = def.resolution.0 as f32 / def.resolution.1.max(1) as f32;
    let fov_y = (def.vertical_fov_deg().unwrap_or(30.0) as f32).to_radians();
    let shift = Vec2::new(def.lens_shift[0] as f32, def.lens_shift[1] as f32);
    let corners = frustum_corners(
        position,
        look_at,
        v3(def.up),
        (fov_y, aspect),
        shift,
        distance,
    );
    for k in 0..4 {
        gizmos.line(position, corners[k], colour);
        gizmos.line(corners[k], corners[(k + 1) % 4], colour);
    }
    gizmos.sphere(position, 0.01 * distance, colour);
}

fn draw_viewer(gizmos: &mut Gizmos, def: &ViewerDef) {
    let (position, look_at) = (v3(def.position), v3(def.look_at));
    let distance = (look_at - position).length();
    let aspect = def.resolution.0 as f32 / def.resolution.1 as f32;
    let colour = Color::srgb(0.3, 0.8, 1.0);
    match def.projection {
        ProjectionDef::Perspective { fov_y_deg } => {
            let corners = frustum_corners(
                position,
                look_at,
                v3(def.up),
                ((fov_y_deg as f32).to_radians(), aspect),
                Vec2::ZERO,
                0.3 * distance,
            );
            for k in 0..4 {
                gizmos.line(position, corners[k], colour);
                gizmos.line(corners[k], corners[(k + 1) % 4], colour);
            }
        }
        ProjectionDef::Orthographic { height } => {
            // The viewing window at the eye and the axis to what it looks at.
            let forward = (look_at - position).normalize_or_zero();
            let right = forward.cross(v3(def.up)).normalize_or_zero();
            let up = right.cross(forward);
            let (hw, hh) = (0.5 * height as f32 * aspect, 0.5 * height as f32);
            let c = [
                position - right * hw - up * hh,
                position + right * hw - up * hh,
                position + right * hw + up * hh,
                position - right * hw + up * hh,
            ];
            for k in 0..4 {
                gizmos.line(c[k], c[(k + 1) % 4], colour);
            }
            gizmos.line(position, look_at, colour);
        }
    }
}

/// Draws the overlays every frame (gizmos are immediate).
pub fn draw_overlays(
    settings: Res<ViewSettings>,
    mut gizmos: Gizmos,
    projectors: Query<&Projector>,
    viewers: Query<&Viewer>,
    leds: Query<&UvLed>,
    picker: Res<super::LedPicker>,
    arrays: Query<(&crate::sim::UvLedArray, &Children)>,
    results: Res<crate::sim::SimResults>,
) {
    if !settings.overlays || matches!(settings.camera, CameraMode::Viewer) {
        return;
    }
    for projector in &projectors {
        draw_projector(
            &mut gizmos,
            &projector.def,
            projector_colour(projector.order),
        );
    }
    for viewer in &viewers {
        draw_viewer(&mut gizmos, &viewer.def);
    }
    let scale = projectors.iter().next().map_or(0.01, |p| {
        0.004 * (v3(p.def.look_at) - v3(p.def.position)).length()
    });
    if let Some((order, k)) = picker.selected
        && let Some((_, children)) = arrays.iter().find(|(a, _)| a.order == order)
        && let Some(led) = children.iter().filter_map(|c| leds.get(c).ok()).nth(k)
    {
        gizmos.sphere(
            Vec3::from_array(led.position),
            2.5 * scale,
            Color::srgb(1.0, 1.0, 1.0),
        );
        if let Some((_, target)) = picker.drag_target {
            gizmos.line(Vec3::from_array(led.position), target, Color::WHITE);
            gizmos.sphere(target, 2.0 * scale, Color::srgb(1.0, 0.4, 1.0));
        }
    }
    // Each LED's spread: a circle of one standard deviation on the surface it lights.
    if let Some(simulator) = &results.simulator {
        for array in &simulator.transport.installation.led_arrays {
            let crate::model::devices::LedSpread::Gaussian { sigma } = array.spread else {
                continue;
            };
            for led in &array.leds {
                let centre = Vec3::from_array(led.foot.as_vec3().to_array());
                let normal = Vec3::from_array(led.axis.as_vec3().to_array());
                let rotation = Quat::from_rotation_arc(Vec3::Z, normal.normalize_or(Vec3::Z));
                gizmos
                    .circle(
                        Isometry3d::new(centre + 1e-4 * normal, rotation),
                        sigma as f32,
                        Color::srgba(0.6, 0.3, 1.0, 0.35),
                    )
                    .resolution(24);
            }
        }
    }
    for led in &leds {
        let glow = 0.25 + 0.75 * led.value.clamp(0.0, 1.0);
        gizmos
            .sphere(
                Vec3::from_array(led.position),
                scale,
                Color::srgb(0.55 * glow, 0.2 * glow, glow),
            )
            .resolution(8);
    }
}
