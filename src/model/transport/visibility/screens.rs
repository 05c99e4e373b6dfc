//! The screens as blockers of the light between patches: one screen standing between two
//! others, or between two parts of one, casts a shadow on the light they exchange.
//!
//! Two patches of one screen never shade each other's light: each shape is the inside of
//! a convex region (a plane, a corner's two walls, a box's faces, a cylinder's or ball's
//! inside), and a segment between two points of its boundary stays inside it. For a pair
//! of patches on surfaces `s` and `t`, the surfaces that may stand between them are those
//! of other screens; when `s` and `t` lie on different screens, those screens' other
//! surfaces; and a curved `s` itself, when `t` lies outside its ball or cylinder (the
//! segment may pass through `s`'s own shell, or reach its patch from behind). Which of
//! them can reach between the two is
//! decided once per pair of surfaces: not a plane with both on one side of it, nor a ball
//! or cylinder with both inside it, nor a surface outside the shaft between them. The
//! segments between patch centres are then tested against those surfaces only, exactly
//! (the smooth surface, in double precision): no ray slips through the seam between two
//! triangles, and none grazes a floor under two walls. Whole clusters are cleared
//! ([`ScreenShading::may_shade`]) or found hidden ([`ScreenShading::hides`]) for the
//! compressed operator, which then stores or skips their exchange without a segment.

use glam::DVec3;
use std::ops::Range;

use super::{Aabb, Shaft};
use crate::geometry::{PatchTable, Surface};

/// Patches per leaf of a surface's hull tree.
const HULL_LEAF: usize = 16;

/// Pairs of surfaces a cluster test looks at one by one; a pair of clusters spanning more
/// is taken to be shaded (it is split, and its parts are tested).
const PAIRS_TESTED: usize = 64;

/// A surface's patches as nested convex hulls, for the shaft test: every node's box, and
/// at the leaves points whose convex hull holds its patches (a flat patch's corners; a
/// curved patch's box, widened by a bound on how far it bulges past its corners).
#[derive(Debug)]
struct HullTree {
    nodes: Vec<HullNode>,
    points: Vec<DVec3>,
}

#[derive(Debug)]
struct HullNode {
    bounds: Aabb,
    points: Range<usize>,
    children: Option<[usize; 2]>,
}

impl HullTree {
    fn build(patches: &PatchTable, range: Range<usize>) -> Self {
        let mut tree = Self {
            nodes: Vec::new(),
            points: Vec::with_capacity(4 * range.len()),
        };
        let mut part: Vec<usize> = range.collect();
        tree.split(patches, &mut part);
        tree
    }

    fn split(&mut self, patches: &PatchTable, part: &mut [usize]) -> usize {
        let index = self.nodes.len();
        self.nodes.push(HullNode {
            bounds: Aabb::of(std::iter::empty()),
            points: 0..0,
            children: None,
        });
        if part.len() <= HULL_LEAF {
            let start = self.points.len();
            hull_points(patches, part, &mut self.points);
            let points = start..self.points.len();
            self.nodes[index].bounds = Aabb::of(self.points[points.clone()].iter().copied());
            self.nodes[index].points = points;
            return index;
        }
        let centres = Aabb::of(part.iter().map(|&x| patches.centres[x]));
        let axis = (centres.max - centres.min).max_position();
        let middle = part.len() / 2;
        part.select_nth_unstable_by(middle, |&a, &b| {
            patches.centres[a][axis].total_cmp(&patches.centres[b][axis])
        });
        let (low, high) = part.split_at_mut(middle);
        let a = self.split(patches, low);
        let b = self.split(patches, high);
        let (ba, bb) = (self.nodes[a].bounds, self.nodes[b].bounds);
        self.nodes[index].bounds = Aabb {
            min: ba.min.min(bb.min),
            max: ba.max.max(bb.max),
        };
        self.nodes[index].children = Some([a, b]);
        index
    }

