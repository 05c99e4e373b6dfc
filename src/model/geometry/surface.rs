//! The smooth surfaces screens are made of: maps from the unit square (u, v) to space
//! with exact area elements and normals.

use glam::DVec3;
use std::f64::consts::TAU;

use super::Pose;

/// A smooth piece of screen parameterised over the unit square.
#[derive(Clone, Debug, PartialEq)]
pub enum Surface {
    /// Planar parallelogram `origin + u * edge_u + v * edge_v`, normal along
    /// `edge_u x edge_v`.
    Rectangle {
        /// Corner at (u, v) = (0, 0).
        origin: DVec3,
        /// Edge along u.
        edge_u: DVec3,
        /// Edge along v.
        edge_v: DVec3,
    },
    /// Section of a cylinder seen from inside. Point at (u, v):
    /// `base + axis * v * height + radius * (cos phi * reference + sin phi * side)` with
    /// `phi = phi_start + u * phi_span`; the normal points toward the axis.
    Cylinder {
        /// A point on the axis at v = 0.
        base: DVec3,
        /// Unit axis direction (v grows along it).
        axis: DVec3,
        /// Unit radial direction at phi = 0.
        reference: DVec3,
        /// Unit radial direction at phi = 90 degrees (`axis x reference` or its negative).
        side: DVec3,
        /// Radius, metres.
        radius: f64,
        /// Height along the axis, metres.
        height: f64,
        /// Azimuth at u = 0, radians.
        phi_start: f64,
        /// Azimuth swept from u = 0 to u = 1, radians.
        phi_span: f64,
    },
    /// Zone of a sphere seen from inside. Point at (u, v):
    /// `centre + radius * (sin theta * (cos phi * reference + sin phi * side) + cos theta * pole)`
    /// with `phi = u * TAU`, `theta = theta_start + v * (theta_end - theta_start)`; the
    /// normal points toward the centre.
    Sphere {
        /// Centre of the sphere.
        centre: DVec3,
        /// Unit direction of theta = 0.
        pole: DVec3,
        /// Unit direction of phi = 0 on the equator.
        reference: DVec3,
        /// Unit direction of phi = 90 degrees on the equator.
        side: DVec3,
        /// Radius, metres.
        radius: f64,
        /// Polar angle at v = 0, radians.
        theta_start: f64,
        /// Polar angle at v = 1, radians.
        theta_end: f64,
    },
}

/// A point on a surface with its unit normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    /// Position, metres.
    pub position: DVec3,
    /// Unit normal toward the audience.
    pub normal: DVec3,
}

impl Surface {
    /// Whether the surface is flat (form factors between its own patches vanish).
    pub fn is_planar(&self) -> bool {
        matches!(self, Surface::Rectangle { .. })
    }

    /// Position and normal at (u, v).
    pub fn point(&self, u: f64, v: f64) -> SurfacePoint {
        match *self {
            Surface::Rectangle {
                origin,
                edge_u,
                edge_v,
            } => SurfacePoint {
                position: origin + edge_u * u + edge_v * v,
                normal: edge_u.cross(edge_v).normalize(),
            },
            Surface::Cylinder {
                base,
                axis,
                reference,
                side,
                radius,
                height,
                phi_start,
                phi_span,
            } => {
                let phi = phi_start + u * phi_span;
                let radial = reference * phi.cos() + side * phi.sin();
                SurfacePoint {
                    position: base + axis * (v * height) + radial * radius,
                    normal: -radial,
                }
            }
            Surface::Sphere {
                centre,
                pole,
                reference,
                side,
                radius,
                theta_start,
                theta_end,
            } => {
                let phi = u * TAU;
                let theta = theta_start + v * (theta_end - theta_start);
                let dir =
                    (reference * phi.cos() + side * phi.sin()) * theta.sin() + pole * theta.cos();
                SurfacePoint {
                    position: centre + dir * radius,
                    normal: -dir,
                }
            }
        }
    }

