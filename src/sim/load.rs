//! Loading a scene file into entities, and assembling the entities back into a validated
//! scene when any of them changed.

use bevy::prelude::*;

use super::{LoadScene, Projector, SceneSettings, Screen, SimStatus, UvLedArray, Viewer};
use crate::scene::SceneFile;

pub(super) fn load_scene(
    mut commands: Commands,
    mut loads: MessageReader<LoadScene>,
    old: Query<
        Entity,
        Or<(
            With<Screen>,
            With<Projector>,
            With<UvLedArray>,
            With<Viewer>,
        )>,
    >,
) {
    let Some(load) = loads.read().last() else {
        return;
    };
    for entity in &old {
        commands.entity(entity).despawn();
    }
    let scene = &load.scene;
    for (order, def) in scene.screens.iter().enumerate() {
        commands.spawn((
            Name::new(def.name.clone()),
            Screen {
                order,
                def: def.clone(),
            },
        ));
    }
    for (order, def) in scene.projectors.iter().enumerate() {
        commands.spawn((
            Name::new(def.name.clone()),
            Projector {
                order,
                def: def.clone(),
            },
        ));
    }
    for (order, def) in scene.leds.iter().enumerate() {
        commands.spawn((
            Name::new(format!("LEDs behind {}", def.surface)),
            UvLedArray {
                order,
                def: def.clone(),
            },
        ));
    }
    commands.spawn((
        Name::new("viewer"),
        Viewer {
            def: scene.viewer.clone(),
        },
    ));
    commands.insert_resource(SceneSettings {
        name: scene.name.clone(),
        description: scene.description.clone(),
        origin: load.origin.clone(),
        material: scene.material.clone(),
        occluders: scene.occluders.clone(),
        solver: scene.solver.clone(),
        white_scale: scene.white_scale,
        blend: scene.blend,
    });
}

pub(super) fn assemble_scene(
    settings: Option<Res<SceneSettings>>,
    screens: Query<Ref<Screen>>,
    projectors: Query<Ref<Projector>>,
    leds: Query<Ref<UvLedArray>>,
    viewers: Query<Ref<Viewer>>,
    mut removed_screens: RemovedComponents<Screen>,
    mut removed_projectors: RemovedComponents<Projector>,
    mut removed_leds: RemovedComponents<UvLedArray>,
    mut status: ResMut<SimStatus>,
) {
    let Some(settings) = settings else {
        return;
    };
    let removed = removed_screens.read().count()
        + removed_projectors.read().count()
        + removed_leds.read().count()
        > 0;
    let changed = settings.is_changed()
        || removed
        || screens.iter().any(|s| s.is_changed())
        || projectors.iter().any(|p| p.is_changed())
        || leds.iter().any(|l| l.is_changed())
        || viewers.iter().any(|v| v.is_changed());
    if !changed {
        return;
    }
    let Some(viewer) = viewers.iter().next() else {
        return;
    };
    let mut screens: Vec<&Screen> = screens.iter().map(|s| s.into_inner()).collect();
    screens.sort_by_key(|s| s.order);
    let mut projectors: Vec<&Projector> = projectors.iter().map(|p| p.into_inner()).collect();
    projectors.sort_by_key(|p| p.order);
    let mut leds: Vec<&UvLedArray> = leds.iter().map(|l| l.into_inner()).collect();
    leds.sort_by_key(|l| l.order);
    let scene = SceneFile {
        name: settings.name.clone(),
        description: settings.description.clone(),
        screens: screens.iter().map(|s| s.def.clone()).collect(),
        projectors: projectors.iter().map(|p| p.def.clone()).collect(),
        viewer: viewer.def.clone(),
        material: settings.material.clone(),
        leds: leds.iter().map(|l| l.def.clone()).collect(),
        occluders: settings.occluders.clone(),
        solver: settings.solver.clone(),
        white_scale: settings.white_scale,
        blend: settings.blend,
    };
    // Validation is cheap next to the work it guards (patches, gains, LED layouts).
    match scene.build(&settings.origin) {
        Ok(installation) => {
            // Logged once per change of the list, not on every edit that keeps it.
            if installation.warnings != status.warnings {
                for warning in &installation.warnings {
                    warn!("{}: {warning}", settings.origin);
                }
                status.warnings = installation.warnings;
            }
            status.scene = Some(scene);
            status.origin.clone_from(&settings.origin);
            status.error = None;
        }
        Err(error) => {
            status.error = Some(error.to_string());
            // They were the last valid scene's.
            status.warnings.clear();
        }
    }
}