    /// Whether some of the surface may lie inside `shaft` (`false` guarantees none does).
    fn meets(&self, shaft: &Shaft) -> bool {
        let mut stack = vec![0];
        while let Some(i) = stack.pop() {
            let node = &self.nodes[i];
            if shaft.excludes(&node.bounds.corners()) {
                continue;
            }
            match node.children {
                Some([a, b]) => stack.extend([a, b]),
                None if !shaft.excludes(&self.points[node.points.clone()]) => return true,
                None => {}
            }
        }
        false
    }
}

/// Points whose convex hull holds the patches `part` (all of one surface): a flat
/// patch's corners; for curved ones their corners' box, widened by their bulge.
fn hull_points(patches: &PatchTable, part: &[usize], points: &mut Vec<DVec3>) {
    let corners = part.iter().flat_map(|&x| patches.corners(x));
    let surface = &patches.surface(part[0]).surface;
    if surface.is_planar() {
        points.extend(corners);
        return;
    }
    let bulge = part
        .iter()
        .map(|&x| {
            let [u0, u1, v0, v1] = patches.cells[x];
            surface.bulge(u0, u1, v0, v1)
        })
        .fold(0.0, f64::max);
    let corners = Aabb::of(corners);
    // Relative slack for the rounding of the corners and the bound.
    let margin = DVec3::splat(bulge * (1.0 + 1e-6));
    points.extend(
        Aabb {
            min: corners.min - margin,
            max: corners.max + margin,
        }
        .corners(),
    );
}

/// Whether `p` lies inside (or within `tolerance` of) the ball or the infinite cylinder
/// a curved surface is part of; `false` for a flat one.
fn inside_solid(surface: &Surface, p: DVec3, tolerance: f64) -> bool {
    match *surface {
        Surface::Rectangle { .. } => false,
        Surface::Cylinder {
            base, axis, radius, ..
        } => {
            let d = p - base;
            (d - axis * d.dot(axis)).length() <= radius + tolerance
        }
        Surface::Sphere { centre, radius, .. } => p.distance(centre) <= radius + tolerance,
    }
}

/// Whether a point of a surface's plane, ball or cylinder lies inside its parameter
/// square: on the screen, not in the rest of the plane, ball or cylinder.
fn in_square(surface: &Surface, p: DVec3) -> bool {
    let (u, v) = surface.nearest_coordinates(p, 0.5);
    (0.0..=1.0).contains(&u) && (0.0..=1.0).contains(&v)
}

/// Whether a curved surface's own shell stops the segment from `from` to its point `on`.
///
/// From inside its ball or cylinder a segment to a point of the boundary stays inside.
/// From outside, the segment either reaches `on` from outside (its patch's back: the
/// centre turned away from `from`, as on the ring of patches on the silhouette) or enters
/// the solid once before `on`, through the surface (stopped) or through its opening. The
/// entry is the line's other root, `-B / A` with `on` on the boundary: no trim near `on`
/// lets a segment grazing the shell slip through.
fn behind_own_shell(surface: &Surface, on: DVec3, from: DVec3) -> bool {
    if inside_solid(surface, from, 0.0) {
        return false;
    }
    let d = from - on;
    let (qa, qb) = match *surface {
        Surface::Rectangle { .. } => return false,
        Surface::Cylinder { base, axis, .. } => {
            let flat = |v: DVec3| v - axis * v.dot(axis);
            let dp = flat(d);
            (dp.dot(dp), 2.0 * dp.dot(flat(on - base)))
        }
        Surface::Sphere { centre, .. } => (d.dot(d), 2.0 * d.dot(on - centre)),
    };
    if qb > 0.0 {
        return true;
    }
    let entry = -qb / qa;
    qa > 0.0 && entry < 1.0 - TRIM && in_square(surface, on + d * entry)
}

