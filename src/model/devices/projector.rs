//! The projector (paper Eq. 9, 11): how much light each patch gets for an input value.
//!
//! Irradiance on patch x for input `p` in [0, 1] is
//! `I_x(p) = G_x * (black + (1 - black) * p^gamma)`, with the gain `G_x` carrying the
//! projector's intensity in the direction of the patch, the inverse square of the distance
//! and the cosine of incidence, and zero where the patch is outside the frustum, faces away
//! or is shadowed. The inverse clips to [0, 1]: a projector cannot emit negative light nor
//! more than its maximum.
//!
//! How the intensity varies over the frustum is the projector's [`Intensity`]: a real
//! projector spreads its flux evenly over its image plane ([`Intensity::FlatField`]: every
//! pixel carries the same flux, the intensity grows as `1 / cos^3` off axis, and a
//! perpendicular wall is lit evenly), the paper's model has the same intensity in every
//! direction ([`Intensity::Constant`]). Either can fall off toward the image corners
//! (`uniformity`, the corner-to-centre ratio data sheets give).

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
    /// How the intensity varies over the frustum.
    pub intensity: Intensity,
    /// Brightness at the image corners relative to the centre, in (0, 1] (1: none).
    pub uniformity: f64,
    /// Lens shift: how far the image centre lies off the optical axis, in image widths
    /// (right) and heights (up), as data sheets give it (0.5 up: the image's bottom edge
    /// on the axis).
    pub lens_shift: (f64, f64),
}

/// How a projector's intensity varies with the direction within its frustum.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Intensity {
    /// Flux spread evenly over the image plane: intensity `power / cos^3` at the angle
    /// from the optical axis, so every pixel carries the same flux (real projectors).
    #[default]
    FlatField,
    /// The same intensity `power` in every direction (the paper's model).
    Constant,
}

impl ProjectorModel {
    /// Aspect ratio width / height.
    pub fn aspect(&self) -> f64 {
        f64::from(self.resolution.0) / f64::from(self.resolution.1)
    }

    /// Image-plane coordinates `(x, y)` at unit distance of a direction in the local frame
    /// (the tangents of the angles off axis), `None` for directions not in front.
    fn plane_coordinates(&self, local: DVec3) -> Option<(f64, f64)> {
        (local.z < 0.0).then(|| (local.x / -local.z, local.y / -local.z))
    }

    /// Half the image's width and height on the image plane at unit distance.
    fn half_extent(&self) -> (f64, f64) {
        let tan_y = (0.5 * self.fov_y).tan();
        (tan_y * self.aspect(), tan_y)
    }

    /// The image centre on the image plane at unit distance (off the axis by the lens
    /// shift).
    fn image_centre(&self) -> (f64, f64) {
        let (half_x, half_y) = self.half_extent();
        (
            2.0 * half_x * self.lens_shift.0,
            2.0 * half_y * self.lens_shift.1,
        )
    }

    /// The tangents of the angles from the optical axis to the image's left, right, top
    /// and bottom edges (left and bottom negative unless the lens shift moves them past
    /// the axis).
    pub fn edge_tangents(&self) -> [f64; 4] {
        let (half_x, half_y) = self.half_extent();
        let (centre_x, centre_y) = self.image_centre();
        [
            centre_x - half_x,
            centre_x + half_x,
            centre_y + half_y,
            centre_y - half_y,
        ]
    }

    /// The vertical field of view, radians, of a lens with throw ratio `throw_ratio`
    /// (distance over image width) and an image of aspect `aspect` (width over height).
    pub fn fov_y_for_throw_ratio(throw_ratio: f64, aspect: f64) -> f64 {
        2.0 * (0.5 / (throw_ratio * aspect)).atan()
    }

    /// The throw ratio (distance over image width) of the lens.
    pub fn throw_ratio(&self) -> f64 {
        0.5 / self.half_extent().0
    }

    /// The flux at full white of a projector with `power` 1, integrated over the image
    /// plane: the factor between `power` (on-axis intensity) and the light output in the
    /// same units times steradians (lumens when `power` is in candela).
    pub fn flux_per_unit_power(&self) -> f64 {
        const CELLS: u32 = 256;
        let unit = Self {
            power: 1.0,
            ..self.clone()
        };
        let (half_x, half_y) = self.half_extent();
        let (centre_x, centre_y) = self.image_centre();
        let (dx, dy) = (
            2.0 * half_x / f64::from(CELLS),
            2.0 * half_y / f64::from(CELLS),
        );
        let mut flux = 0.0;
        for j in 0..CELLS {
            let y = centre_y - half_y + (f64::from(j) + 0.5) * dy;
            for i in 0..CELLS {
                let x = centre_x - half_x + (f64::from(i) + 0.5) * dx;
                let cos2 = 1.0 / (1.0 + x * x + y * y);
                flux += unit.intensity_at_plane(x, y) * dx * dy * cos2 * cos2.sqrt();
            }
        }
        flux
    }

