//! The hardware section: the serial link to the LED driver and the projector window.

use bevy::prelude::*;
use bevy_egui::egui;

use super::UiState;
use crate::hardware::link::{LinkConfig, ports};
use crate::hardware::plugin::Hardware;
use crate::hardware::projector_output::{Pattern, ProjectorOutputs};

/// Port selection, connect and disconnect, the link's counters, and what the projector
/// window shows.
pub fn hardware_section(
    ui: &mut egui::Ui,
    mut hardware: ResMut<Hardware>,
    outputs: Option<ResMut<ProjectorOutputs>>,
    state: &mut UiState,
) {
    let link = hardware.snapshot();
    if state.port.is_empty()
        && let Some(port) = &link.port
    {
        state.port = port.clone();
    }
    ui.horizontal(|ui| {
        ui.label("port");
        ui.text_edit_singleline(&mut state.port);
    });
    ui.horizontal(|ui| {
        if ui.button("list ports").clicked() {
            state.ports = ports();
            if state.ports.is_empty() {
                state.message = Some("no serial ports found".into());
            }
        }
        if ui.button("connect").clicked() && !state.port.is_empty() {
            hardware.connect(LinkConfig::new(state.port.clone()));
        }
        if ui.button("disconnect").clicked() {
            hardware.disconnect();
        }
    });
    for port in state.ports.clone() {
        if ui.selectable_label(state.port == port, &port).clicked() {
            state.port = port;
        }
    }
    let mut auto = hardware.auto_send;
    ui.checkbox(&mut auto, "send every new solution");
    hardware
        .reborrow()
        .map_unchanged(|h| &mut h.auto_send)
        .set_if_neq(auto);
    let stats = &link.stats;
    ui.label(match (&link.port, link.connected) {
        (Some(port), true) => format!("connected to {port}"),
        (Some(port), false) => format!("{port}: not connected, retrying every second"),
        (None, _) => "not connected".into(),
    });
    ui.label(format!(
        "{} frames sent, {} retries, {} NAKs, {} timeouts, {} failures",
        link.frames, stats.retries, stats.naks, stats.timeouts, stats.failures
    ));
    if let Some((sequence, when)) = stats.last_ack {
        ui.label(format!(
            "last ACK: frame {sequence}, {:.1} s ago",
            when.elapsed().as_secs_f32()
        ));
    }
    if let Some(error) = &stats.last_error {
        ui.colored_label(egui::Color32::from_rgb(255, 150, 90), error);
    }
    if let Some(mut outputs) = outputs {
        for index in 0..outputs.windows.len() {
            let window = &outputs.windows[index];
            let mut pattern = window.pattern;
            let label = match &window.projector {
                Some(name) => format!("{name} shows"),
                None => "projector shows".to_string(),
            };
            egui::ComboBox::from_label(label)
                .selected_text(pattern.label())
                .show_ui(ui, |ui| {
                    for p in Pattern::ALL {
                        ui.selectable_value(&mut pattern, p, p.label());
                    }
                });
            outputs
                .reborrow()
                .map_unchanged(|o| &mut o.windows[index].pattern)
                .set_if_neq(pattern);
        }
    }
}