/// Whether a curved surface's own shell stops every segment from its points to the box
/// `far` (`reach`: an upper bound on the segments' lengths): a sufficient test.
///
/// The box lies outside the ball or cylinder, by more than a segment's trimmed end, and
/// inside the convex region that cuts the surface out of it (a sphere zone's slab, a
/// cylinder section's slab and, up to half a turn, its wedge). A segment from the surface
/// stays in that region, so where it enters the solid is on the surface: every segment is
/// stopped (`behind_own_shell`).
fn shell_hides(surface: &Surface, far: &Aabb, reach: f64) -> bool {
    let corners = far.corners();
    let gap = 2.0 * TRIM * reach;
    let scale = far.min.abs().max(far.max.abs()).max_element() + reach;
    let tolerance = 4.0 * f64::EPSILON * scale;
    match *surface {
        Surface::Rectangle { .. } => false,
        Surface::Sphere {
            centre,
            pole,
            radius,
            theta_start,
            theta_end,
            ..
        } => {
            let nearest = centre.clamp(far.min, far.max);
            let (low, high) = (theta_start.min(theta_end), theta_start.max(theta_end));
            // Heights along the pole of the zone's ends (the whole ball at 0 and pi).
            let (top, bottom) = (radius * low.cos(), radius * high.cos());
            nearest.distance(centre) > radius + gap
                && corners.iter().all(|&c| {
                    let height = (c - centre).dot(pole);
                    (low <= 0.0 || height <= top + tolerance)
                        && (high >= std::f64::consts::PI || height >= bottom - tolerance)
                })
        }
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
            let flat = |v: DVec3| v - axis * v.dot(axis);
            let middle = 0.5 * (far.min + far.max);
            let nearest = flat(middle - base).length() - 0.5 * far.diameter();
            let turn = std::f64::consts::TAU;
            if nearest <= radius + gap || (phi_span.abs() < turn && phi_span.abs() > turn / 2.0) {
                return false;
            }
            let radial = |phi: f64| reference * phi.cos() + side * phi.sin();
            let (first, last) = if phi_span > 0.0 {
                (radial(phi_start), radial(phi_start + phi_span))
            } else {
                (radial(phi_start + phi_span), radial(phi_start))
            };
            // Turning from `reference` toward `side` is positive about `normal`.
            let normal = reference.cross(side);
            corners.iter().all(|&c| {
                let along = (c - base).dot(axis);
                let w = flat(c - base);
                let in_wedge = phi_span.abs() >= turn
                    || (normal.dot(first.cross(w)) >= -tolerance
                        && normal.dot(w.cross(last)) >= -tolerance);
                along >= -tolerance && along <= height + tolerance && in_wedge
            })
        }
    }
}

/// The ends of a segment left out of the crossing test, as fractions of its length: a
/// segment starts and ends on a patch, which must not block it.
const TRIM: f64 = 1e-4;

/// Whether the segment from `a` to `b` (less its trimmed ends) crosses `surface`: the
/// plane, ball or cylinder, solved in closed form, at a point inside the surface's
/// parameter square.
fn crosses(surface: &Surface, a: DVec3, b: DVec3) -> bool {
    let d = b - a;
    let on_surface = |t: f64| {
        if !(t > TRIM && t < 1.0 - TRIM) {
            return false;
        }
        in_square(surface, a + d * t)
    };
    // Roots of `A t^2 + B t + C` in the stable form.
    let quadratic = |qa: f64, qb: f64, qc: f64| {
        let discriminant = qb * qb - 4.0 * qa * qc;
        if qa <= 0.0 || discriminant < 0.0 {
            return false;
        }
        let q = -0.5 * (qb + qb.signum() * discriminant.sqrt());
        let roots = [q / qa, if q != 0.0 { qc / q } else { q / qa }];
        roots.into_iter().any(on_surface)
    };
    match *surface {
        Surface::Rectangle {
            origin,
            edge_u,
            edge_v,
        } => {
            let normal = edge_u.cross(edge_v);
            let across = normal.dot(d);
            across != 0.0 && on_surface(normal.dot(origin - a) / across)
        }
        Surface::Cylinder {
            base, axis, radius, ..
        } => {
            let flat = |v: DVec3| v - axis * v.dot(axis);
            let (ap, dp) = (flat(a - base), flat(d));
            quadratic(dp.dot(dp), 2.0 * dp.dot(ap), ap.dot(ap) - radius * radius)
        }
        Surface::Sphere { centre, radius, .. } => {
            let ac = a - centre;
            quadratic(d.dot(d), 2.0 * d.dot(ac), ac.dot(ac) - radius * radius)
        }
    }
}

