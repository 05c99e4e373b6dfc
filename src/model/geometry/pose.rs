//! Rigid placements in the world.

use glam::{DQuat, DVec3};

/// Rigid placement of a screen (or any object) in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Translation, metres.
    pub position: DVec3,
    /// Rotation applied before the translation.
    pub rotation: DQuat,
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose {
    /// No rotation, no translation.
    pub const IDENTITY: Self = Self {
        position: DVec3::ZERO,
        rotation: DQuat::IDENTITY,
    };

    /// A pose from a position and yaw/pitch/roll in degrees (Y, then X, then Z axes).
    pub fn from_position_ypr_deg(position: DVec3, ypr_deg: DVec3) -> Self {
        let rotation = DQuat::from_euler(
            glam::EulerRot::YXZ,
            ypr_deg.x.to_radians(),
            ypr_deg.y.to_radians(),
            ypr_deg.z.to_radians(),
        );
        Self { position, rotation }
    }

    /// Maps a point from the local frame to the world.
    pub fn transform_point(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.position
    }

    /// Maps a direction from the local frame to the world.
    pub fn transform_vector(&self, v: DVec3) -> DVec3 {
        self.rotation * v
    }

    /// The orientation of a camera or projector at `position` looking toward `target`
    /// with `up` roughly up: its local frame looks along -Z with +Y up.
    pub fn looking_at(position: DVec3, target: DVec3, up: DVec3) -> DQuat {
        let forward = (target - position).normalize();
        let right = forward.cross(up).normalize();
        let true_up = right.cross(forward);
        DQuat::from_mat3(&glam::DMat3::from_cols(right, true_up, -forward))
    }
}
