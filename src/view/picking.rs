//! Selecting and moving UV LEDs with the mouse: a click near an LED marker selects it, a
//! drag moves it over the surface it sits behind (the array becomes an explicit layout),
//! and the simulation re-runs when the button is released.

use bevy::prelude::*;
use bevy::window::PrimaryWindow;
use bevy_egui::input::EguiWantsInput;
use std::sync::Arc;

use crate::model::imaging::render::ScreenRaycaster;
use crate::scene::LedLayoutDef;
use crate::sim::{SimResults, UvLedArray};
use crate::simulate::Simulator;

use super::ViewSettings;
use super::cameras::{CameraMode, MainCamera};

/// Pixels within which a click picks an LED.
const PICK_RADIUS: f32 = 12.0;

/// The selected LED and the drag in progress.
#[derive(Resource, Default)]
pub struct LedPicker {
    caster: Option<(Arc<Simulator>, ScreenRaycaster)>,
    /// `(array order, LED index within the array)`.
    pub selected: Option<(usize, usize)>,
    /// Whether the selected LED is being dragged.
    pub dragging: bool,
    /// Where the drag would put it: surface coordinates `(s, t)` and the world position.
    pub drag_target: Option<((f64, f64), Vec3)>,
}

pub fn pick_leds(
    settings: Res<ViewSettings>,
    results: Res<SimResults>,
    mouse: Res<ButtonInput<MouseButton>>,
    egui: Res<EguiWantsInput>,
    window: Single<&Window, With<PrimaryWindow>>,
    camera: Query<(&Camera, &GlobalTransform), With<MainCamera>>,
    mut arrays: Query<&mut UvLedArray>,
    mut picker: ResMut<LedPicker>,
) {
    if !matches!(settings.camera, CameraMode::Orbit | CameraMode::Walk) {
        return;
    }
    let Some(simulator) = &results.simulator else {
        return;
    };
    if !picker
        .caster
        .as_ref()
        .is_some_and(|(s, _)| Arc::ptr_eq(s, simulator))
    {
        picker.caster = Some((
            simulator.clone(),
            ScreenRaycaster::new(&simulator.transport.installation.patches),
        ));
    }
    let (Some(cursor), Ok((camera, transform))) = (window.cursor_position(), camera.single())
    else {
        return;
    };
    let installation = &simulator.transport.installation;
    if mouse.just_pressed(MouseButton::Left) && !egui.wants_any_pointer_input() {
        let mut best: Option<((usize, usize), f32)> = None;
        for (a, array) in installation.led_arrays.iter().enumerate() {
            for (k, led) in array.leds.iter().enumerate() {
                let p = Vec3::from_array(led.position.as_vec3().to_array());
                if let Ok(screen) = camera.world_to_viewport(transform, p) {
                    let d = screen.distance(cursor);
                    if d < PICK_RADIUS && best.is_none_or(|(_, b)| d < b) {
                        best = Some(((a, k), d));
                    }
                }
            }
        }
        picker.selected = best.map(|(id, _)| id);
        picker.dragging = picker.selected.is_some();
        picker.drag_target = None;
    }
    if !picker.dragging {
        return;
    }
    let Some((array_order, led_index)) = picker.selected else {
        return;
    };
    if mouse.pressed(MouseButton::Left) {
        let Ok(ray) = camera.viewport_to_world(transform, cursor) else {
            return;
        };
        let to_model = |v: Vec3| glam::DVec3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z));
        let (caster_simulator, caster) = picker.caster.as_ref().expect("built above");
        let hit = caster.cast_ray(to_model(ray.origin), to_model(*ray.direction));
        let surface = installation.led_arrays[array_order].leds[led_index].surface;
        if let Some(hit) = hit
            && hit.surface as usize == surface
        {
            let grid = &caster_simulator.transport.installation.patches.surfaces[surface];
            let (lu, lv) = grid.surface.extent();
            let point = grid.surface.point(hit.u, hit.v).position;
            picker.drag_target = Some((
                (hit.u * lu, hit.v * lv),
                Vec3::from_array(point.as_vec3().to_array()),
            ));
        }
        return;
    }
    // Released: move the LED there.
    picker.dragging = false;
    let Some(((s, t), _)) = picker.drag_target.take() else {
        return;
    };
    let Some(mut array) = arrays.iter_mut().find(|a| a.order == array_order) else {
        return;
    };
    let mut positions: Vec<(f64, f64)> = installation.led_arrays[array_order]
        .leds
        .iter()
        .map(|l| l.coordinates)
        .collect();
    if let Some(p) = positions.get_mut(led_index) {
        *p = (s, t);
    }
    array.def.layout = LedLayoutDef::Explicit { positions };
}