/// Where every surface's patch centres lie against every other surface:
/// `beside[s * count + u]`. A surface within a hundredth of its smallest patch, and at
/// most a millimetre, of another's plane lies on it (tiles of one wall placed to the
/// millimetre shade one another in slivers of that width at most); one on a ball or
/// cylinder is inside it.
fn beside(patches: &PatchTable, ranges: &[Range<usize>]) -> Vec<Beside> {
    let count = ranges.len();
    let scale = 1e-9 * Aabb::of(patches.centres.iter().copied()).diameter();
    let tolerances: Vec<f64> = ranges
        .iter()
        .map(|r| {
            let smallest = r
                .clone()
                .map(|x| patches.radius(x))
                .fold(f64::INFINITY, f64::min);
            scale + (1e-2 * smallest).min(1e-3)
        })
        .collect();
    (0..count * count)
        .map(|k| {
            let (s, u) = (k / count, k % count);
            let centres = &patches.centres[ranges[s].clone()];
            let tolerance = tolerances[s];
            match patches.surfaces[u].surface {
                Surface::Rectangle {
                    origin,
                    edge_u,
                    edge_v,
                } => {
                    let normal = edge_u.cross(edge_v).normalize();
                    let height = |c: &DVec3| normal.dot(*c - origin);
                    Beside {
                        front: centres.iter().all(|c| height(c) >= -tolerance),
                        behind: centres.iter().all(|c| height(c) <= tolerance),
                    }
                }
                ref curved => Beside {
                    front: centres.iter().all(|&c| inside_solid(curved, c, tolerance)),
                    behind: false,
                },
            }
        })
        .collect()
}

/// Whether the parallelogram `origin + u edge_u + v edge_v` lies across every segment
/// from a point of box `a` to a point of box `b`, `margin` inside its edges.
///
/// With the boxes on either side of its plane, the segments cross the plane inside the
/// convex hull of the 64 points where the corner-to-corner segments cross it (the hull of
/// the two boxes, cut by the plane); when those all lie inside the parallelogram, so does
/// every crossing.
fn plane_hides([origin, edge_u, edge_v]: [DVec3; 3], a: &Aabb, b: &Aabb, margin: f64) -> bool {
    let normal = edge_u.cross(edge_v).normalize();
    let height = |p: DVec3| normal.dot(p - origin);
    let (ca, cb) = (a.corners(), b.corners());
    let above = |c: &[DVec3; 8]| c.iter().all(|&p| height(p) > margin);
    let below = |c: &[DVec3; 8]| c.iter().all(|&p| height(p) < -margin);
    if !((above(&ca) && below(&cb)) || (below(&ca) && above(&cb))) {
        return false;
    }
    // Coordinates along the edges through the dual basis of the parallelogram.
    let (uu, uv, vv) = (edge_u.dot(edge_u), edge_u.dot(edge_v), edge_v.dot(edge_v));
    let determinant = uu * vv - uv * uv;
    let (mu, mv) = (margin / uu.sqrt(), margin / vv.sqrt());
    ca.iter().all(|&p| {
        cb.iter().all(|&q| {
            let (hp, hq) = (height(p), height(q));
            let crossing = p + (q - p) * (hp / (hp - hq)) - origin;
            let (du, dv) = (crossing.dot(edge_u), crossing.dot(edge_v));
            let u = (vv * du - uv * dv) / determinant;
            let v = (uu * dv - uv * du) / determinant;
            u > mu && u < 1.0 - mu && v > mv && v < 1.0 - mv
        })
    })
}