    /// The coordinates `(u, v)` of the point of the surface, continued past its edges
    /// (the whole plane, cylinder or sphere), nearest to `p`. An angle is taken in the
    /// turn nearest to `u_near` (a point just past `u = 0` on a full circle is near 0, not
    /// near 1). Exact: the surfaces are a plane, a cylinder and a sphere.
    pub fn nearest_coordinates(&self, p: DVec3, u_near: f64) -> (f64, f64) {
        // The u of an angle, moved by whole turns to lie nearest `u_near` (atan2 gives
        // one turn only, which may be the far side of the seam).
        let unwrap = |angle: f64, start: f64, span: f64| {
            let u = (angle - start) / span;
            let turn = TAU / span.abs();
            u + ((u_near - u) / turn).round() * turn
        };
        match *self {
            Surface::Rectangle {
                origin,
                edge_u,
                edge_v,
            } => {
                let d = p - origin;
                let (a, b, c) = (edge_u.dot(edge_u), edge_u.dot(edge_v), edge_v.dot(edge_v));
                let (gu, gv) = (edge_u.dot(d), edge_v.dot(d));
                let det = a * c - b * b;
                ((c * gu - b * gv) / det, (a * gv - b * gu) / det)
            }
            Surface::Cylinder {
                base,
                axis,
                reference,
                side,
                height,
                phi_start,
                phi_span,
                ..
            } => {
                let d = p - base;
                let along = d.dot(axis);
                let phi = d.dot(side).atan2(d.dot(reference));
                (unwrap(phi, phi_start, phi_span), along / height)
            }
            Surface::Sphere {
                centre,
                pole,
                reference,
                side,
                theta_start,
                theta_end,
                ..
            } => {
                let d = (p - centre).normalize_or(pole);
                let theta = d.dot(pole).clamp(-1.0, 1.0).acos();
                let phi = d.dot(side).atan2(d.dot(reference));
                (
                    unwrap(phi, 0.0, TAU),
                    (theta - theta_start) / (theta_end - theta_start),
                )
            }
        }
    }

    /// Area element |dP/du x dP/dv| at (u, v).
    pub fn area_density(&self, _u: f64, v: f64) -> f64 {
        match *self {
            Surface::Rectangle { edge_u, edge_v, .. } => edge_u.cross(edge_v).length(),
            Surface::Cylinder {
                radius,
                height,
                phi_span,
                ..
            } => radius * phi_span.abs() * height,
            Surface::Sphere {
                radius,
                theta_start,
                theta_end,
                ..
            } => {
                let theta = theta_start + v * (theta_end - theta_start);
                radius * radius * TAU * (theta_end - theta_start).abs() * theta.sin().abs()
            }
        }
    }

    /// Exact area of the parameter rectangle [u0, u1] x [v0, v1].
    pub fn area(&self, u0: f64, u1: f64, v0: f64, v1: f64) -> f64 {
        match *self {
            Surface::Rectangle { .. } | Surface::Cylinder { .. } => {
                self.area_density(0.0, 0.0) * (u1 - u0) * (v1 - v0)
            }
            Surface::Sphere {
                radius,
                theta_start,
                theta_end,
                ..
            } => {
                let t0 = theta_start + v0 * (theta_end - theta_start);
                let t1 = theta_start + v1 * (theta_end - theta_start);
                radius * radius * TAU * (u1 - u0) * (t0.cos() - t1.cos()).abs()
            }
        }
    }

    /// How far the surface over the parameter rectangle [u0, u1] x [v0, v1] may stray
    /// from the bilinear surface through its four corners, which lies in their convex
    /// hull: the tensor-product interpolation error `(du^2 max|S_uu| + dv^2 max|S_vv|) / 8`.
    /// A bound, exact in the limit of small cells; zero for a flat surface.
    pub fn bulge(&self, u0: f64, u1: f64, v0: f64, v1: f64) -> f64 {
        match *self {
            Surface::Rectangle { .. } => 0.0,
            Surface::Cylinder {
                radius, phi_span, ..
            } => {
                let swept = (u1 - u0) * phi_span;
                radius * swept * swept / 8.0
            }
            Surface::Sphere {
                radius,
                theta_start,
                theta_end,
                ..
            } => {
                let swept = (u1 - u0) * TAU;
                let theta = |v: f64| theta_start + v * (theta_end - theta_start);
                let (low, high) = (theta(v0).min(theta(v1)), theta(v0).max(theta(v1)));
                // A latitude circle's radius over the cell, R sin(theta), at its widest.
                let widest = if (low..=high).contains(&std::f64::consts::FRAC_PI_2) {
                    1.0
                } else {
                    low.sin().max(high.sin())
                };
                let polar = high - low;
                radius * (polar * polar + widest * swept * swept) / 8.0
            }
        }
    }

    /// Lengths in metres of the surface along u and v, measured through its middle: the
    /// coordinates LED layouts are given in.
    pub fn extent(&self) -> (f64, f64) {
        match *self {
            Surface::Rectangle { edge_u, edge_v, .. } => (edge_u.length(), edge_v.length()),
            Surface::Cylinder {
                radius,
                height,
                phi_span,
                ..
            } => (radius * phi_span.abs(), height),
            Surface::Sphere {
                radius,
                theta_start,
                theta_end,
                ..
            } => {
                let mid = 0.5 * (theta_start + theta_end);
                (
                    radius * TAU * mid.sin().abs(),
                    radius * (theta_end - theta_start).abs(),
                )
            }
        }
    }

