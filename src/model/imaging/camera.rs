//! Cameras: the viewer (what the target is defined for) and the projector seen as a camera
//! (what image it must be sent). Pixel (0, 0) is the top-left corner of the image; pixel
//! centres are at half-integer coordinates.

use glam::{DQuat, DVec3};

use crate::devices::projector::ProjectorModel;
use crate::geometry::Pose;

/// How a camera maps space to its image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// Parallel rays; `height` metres of the view plane fill the image height.
    Orthographic {
        /// View height, metres.
        height: f64,
    },
    /// Pinhole with a vertical field of view in radians.
    Perspective {
        /// Vertical field of view, radians.
        fov_y: f64,
        /// How far the image centre lies off the optical axis, in image widths (right)
        /// and heights (up): a projector's lens shift (0 for the viewer).
        shift: (f64, f64),
    },
}

/// A camera looking along its local -Z with +Y up.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// Eye position, metres.
    pub position: DVec3,
    /// Orientation.
    pub rotation: DQuat,
    /// Projection.
    pub projection: Projection,
    /// Image size (width, height) in pixels.
    pub resolution: (u32, u32),
}

impl Camera {
    /// A camera at `position` looking at `target`.
    pub fn looking_at(
        position: DVec3,
        target: DVec3,
        up: DVec3,
        projection: Projection,
        resolution: (u32, u32),
    ) -> Self {
        Self {
            position,
            rotation: Pose::looking_at(position, target, up),
            projection,
            resolution,
        }
    }

    /// The camera a projector's image is rendered with.
    pub fn of_projector(projector: &ProjectorModel) -> Self {
        Self {
            position: projector.position,
            rotation: projector.rotation,
            projection: Projection::Perspective {
                fov_y: projector.fov_y,
                shift: projector.lens_shift,
            },
            resolution: projector.resolution,
        }
    }

    fn aspect(&self) -> f64 {
        f64::from(self.resolution.0) / f64::from(self.resolution.1)
    }

    /// Normalised device coordinates (x right, y up, both in [-1, 1]) of pixel coordinates.
    fn ndc(&self, px: f64, py: f64) -> (f64, f64) {
        (
            2.0 * px / f64::from(self.resolution.0) - 1.0,
            1.0 - 2.0 * py / f64::from(self.resolution.1),
        )
    }

    /// The ray through pixel coordinates `(px, py)`: origin and unit direction.
    pub fn ray(&self, px: f64, py: f64) -> (DVec3, DVec3) {
        let (x, y) = self.ndc(px, py);
        match self.projection {
            Projection::Orthographic { height } => {
                let half_h = 0.5 * height;
                let local = DVec3::new(x * half_h * self.aspect(), y * half_h, 0.0);
                (
                    self.position + self.rotation * local,
                    self.rotation * DVec3::NEG_Z,
                )
            }
            Projection::Perspective { fov_y, shift } => {
                let t = (0.5 * fov_y).tan();
                let (tx, ty) = (t * self.aspect(), t);
                let local = DVec3::new((x + 2.0 * shift.0) * tx, (y + 2.0 * shift.1) * ty, -1.0)
                    .normalize();
                (self.position, self.rotation * local)
            }
        }
    }

    /// Whether the camera sees the front of a surface point: in front of the lens, inside
    /// the image, and with its normal facing the camera (occluders not considered).
    pub fn sees_front(&self, point: DVec3, normal: DVec3) -> bool {
        let toward_eye = match self.projection {
            Projection::Orthographic { .. } => self.rotation * DVec3::Z,
            Projection::Perspective { .. } => self.position - point,
        };
        normal.dot(toward_eye) > 0.0 && self.in_image(point)
    }

    /// Whether a point is in front of the lens and inside the image (occluders and the
    /// way its surface faces not considered). In front too for an orthographic camera,
    /// whose projection maps points behind it as well.
    pub fn in_image(&self, point: DVec3) -> bool {
        let local = self.rotation.inverse() * (point - self.position);
        if local.z >= 0.0 {
            return false;
        }
        let (w, h) = self.resolution;
        self.project(point).is_some_and(|(px, py)| {
            (0.0..=f64::from(w)).contains(&px) && (0.0..=f64::from(h)).contains(&py)
        })
    }

    /// Pixel coordinates of a world point, `None` behind the camera.
    pub fn project(&self, point: DVec3) -> Option<(f64, f64)> {
        let local = self.rotation.inverse() * (point - self.position);
        let (x, y) = match self.projection {
            Projection::Orthographic { height } => {
                let half_h = 0.5 * height;
                (local.x / (half_h * self.aspect()), local.y / half_h)
            }
            Projection::Perspective { fov_y, shift } => {
                if local.z >= 0.0 {
                    return None;
                }
                let t = (0.5 * fov_y).tan();
                (
                    local.x / (-local.z * t * self.aspect()) - 2.0 * shift.0,
                    local.y / (-local.z * t) - 2.0 * shift.1,
                )
            }
        };
        Some((
            0.5 * (x + 1.0) * f64::from(self.resolution.0),
            0.5 * (1.0 - y) * f64::from(self.resolution.1),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rays_and_projection_are_inverse() {
        for projection in [
            Projection::Orthographic { height: 0.3 },
            Projection::Perspective {
                fov_y: 0.8,
                shift: (0.1, -0.25),
            },
        ] {
            let camera = Camera::looking_at(
                DVec3::new(0.1, 0.2, 1.0),
                DVec3::new(0.0, 0.0, 0.0),
                DVec3::Y,
                projection,
                (400, 300),
            );
            for (px, py) in [(0.5, 0.5), (200.0, 150.0), (399.5, 10.0)] {
                let (origin, direction) = camera.ray(px, py);
                let point = origin + direction * 0.7;
                let (qx, qy) = camera.project(point).unwrap();
                assert!((qx - px).abs() < 1e-9 && (qy - py).abs() < 1e-9);
            }
        }
    }
}