/// The screens that may shade the light between patches, with the surfaces that may
/// stand between each pair of surfaces.
pub struct ScreenShading {
    /// Every surface's geometry.
    surfaces: Vec<Surface>,
    /// `s * surfaces + t` (`s <= t`) of the pairs some surface may stand between,
    /// ascending, and where their surfaces lie in `standing`.
    pairs: Vec<(u64, Range<u32>)>,
    /// The surfaces that may stand between each pair, ascending within a pair.
    standing: Vec<u32>,
    /// The hull tree of every surface that stands between two others.
    hulls: Vec<Option<HullTree>>,
}

impl std::fmt::Debug for ScreenShading {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScreenShading")
            .field("surfaces", &self.surfaces.len())
            .field("pairs", &self.pairs.len())
            .finish()
    }
}

/// Which side of a surface another surface's patch centres lie on.
#[derive(Clone, Copy, Default)]
struct Beside {
    /// All in front of the plane, or inside the ball or cylinder (within the tolerance).
    front: bool,
    /// All behind the plane (never for a curved surface).
    behind: bool,
}

impl ScreenShading {
    /// The screens of `patches` as blockers; `None` when no screen can stand between two
    /// patches (a single screen, or screens that all face one inside).
    pub fn build(patches: &PatchTable) -> Option<Self> {
        let count = patches.surfaces.len();
        let screen_of: Vec<usize> = patches.surfaces.iter().map(|s| s.screen).collect();
        if screen_of.iter().all(|&s| s == screen_of[0]) {
            return None;
        }
        let ranges: Vec<Range<usize>> = patches.surfaces.iter().map(|s| s.patch_range()).collect();
        let surfaces: Vec<Surface> = patches.surfaces.iter().map(|g| g.surface.clone()).collect();
        let beside = beside(patches, &ranges);
        let side = |s: usize, u: usize| beside[s * count + u];
        let boxes: Vec<Aabb> = ranges
            .iter()
            .map(|r| Aabb::of(patches.centres[r.clone()].iter().copied()))
            .collect();
        let mut hulls: Vec<Option<HullTree>> = (0..count).map(|_| None).collect();
        let mut stands = vec![false; count];
        let mut found: Vec<(u64, u32)> = Vec::new();
        for u in (0..count).filter(|&u| !ranges[u].is_empty()) {
            let flat = surfaces[u].is_planar();
            // A pair both in front or both behind is never crossed: so one of them is
            // not in front, and one (the same or the other) is not behind.
            let not_front: Vec<usize> = (0..count)
                .filter(|&s| !ranges[s].is_empty() && !side(s, u).front)
                .collect();
            for &s in &not_front {
                for t in (0..count).filter(|&t| !ranges[t].is_empty()) {
                    if (side(s, u).behind && side(t, u).behind) || (!side(t, u).front && t < s) {
                        continue;
                    }
                    let (low, high) = (s.min(t), s.max(t));
                    let own = u == low || u == high;
                    let one_screen =
                        screen_of[low] == screen_of[high] && screen_of[u] == screen_of[low];
                    if (own && flat) || (one_screen && !own) {
                        continue;
                    }
                    // A curved surface's own shell: the other end lies outside it.
                    if !own {
                        let shaft = Shaft::between(&boxes[low], &boxes[high]);
                        let hull = hulls[u]
                            .get_or_insert_with(|| HullTree::build(patches, ranges[u].clone()));
                        if !hull.meets(&shaft) {
                            continue;
                        }
                        stands[u] = true;
                    }
                    found.push(((low * count + high) as u64, u as u32));
                }
            }
        }
        if found.is_empty() {
            return None;
        }
        found.sort_unstable();
        found.dedup();
        let mut pairs: Vec<(u64, Range<u32>)> = Vec::new();
        let standing: Vec<u32> = found.iter().map(|&(_, u)| u).collect();
        for (i, &(key, _)) in found.iter().enumerate() {
            match pairs.last_mut() {
                Some((last, range)) if *last == key => range.end = i as u32 + 1,
                _ => pairs.push((key, i as u32..i as u32 + 1)),
            }
        }
        let hulls = hulls
            .into_iter()
            .zip(&stands)
            .map(|(hull, &stands)| hull.filter(|_| stands))
            .collect();
        Some(Self {
            surfaces,
            pairs,
            standing,
            hulls,
        })
    }

