//! The sections of the devices: projectors, the photochromic coating, the UV LED arrays.

use bevy::prelude::*;
use bevy_egui::egui;

use super::widgets::{drag, drag_u32, drag3};
use crate::scene::{LedLayoutDef, LedSpreadDef};
use crate::sim::{Projector, SceneSettings, UvLedArray};

/// Pose, optics and response of every projector.
pub fn projector_section(ui: &mut egui::Ui, projectors: &mut Query<&mut Projector>) {
    for mut projector in projectors.iter_mut() {
        let mut edited = projector.clone();
        let def = &mut edited.def;
        ui.label(format!("projector {}", def.name));
        drag3(ui, "position", &mut def.position, 0.001);
        drag3(ui, "look at", &mut def.look_at, 0.001);
        if let Some(fov) = def.fov_y_deg.as_mut() {
            drag(ui, "vertical FOV deg", fov, 0.1, 1.0..=170.0);
        } else if let Some(throw_ratio) = def.throw_ratio.as_mut() {
            drag(ui, "throw ratio", throw_ratio, 0.005, 0.05..=20.0);
        }
        drag(
            ui,
            "lens shift right",
            &mut def.lens_shift[0],
            0.005,
            -1.0..=1.0,
        );
        drag(
            ui,
            "lens shift up",
            &mut def.lens_shift[1],
            0.005,
            -1.0..=1.0,
        );
        drag(ui, "gamma", &mut def.gamma, 0.01, 0.1..=5.0);
        drag(ui, "black level", &mut def.black_level, 0.0005, 0.0..=0.5);
        if let Some(power) = def.power.as_mut() {
            drag(ui, "power W/sr", power, 0.01, 0.0001..=1e6);
        } else if let Some(lumens) = def.lumens.as_mut() {
            drag(ui, "ANSI lumens", lumens, 10.0, 1.0..=1e6);
        }
        projector.set_if_neq(edited);
    }
}

/// Contrast and sensitivity of the coating.
pub fn coating_section(ui: &mut egui::Ui, mut settings: Mut<SceneSettings>) {
    let mut material = settings.material.clone();
    let mut contrast = material.r_max[1] / material.r_min[1];
    drag(
        ui,
        "contrast r_max / r_min",
        &mut contrast,
        0.05,
        1.0..=100.0,
    );
    for c in 0..3 {
        material.r_min[c] = material.r_max[c] / contrast;
    }
    drag(
        ui,
        "sensitivity",
        &mut material.sensitivity,
        0.05,
        0.0..=1000.0,
    );
    settings
        .reborrow()
        .map_unchanged(|s| &mut s.material)
        .set_if_neq(material);
}

/// Layout, spread and depth of every LED array.
pub fn led_section(ui: &mut egui::Ui, arrays: &mut Query<&mut UvLedArray>) {
    for mut array in arrays.iter_mut() {
        let mut edited = array.clone();
        let def = &mut edited.def;
        ui.label(format!("behind {}", def.surface));
        if let LedLayoutDef::Honeycomb {
            pitch,
            columns,
            rows,
            offset,
        } = &mut def.layout
        {
            drag(ui, "pitch m", pitch, 0.0005, 0.0005..=10.0);
            drag_u32(ui, "columns", columns, 1..=200);
            drag_u32(ui, "rows", rows, 1..=200);
            ui.horizontal(|ui| {
                ui.label("offset m");
                ui.add(egui::DragValue::new(&mut offset.0).speed(0.0005));
                ui.add(egui::DragValue::new(&mut offset.1).speed(0.0005));
            });
        }
        match &mut def.spread {
            LedSpreadDef::Gaussian { sigma } => {
                drag(ui, "spread sigma m", sigma, 0.0002, 0.0001..=10.0)
            }
            LedSpreadDef::PointSource { exponent } => {
                drag(ui, "angular exponent", exponent, 0.05, 0.0..=50.0)
            }
        }
        drag(ui, "depth m", &mut def.depth, 0.0005, 0.0001..=10.0);
        array.set_if_neq(edited);
    }
}