    /// The intensity at full white toward the image-plane point `(x, y)` (at unit distance),
    /// W/sr.
    fn intensity_at_plane(&self, x: f64, y: f64) -> f64 {
        let mut intensity = self.power;
        if self.intensity == Intensity::FlatField {
            let cos2 = 1.0 / (1.0 + x * x + y * y);
            intensity /= cos2 * cos2.sqrt();
        }
        if self.uniformity < 1.0 {
            let (corner_x, corner_y) = self.half_extent();
            let (centre_x, centre_y) = self.image_centre();
            let (x, y) = (x - centre_x, y - centre_y);
            let rho2 = (x * x + y * y) / (corner_x * corner_x + corner_y * corner_y);
            intensity *= 1.0 - (1.0 - self.uniformity) * rho2.min(1.0);
        }
        intensity
    }

    /// The intensity at full white toward a world point, W/sr (0 behind the lens).
    pub fn intensity_towards(&self, point: DVec3) -> f64 {
        let local = self.rotation.inverse() * (point - self.position);
        self.plane_coordinates(local)
            .map_or(0.0, |(x, y)| self.intensity_at_plane(x, y))
    }

    /// Full-white irradiance at a surface point with unit `normal` (facing the audience),
    /// ignoring occluders: intensity times the cosine of incidence over the squared
    /// distance; 0 outside the frustum or facing away.
    pub fn irradiance_at(&self, point: DVec3, normal: DVec3) -> f64 {
        self.incidence(point, normal)
            .map_or(0.0, |(distance2, cosine)| {
                self.intensity_towards(point) * cosine / distance2
            })
    }

    /// The squared distance from the lens to a surface point in the frustum with unit
    /// `normal`, and the cosine of incidence there (`None` outside the frustum or facing
    /// away).
    fn incidence(&self, point: DVec3, normal: DVec3) -> Option<(f64, f64)> {
        self.project(point)?;
        let d = point - self.position;
        let distance2 = d.length_squared();
        let cosine = -normal.dot(d) / distance2.sqrt();
        (cosine > 0.0).then_some((distance2, cosine))
    }

    /// A pixel's width and height on the image plane at unit distance.
    fn pixel_size_on_plane(&self) -> (f64, f64) {
        let (w, h) = self.resolution;
        let (tan_x, tan_y) = self.half_extent();
        (2.0 * tan_x / f64::from(w), 2.0 * tan_y / f64::from(h))
    }

    /// The solid angle of a pixel of image-plane size `size` at image-plane point `(x, y)`.
    fn solid_angle_on_plane((x, y): (f64, f64), size: (f64, f64)) -> f64 {
        let cos2 = 1.0 / (1.0 + x * x + y * y);
        size.0 * size.1 * cos2 * cos2.sqrt()
    }

    /// The centre of pixel `(column, row)` (row 0 at the top) on the image plane at unit
    /// distance, and the pixel's size there.
    fn pixel_on_plane(&self, column: u32, row: u32) -> ((f64, f64), (f64, f64)) {
        let (tan_x, tan_y) = self.half_extent();
        let (centre_x, centre_y) = self.image_centre();
        let size = self.pixel_size_on_plane();
        let centre = (
            centre_x - tan_x + (f64::from(column) + 0.5) * size.0,
            centre_y + tan_y - (f64::from(row) + 0.5) * size.1,
        );
        (centre, size)
    }

    /// The solid angle of pixel `(column, row)` (row 0 at the top), steradians.
    pub fn pixel_solid_angle(&self, column: u32, row: u32) -> f64 {
        let (centre, size) = self.pixel_on_plane(column, row);
        Self::solid_angle_on_plane(centre, size)
    }

    /// The flux pixel `(column, row)` emits at full white, W: its intensity times its solid
    /// angle.
    pub fn pixel_flux(&self, column: u32, row: u32) -> f64 {
        let ((x, y), _) = self.pixel_on_plane(column, row);
        self.intensity_at_plane(x, y) * self.pixel_solid_angle(column, row)
    }