    /// The surfaces that may stand between a patch of `s` and a patch of `t`, ascending.
    fn between(&self, s: u32, t: u32) -> &[u32] {
        let key = u64::from(s.min(t)) * self.surfaces.len() as u64 + u64::from(s.max(t));
        match self.pairs.binary_search_by_key(&key, |(k, _)| *k) {
            Ok(i) => {
                let range = &self.pairs[i].1;
                &self.standing[range.start as usize..range.end as usize]
            }
            Err(_) => &[],
        }
    }

    /// Whether some screen may stand between a point of box `a` on the surfaces `sa` and a
    /// point of box `b` on the surfaces `sb`: `false` guarantees none does.
    pub fn may_shade(&self, a: &Aabb, sa: Range<u32>, b: &Aabb, sb: Range<u32>) -> bool {
        if sa.len() * sb.len() > PAIRS_TESTED {
            return true;
        }
        let inside = |bx: &Aabb, u: u32| {
            let surface = &self.surfaces[u as usize];
            bx.corners().iter().all(|&c| inside_solid(surface, c, 0.0))
        };
        let mut others: Vec<u32> = Vec::new();
        for s in sa {
            for t in sb.clone() {
                for &u in self.between(s, t) {
                    if self.is_curved(u) && (u == s || u == t) {
                        // Its own shell: from it to a box inside its ball or cylinder, a
                        // segment stays inside.
                        let far_side = if u == s { b } else { a };
                        if !inside(far_side, u) {
                            return true;
                        }
                        continue;
                    }
                    others.push(u);
                }
            }
        }
        if others.is_empty() {
            return false;
        }
        others.sort_unstable();
        others.dedup();
        let shaft = Shaft::between(a, b);
        others.iter().any(|&u| {
            self.hulls[u as usize]
                .as_ref()
                .is_none_or(|hull| hull.meets(&shaft))
        })
    }

    fn is_curved(&self, u: u32) -> bool {
        !self.surfaces[u as usize].is_planar()
    }

    /// Whether a screen stops every segment from a point of box `a` on the surfaces `sa`
    /// to a point of box `b` on the surfaces `sb`; `true` guarantees it (a sufficient
    /// test, not a necessary one): one flat surface lies across them all
    /// (`plane_hides`), or one box lies on a curved surface whose own shell hides the
    /// other (`shell_hides`).
    pub fn hides(&self, a: &Aabb, sa: Range<u32>, b: &Aabb, sb: Range<u32>) -> bool {
        if sa.len() * sb.len() > PAIRS_TESTED {
            return false;
        }
        let only = |range: &Range<u32>, u: u32| range.start == u && range.end == u + 1;
        let pairs: Vec<&[u32]> = sa
            .clone()
            .flat_map(|s| sb.clone().map(move |t| self.between(s, t)))
            .collect();
        let Some((first, rest)) = pairs.split_first() else {
            return false;
        };
        let reach = a.max.max(b.max).distance(a.min.min(b.min));
        first
            .iter()
            .filter(|u| rest.iter().all(|list| list.contains(u)))
            .any(|&u| match self.surfaces[u as usize] {
                Surface::Rectangle {
                    origin,
                    edge_u,
                    edge_v,
                } => plane_hides([origin, edge_u, edge_v], a, b, 1e-5 * reach),
                ref curved if only(&sa, u) => shell_hides(curved, b, reach),
                ref curved if only(&sb, u) => shell_hides(curved, a, reach),
                _ => false,
            })
    }

    /// Whether a screen blocks the segment between the centres of patches `x` and `y`.
    /// The ends are trimmed by a relative 1e-4, as for the occluders; a curved surface of
    /// the pair stops it by its own shell (`behind_own_shell`).
    pub fn blocked(&self, patches: &PatchTable, x: usize, y: usize) -> bool {
        let (s, t) = (patches.surface_of[x], patches.surface_of[y]);
        let (a, b) = (patches.centres[x], patches.centres[y]);
        self.between(s, t).iter().any(|&u| {
            let surface = &self.surfaces[u as usize];
            if u == s {
                behind_own_shell(surface, a, b)
            } else if u == t {
                behind_own_shell(surface, b, a)
            } else {
                crosses(surface, a, b)
            }
        })
    }
}

