//! Small labelled editors the panels are made of.

use bevy_egui::egui;

/// A labelled drag value for a float in `range`.
pub fn drag(
    ui: &mut egui::Ui,
    label: &str,
    value: &mut f64,
    speed: f64,
    range: std::ops::RangeInclusive<f64>,
) {
    ui.horizontal(|ui| {
        ui.label(label);
        ui.add(egui::DragValue::new(value).speed(speed).range(range));
    });
}

/// A labelled drag value for a count in `range`.
pub fn drag_u32(
    ui: &mut egui::Ui,
    label: &str,
    value: &mut u32,
    range: std::ops::RangeInclusive<u32>,
) {
    ui.horizontal(|ui| {
        ui.label(label);
        ui.add(egui::DragValue::new(value).speed(1.0).range(range));
    });
}

/// A labelled row of three drag values (a point or three angles).
pub fn drag3(ui: &mut egui::Ui, label: &str, value: &mut [f64; 3], speed: f64) {
    ui.horizontal(|ui| {
        ui.label(label);
        for v in value.iter_mut() {
            ui.add(egui::DragValue::new(v).speed(speed));
        }
    });
}
