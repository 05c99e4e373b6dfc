//! The projector (paper Eq. 9, 11): how much light each patch gets for an input value.
//!
//! Irradiance on patch x for input `p` in [0, 1] is
//! `I_x(p) = G_x * (black + (1 - black) * p^gamma)`, with the gain `G_x` carrying the
//! projector's intensity, the inverse square of the distance and the cosine of incidence,
//! and zero where the patch is outside the frustum, faces away or is shadowed. The inverse
//! clips to [0, 1]: a projector cannot emit negative light nor more than its maximum.

use glam::{DQuat, DVec3};

use crate::geometry::PatchTable;
use crate::transport::visibility::OcclusionScene;

/// A projector. Its local frame looks along -Z with +Y up (the renderer's convention).
#[derive(Clone, Debug, PartialEq)]
pub struct ProjectorModel {
    /// Name used in files and the UI.
    pub name: String,
    /// Position of the lens, metres.
    pub position: DVec3,
    /// Orientation of the local frame.
    pub rotation: DQuat,
    /// Vertical field of view, radians.
    pub fov_y: f64,
    /// Image size in pixels (width, height); the aspect ratio sets the horizontal field.
    pub resolution: (u32, u32),
    /// Display gamma of the input.
    pub gamma: f64,
    /// Fraction of full light emitted for input 0.
    pub black_level: f64,
    /// Radiant intensity along the axis at full white, W/sr: irradiance at 1 m, normal
    /// incidence.
    pub power: f64,
}

impl ProjectorModel {
    /// Aspect ratio width / height.
    pub fn aspect(&self) -> f64 {
        f64::from(self.resolution.0) / f64::from(self.resolution.1)
    }

    /// Where a world point lands in the image: normalised device coordinates in [-1, 1]^2
    /// (x right, y up), or `None` behind the lens or outside the frustum.
    pub fn project(&self, point: DVec3) -> Option<(f64, f64)> {
        let local = self.rotation.inverse() * (point - self.position);
        if local.z >= 0.0 {
            return None;
        }
        let tan_y = (0.5 * self.fov_y).tan();
        let x = local.x / (-local.z * tan_y * self.aspect());
        let y = local.y / (-local.z * tan_y);
        (x.abs() <= 1.0 && y.abs() <= 1.0).then_some((x, y))
    }

    /// The gain `G_x` of every patch: full-white irradiance before the response curve.
    pub fn gains(&self, patches: &PatchTable, occlusion: Option<&OcclusionScene>) -> Vec<f64> {
        (0..patches.len())
            .map(|x| {
                let centre = patches.centres[x];
                if self.project(centre).is_none() {
                    return 0.0;
                }
                let d = centre - self.position;
                let distance2 = d.length_squared();
                let cosine = -patches.normals[x].dot(d) / distance2.sqrt();
                if cosine <= 0.0 {
                    return 0.0;
                }
                if occlusion.is_some_and(|scene| scene.blocked(self.position, centre)) {
                    return 0.0;
                }
                self.power * cosine / distance2
            })
            .collect()
    }

    /// Response curve: fraction of full light for input `p` in [0, 1].
    pub fn response(&self, p: f64) -> f64 {
        self.black_level + (1.0 - self.black_level) * p.clamp(0.0, 1.0).powf(self.gamma)
    }

    /// Irradiance `I_x(p)` on a patch of gain `gain`.
    pub fn irradiance(&self, gain: f64, p: f64) -> f64 {
        gain * self.response(p)
    }

    /// The clipped inverse of [`irradiance`](Self::irradiance): the input in [0, 1] that
    /// comes closest to `wanted` on a patch of gain `gain`.
    pub fn input_for(&self, gain: f64, wanted: f64) -> f64 {
        if gain <= 0.0 {
            return 0.0;
        }
        let fraction = (wanted / gain - self.black_level) / (1.0 - self.black_level);
        if fraction <= 0.0 {
            0.0
        } else if fraction >= 1.0 {
            1.0
        } else {
            fraction.powf(1.0 / self.gamma)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{PlacedScreen, Pose, ScreenShape};

    fn projector() -> ProjectorModel {
        let position = DVec3::new(0.0, 0.5, 2.0);
        ProjectorModel {
            name: "p".into(),
            position,
            rotation: Pose::looking_at(position, DVec3::new(0.0, 0.5, 0.0), DVec3::Y),
            fov_y: 40f64.to_radians(),
            resolution: (1280, 800),
            gamma: 2.2,
            black_level: 0.01,
            power: 3.0,
        }
    }

    #[test]
    fn gain_is_inverse_square_times_cosine() {
        let wall = PatchTable::build(&[PlacedScreen {
            name: "wall".into(),
            shape: ScreenShape::Cave {
                width: 1.0,
                height: 1.0,
                depth: 0.0,
                faces: crate::geometry::CaveFaces {
                    front: true,
                    left: false,
                    right: false,
                    floor: false,
                    ceiling: false,
                },
                patches_per_metre: 10.0,
            },
            pose: Pose::IDENTITY,
        }]);
        let p = projector();
        let gains = p.gains(&wall, None);
        for x in 0..wall.len() {
            let d = wall.centres[x] - p.position;
            let cosine = d.z.abs() / d.length();
            let expected = 3.0 * cosine / d.length_squared();
            assert!((gains[x] - expected).abs() < 1e-12);
        }
    }

    #[test]
    fn inverse_clips_and_round_trips() {
        let p = projector();
        for input in [0.0, 0.1, 0.5, 0.9, 1.0] {
            let e = p.irradiance(2.0, input);
            assert!((p.input_for(2.0, e) - input).abs() < 1e-12);
        }
        assert_eq!(p.input_for(2.0, -1.0), 0.0);
        assert_eq!(p.input_for(2.0, 0.001), 0.0);
        assert_eq!(p.input_for(2.0, 5.0), 1.0);
    }

    #[test]
    fn points_outside_the_frustum_get_nothing() {
        let p = projector();
        assert!(p.project(DVec3::new(0.0, 0.5, 0.0)).is_some());
        assert!(p.project(DVec3::new(0.0, 0.5, 3.0)).is_none());
        assert!(p.project(DVec3::new(5.0, 0.5, 0.0)).is_none());
    }
}