/// A hemisphere of radius 1 opening toward +Z (`columns` x `rows` patches) and, in its
/// rim's plane, a 4 m square floor (`per_metre`) facing into it: the floor's part outside
/// the dome sees only the shell's back. For the tests of the shell's own shadow.
#[cfg(test)]
pub(crate) fn dome_over_a_wide_floor(
    columns: u32,
    rows: u32,
    per_metre: f64,
) -> Vec<crate::geometry::PlacedScreen> {
    use crate::geometry::{PlacedScreen, Pose, ScreenShape};
    vec![
        PlacedScreen {
            name: "dome".into(),
            shape: ScreenShape::Dome {
                radius: 1.0,
                cap_angle: std::f64::consts::FRAC_PI_2,
                columns,
                rows,
            },
            pose: Pose::IDENTITY,
        },
        // Its face at z = 0, facing -Z.
        PlacedScreen::panel(
            "floor",
            (4.0, 4.0),
            per_metre,
            Pose {
                position: DVec3::new(0.0, -2.0, -1.0),
                rotation: glam::DQuat::from_rotation_y(std::f64::consts::PI),
            },
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CaveFaces, PlacedScreen, Pose, ScreenShape};

    /// A CAVE with a panel standing in it, turned a little.
    fn room_with_a_panel() -> PatchTable {
        let screen = |name: &str, (w, h, d), faces, per_metre, pose| PlacedScreen {
            name: name.into(),
            shape: ScreenShape::Cave {
                width: w,
                height: h,
                depth: d,
                faces,
                patches_per_metre: per_metre,
            },
            pose,
        };
        PatchTable::build(&[
            screen(
                "cave",
                (3.0, 2.5, 3.0),
                CaveFaces {
                    ceiling: false,
                    ..CaveFaces::ALL
                },
                4.0,
                Pose::IDENTITY,
            ),
            screen(
                "panel",
                (1.0, 1.2, 1.0),
                CaveFaces::FRONT,
                5.0,
                Pose::from_position_ypr_deg(DVec3::new(0.2, 0.5, -0.5), DVec3::new(20.0, 0.0, 0.0)),
            ),
        ])
    }

    /// Where the cluster tests say no screen stands between two groups of patches, no
    /// segment between them is blocked, and where they say a screen hides one group from
    /// the other, every segment is. Returns how many segments were blocked, how many
    /// groups cleared and how many groups (of more than one patch) hidden.
    fn clusters_against_segments(patches: &PatchTable) -> (usize, usize, usize) {
        let shading = ScreenShading::build(patches).expect("a screen stands between others");
        let n = patches.len();
        let group = |start: usize, len: usize| {
            let range = start..(start + len).min(n);
            let surfaces = patches.surface_of[range.start]..patches.surface_of[range.end - 1] + 1;
            let bounds = Aabb::of(patches.centres[range.clone()].iter().copied());
            (range, bounds, surfaces)
        };
        let (mut blocked, mut cleared, mut hidden) = (0, 0, 0);
        for len in [1, 3] {
            for start in (0..n).step_by(len) {
                let (xs, a, sa) = group(start, len);
                for other in (0..n).step_by(len * 3) {
                    let (ys, b, sb) = group(other, len);
                    let may = shading.may_shade(&a, sa.clone(), &b, sb.clone());
                    let hides = shading.hides(&a, sa.clone(), &b, sb.clone());
                    assert!(may || !hides);
                    cleared += usize::from(!may);
                    hidden += usize::from(hides && len > 1);
                    for x in xs.clone() {
                        for y in ys.clone() {
                            let hit = shading.blocked(patches, x, y);
                            blocked += usize::from(hit);
                            assert!(may || !hit, "patches {x} and {y}: cleared, yet blocked");
                            assert!(!hides || hit, "patches {x} and {y}: hidden, yet open");
                        }
                    }
                }
            }
        }
        (blocked, cleared, hidden)
    }

    /// The cluster tests never contradict the segments: for a panel in a room (a flat
    /// screen hiding one group from another), and for a dome over a wider floor (the
    /// dome's own shell hiding the floor outside it).
    #[test]
    fn the_cluster_tests_never_contradict_the_segments() {
        let (blocked, cleared, hidden) = clusters_against_segments(&room_with_a_panel());
        assert!(
            blocked > 100 && cleared > 100 && hidden > 100,
            "room: {blocked} blocked, {cleared} cleared, {hidden} groups hidden"
        );
        let (blocked, _, hidden) =
            clusters_against_segments(&PatchTable::build(&dome_over_a_wide_floor(24, 8, 6.0)));
        assert!(
            blocked > 100 && hidden > 100,
            "dome: {blocked} blocked, {hidden} groups hidden"
        );
    }

    /// A hull tree's leaf points hold every point of their curved patches, not only their
    /// corners: on a shallow dome of few columns the rim's latitude arcs bulge far past
    /// the corners' box (7.5 mm beyond it at R = 5 m, 20 degrees, 18 columns).
    #[test]
    fn hull_trees_hold_every_point_of_their_curved_patches() {
        let shapes = [
            ScreenShape::Dome {
                radius: 5.0,
                cap_angle: 20f64.to_radians(),
                columns: 18,
                rows: 10,
            },
            ScreenShape::Dome {
                radius: 1.0,
                cap_angle: 30f64.to_radians(),
                columns: 8,
                rows: 4,
            },
            ScreenShape::Cylinder {
                radius: 2.0,
                height: 1.0,
                angle: 3.0,
                columns: 5,
                rows: 2,
            },
        ];
        let poses = [
            Pose::IDENTITY,
            Pose::from_position_ypr_deg(DVec3::new(0.4, -1.0, 0.2), DVec3::new(10.0, 35.0, -50.0)),
        ];
        for shape in shapes {
            for pose in poses {
                let screen = PlacedScreen {
                    name: "curved".into(),
                    shape: shape.clone(),
                    pose,
                };
                let patches = PatchTable::build(&[screen]);
                for x in 0..patches.len() {
                    let surface = &patches.surface(x).surface;
                    let [u0, u1, v0, v1] = patches.cells[x];
                    let mut points = Vec::new();
                    hull_points(&patches, &[x], &mut points);
                    let hull = Aabb::of(points);
                    for i in 0..=16 {
                        for j in 0..=16 {
                            let (s, t) = (f64::from(i) / 16.0, f64::from(j) / 16.0);
                            let p = surface.point(u0 + s * (u1 - u0), v0 + t * (v1 - v0));
                            assert!(
                                p.position.cmpge(hull.min).all()
                                    && p.position.cmple(hull.max).all(),
                                "{shape:?}: patch {x} at ({s}, {t}) lies outside its hull"
                            );
                        }
                    }
                }
            }
        }
    }

    /// The panel stands between the CAVE's faces, never between the CAVE and itself.
    #[test]
    fn a_screen_never_shades_its_own_light() {
        let patches = room_with_a_panel();
        let shading = ScreenShading::build(&patches).unwrap();
        let panel = patches.surfaces.len() - 1;
        for s in 0..patches.surfaces.len() {
            for t in 0..patches.surfaces.len() {
                let between = shading.between(s as u32, t as u32);
                assert!(!between.contains(&(s as u32)) && !between.contains(&(t as u32)));
                if s != panel && t != panel {
                    assert!(between.iter().all(|&u| u as usize == panel), "{s}, {t}");
                }
            }
        }
        // Left wall to right wall: the panel is in the way.
        let named = |name: &str| {
            patches
                .surfaces
                .iter()
                .position(|g| g.name == name)
                .unwrap()
        };
        let (left, right) = (named("cave/left"), named("cave/right"));
        assert_eq!(shading.between(left as u32, right as u32), [panel as u32]);
    }
}