    /// Applies a pose to the surface.
    pub fn transformed(&self, pose: &Pose) -> Surface {
        let p = |x: DVec3| pose.transform_point(x);
        let d = |x: DVec3| pose.transform_vector(x);
        match *self {
            Surface::Rectangle {
                origin,
                edge_u,
                edge_v,
            } => Surface::Rectangle {
                origin: p(origin),
                edge_u: d(edge_u),
                edge_v: d(edge_v),
            },
            Surface::Cylinder {
                base,
                axis,
                reference,
                side,
                radius,
                height,
                phi_start,
                phi_span,
            } => Surface::Cylinder {
                base: p(base),
                axis: d(axis),
                reference: d(reference),
                side: d(side),
                radius,
                height,
                phi_start,
                phi_span,
            },
            Surface::Sphere {
                centre,
                pole,
                reference,
                side,
                radius,
                theta_start,
                theta_end,
            } => Surface::Sphere {
                centre: p(centre),
                pole: d(pole),
                reference: d(reference),
                side: d(side),
                radius,
                theta_start,
                theta_end,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::ScreenShape;

    /// Every point of a cell lies within `bulge` of the box of its corners, and on a
    /// cylinder, curved one way only, the bound is the arc's sagitta: the cell's middle
    /// lies nearly that far from its corners' mean.
    #[test]
    fn a_cell_stays_within_its_bulge_of_its_corners() {
        for surface in surfaces() {
            for [u0, u1, v0, v1] in [
                [0.0, 0.25, 0.0, 0.1],
                [0.3, 0.8, 0.45, 0.55],
                [0.9, 1.0, 0.0, 1.0],
                [0.0, 0.05, 0.9, 1.0],
            ] {
                let bulge = surface.bulge(u0, u1, v0, v1);
                let corners = [(u0, v0), (u1, v0), (u1, v1), (u0, v1)]
                    .map(|(u, v)| surface.point(u, v).position);
                let low = corners.iter().fold(DVec3::INFINITY, |a, &c| a.min(c));
                let high = corners.iter().fold(DVec3::NEG_INFINITY, |a, &c| a.max(c));
                let mut farthest = 0.0_f64;
                for i in 0..=32 {
                    for j in 0..=32 {
                        let (s, t) = (f64::from(i) / 32.0, f64::from(j) / 32.0);
                        let p = surface
                            .point(u0 + s * (u1 - u0), v0 + t * (v1 - v0))
                            .position;
                        let outside = (low - p).max(p - high).max(DVec3::ZERO).max_element();
                        farthest = farthest.max(outside);
                    }
                }
                assert!(
                    farthest <= bulge * (1.0 + 1e-9) + 1e-12,
                    "{surface:?} cell {u0}..{u1} x {v0}..{v1}: {farthest} outside, bulge {bulge}"
                );
                let middle = surface.point(0.5 * (u0 + u1), 0.5 * (v0 + v1)).position;
                let mean = corners.iter().sum::<DVec3>() / 4.0;
                if matches!(surface, Surface::Cylinder { .. }) {
                    assert!(
                        middle.distance(mean) > 0.9 * bulge,
                        "{surface:?}: loose bound"
                    );
                }
            }
        }
    }

    fn surfaces() -> Vec<Surface> {
        let shapes = [
            ScreenShape::Corner {
                wall_width: 1.0,
                height: 2.0,
                columns: 2,
                rows: 1,
            },
            ScreenShape::Cylinder {
                radius: 1.5,
                height: 2.0,
                angle: 2.0,
                columns: 1,
                rows: 1,
            },
            ScreenShape::Sphere {
                radius: 2.0,
                columns: 1,
                rows: 1,
            },
        ];
        let pose =
            Pose::from_position_ypr_deg(DVec3::new(0.3, -1.0, 2.0), DVec3::new(20.0, -35.0, 70.0));
        shapes
            .into_iter()
            .flat_map(|shape| shape.local_surfaces())
            .map(|local| local.surface.transformed(&pose))
            .collect()
    }

    #[test]
    fn the_nearest_point_of_a_surface_is_found_exactly_on_it_and_off_it() {
        for surface in surfaces() {
            for (u, v) in [(0.5, 0.5), (0.1, 0.9), (0.97, 0.02), (-0.2, 1.3)] {
                let on = surface.point(u, v);
                // Off the surface along its normal: the same point is the nearest.
                for offset in [0.0, 0.05, -0.03] {
                    let p = on.position + on.normal * offset;
                    let (nu, nv) = surface.nearest_coordinates(p, u);
                    let found = surface.point(nu, nv).position;
                    assert!(
                        found.distance(on.position) < 1e-9,
                        "{surface:?} at ({u}, {v}) {offset}: ({nu}, {nv})"
                    );
                }
            }
        }
    }
}
