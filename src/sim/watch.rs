//! Hot reload: the scene file on disk is checked twice a second; when it changed and parses,
//! it replaces the scene (a [`LoadScene`]); when it does not parse, the error is shown and
//! what was there stays.

use bevy::prelude::*;
use std::path::PathBuf;
use std::time::SystemTime;

use super::{LoadScene, SimStatus};

/// The scene file in use, watched for changes on disk.
#[derive(Resource, Clone, Debug, Default)]
pub struct SceneFileWatch {
    /// The file (`None` for the embedded default).
    pub path: Option<PathBuf>,
    /// Its modification time when last loaded.
    pub modified: Option<SystemTime>,
    /// Seconds since the last check.
    pub since_check: f32,
    /// `--operator`: applied to every version of the file.
    pub operator: Option<crate::scene::OperatorKind>,
}

impl SceneFileWatch {
    /// Watches `path`, taking its current version as loaded.
    pub fn new(path: PathBuf) -> Self {
        Self {
            modified: std::fs::metadata(&path).and_then(|m| m.modified()).ok(),
            path: Some(path),
            since_check: 0.0,
            operator: None,
        }
    }
}

pub(super) fn watch_scene_file(
    time: Res<Time<Real>>,
    mut watch: ResMut<SceneFileWatch>,
    mut loads: MessageWriter<LoadScene>,
    mut status: ResMut<SimStatus>,
) {
    watch.since_check += time.delta_secs();
    if watch.since_check < 0.5 {
        return;
    }
    watch.since_check = 0.0;
    let Some(path) = watch.path.clone() else {
        return;
    };
    let Ok(modified) = std::fs::metadata(&path).and_then(|m| m.modified()) else {
        return;
    };
    if watch.modified == Some(modified) {
        return;
    }
    watch.modified = Some(modified);
    match crate::scene::load(&path) {
        Ok(mut scene) => {
            scene.override_operator(watch.operator);
            loads.write(LoadScene {
                scene,
                origin: path.display().to_string(),
            });
        }
        // Keep what is shown; say why the edit was not taken.
        Err(error) => status.error = Some(error.to_string()),
    }
}