    /// The size on the screen of the pixel that lights the surface point `point` with unit
    /// `normal`: the side of a square of the pixel footprint's area, metres (`None` outside
    /// the frustum or facing away). A footprint is stretched along the direction of
    /// incidence; its area is what a shift of the image by one pixel sweeps.
    pub fn pixel_size_at(&self, point: DVec3, normal: DVec3) -> Option<f64> {
        let (distance2, cosine) = self.incidence(point, normal)?;
        let on_plane = self.plane_coordinates(self.rotation.inverse() * (point - self.position))?;
        let solid_angle = Self::solid_angle_on_plane(on_plane, self.pixel_size_on_plane());
        Some((solid_angle * distance2 / cosine).sqrt())
    }

    /// Where a world point lands in the image: normalised device coordinates in [-1, 1]^2
    /// (x right, y up), or `None` behind the lens or outside the frustum.
    pub fn project(&self, point: DVec3) -> Option<(f64, f64)> {
        let local = self.rotation.inverse() * (point - self.position);
        if local.z >= 0.0 {
            return None;
        }
        let (tan_x, tan_y) = self.half_extent();
        let (centre_x, centre_y) = self.image_centre();
        let x = (local.x / -local.z - centre_x) / tan_x;
        let y = (local.y / -local.z - centre_y) / tan_y;
        (x.abs() <= 1.0 && y.abs() <= 1.0).then_some((x, y))
    }

    /// The gain `G_x` of every patch: full-white irradiance before the response curve.
    pub fn gains(&self, patches: &PatchTable, occlusion: Option<&OcclusionScene>) -> Vec<f64> {
        (0..patches.len())
            .map(|x| {
                let centre = patches.centres[x];
                let gain = self.irradiance_at(centre, patches.normals[x]);
                if gain > 0.0 && occlusion.is_some_and(|scene| scene.blocked(self.position, centre))
                {
                    return 0.0;
                }
                gain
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
        self.input_for_response(wanted / gain)
    }

    /// The clipped inverse of [`response`](Self::response): the input in [0, 1] whose
    /// light comes closest to the fraction `fraction` of full white.
    pub fn input_for_response(&self, fraction: f64) -> f64 {
        let linear = (fraction - self.black_level) / (1.0 - self.black_level);
        if linear <= 0.0 {
            0.0
        } else if linear >= 1.0 {
            1.0
        } else {
            linear.powf(1.0 / self.gamma)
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
            intensity: Intensity::Constant,
            uniformity: 1.0,
            lens_shift: (0.0, 0.0),
        }
    }

    /// A 4 x 3 m wall at z = 0 facing +Z, 20 patches per metre, and a projector 2 m in front
    /// of its centre, square to it, whose image the wall more than fills.
    fn perpendicular_wall(intensity: Intensity) -> (PatchTable, ProjectorModel) {
        let wall = PatchTable::build(&[PlacedScreen {
            name: "wall".into(),
            shape: ScreenShape::Cave {
                width: 4.0,
                height: 3.0,
                depth: 1.0,
                faces: crate::geometry::CaveFaces::FRONT,
                patches_per_metre: 20.0,
            },
            pose: Pose::from_position_ypr_deg(DVec3::new(0.0, -1.5, 1.0), DVec3::ZERO),
        }]);
        let position = DVec3::new(0.0, 0.0, 2.0);
        let projector = ProjectorModel {
            position,
            rotation: Pose::looking_at(position, DVec3::ZERO, DVec3::Y),
            intensity,
            ..projector()
        };
        (wall, projector)
    }

    #[test]
    fn a_flat_field_projector_lights_a_perpendicular_wall_evenly() {
        let (wall, p) = perpendicular_wall(Intensity::FlatField);
        let gains = p.gains(&wall, None);
        let lit: Vec<f64> = gains.iter().copied().filter(|&g| g > 0.0).collect();
        assert!(lit.len() > 1000, "{} patches lit", lit.len());
        let (lo, hi) = lit
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &g| (a.min(g), b.max(g)));
        assert!(hi / lo - 1.0 < 0.01, "uneven: {lo} .. {hi}");
        // Every pixel carries the same flux.
        let (w, h) = p.resolution;
        let centre = p.pixel_flux(w / 2, h / 2);
        assert!((p.pixel_flux(0, 0) / centre - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_constant_intensity_projector_falls_off_as_cos_cubed() {
        let (wall, p) = perpendicular_wall(Intensity::Constant);
        let gains = p.gains(&wall, None);
        let axis_gain = 3.0 / (2.0 * 2.0);
        let mut checked = 0;
        for x in 0..wall.len() {
            if gains[x] > 0.0 {
                let d = wall.centres[x] - p.position;
                let cos = 2.0 / d.length();
                assert!((gains[x] / axis_gain - cos.powi(3)).abs() < 1e-9);
                checked += 1;
            }
        }
        assert!(checked > 1000);
        let (lo, hi) = gains
            .iter()
            .filter(|&&g| g > 0.0)
            .fold((f64::INFINITY, 0.0f64), |(a, b), &g| (a.min(g), b.max(g)));
        assert!(
            hi / lo > 1.2,
            "the corners of the image are darker: {lo} .. {hi}"
        );
    }

    #[test]
    fn uniformity_darkens_the_corners_to_the_given_fraction() {
        let p = ProjectorModel {
            intensity: Intensity::FlatField,
            uniformity: 0.8,
            ..projector()
        };
        let (w, h) = p.resolution;
        let (corner, centre) = (p.pixel_flux(0, 0), p.pixel_flux(w / 2, h / 2));
        assert!((corner / centre - 0.8).abs() < 0.01, "{}", corner / centre);
    }

    #[test]
    fn gain_is_inverse_square_times_cosine() {
        let wall = PatchTable::build(&[PlacedScreen {
            name: "wall".into(),
            shape: ScreenShape::Cave {
                width: 1.0,
                height: 1.0,
                depth: 0.0,
                faces: crate::geometry::CaveFaces::FRONT,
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
    fn throw_ratio_round_trips_and_sets_the_image_width() {
        let p = ProjectorModel {
            fov_y: ProjectorModel::fov_y_for_throw_ratio(0.8, 1.6),
            ..projector()
        };
        assert!((p.throw_ratio() - 0.8).abs() < 1e-12);
        // At 2 m the image is 2 / 0.8 = 2.5 m wide: its side edges are just inside.
        let axis = p.rotation * DVec3::NEG_Z;
        let right = p.rotation * DVec3::X;
        let edge = |f: f64| p.position + axis * 2.0 + right * (1.25 * f);
        assert!(p.project(edge(0.999)).is_some());
        assert!(p.project(edge(1.001)).is_none());
    }

    #[test]
    fn lens_shift_moves_the_image_off_the_axis() {
        // Shifted up by half the image height: the bottom edge lies on the axis.
        let p = ProjectorModel {
            lens_shift: (0.0, 0.5),
            ..projector()
        };
        let axis = p.rotation * DVec3::NEG_Z;
        let up = p.rotation * DVec3::Y;
        let (_, y) = p.project(p.position + axis + up * 1e-6).unwrap();
        assert!((y + 1.0).abs() < 1e-5, "{y}");
        assert!(p.project(p.position + axis - up * 1e-3).is_none());
        // The pixels still tile the shifted image, and the camera's rays agree.
        let camera = crate::imaging::Camera::of_projector(&p);
        let (w, h) = p.resolution;
        for (column, row) in [(0, 0), (w / 2, h - 1), (w - 1, 3)] {
            let (origin, direction) = camera.ray(f64::from(column) + 0.5, f64::from(row) + 0.5);
            let (px, py) = camera.project(origin + direction).unwrap();
            assert!((px - f64::from(column) - 0.5).abs() < 1e-6);
            assert!((py - f64::from(row) - 0.5).abs() < 1e-6);
            let (x, y) = p.project(origin + direction).unwrap();
            assert!((0.5 * (x + 1.0) * f64::from(w) - px).abs() < 1e-6);
            assert!((0.5 * (1.0 - y) * f64::from(h) - py).abs() < 1e-6);
        }
    }

    #[test]
    fn flux_per_unit_power_is_the_image_plane_area_for_a_flat_field() {
        let p = ProjectorModel {
            intensity: Intensity::FlatField,
            lens_shift: (0.1, 0.3),
            ..projector()
        };
        let tan_y = (0.5 * p.fov_y).tan();
        let area = 4.0 * tan_y * tan_y * p.aspect();
        assert!((p.flux_per_unit_power() / area - 1.0).abs() < 1e-9);
        // Constant intensity: the frustum's solid angle (exact for a rectangle).
        let c = projector();
        let (a, b) = (tan_y * c.aspect(), tan_y);
        let solid = 4.0 * (a * b / ((1.0 + a * a) * (1.0 + b * b)).sqrt()).asin();
        assert!((c.flux_per_unit_power() / solid - 1.0).abs() < 1e-4);
    }

    #[test]
    fn points_outside_the_frustum_get_nothing() {
        let p = projector();
        assert!(p.project(DVec3::new(0.0, 0.5, 0.0)).is_some());
        assert!(p.project(DVec3::new(0.0, 0.5, 3.0)).is_none());
        assert!(p.project(DVec3::new(5.0, 0.5, 0.0)).is_none());
    }
}
