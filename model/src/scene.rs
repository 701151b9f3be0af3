//! The collision scene shared by planner and plant: the arm's bodies (a capsule per link, the
//! base column, the camera box), static oriented obstacle boxes and an optional floor, plus the
//! line-of-sight ray casts from the camera centre to the target corners (issue 2; the thesis,
//! Sec. 3.5.2, only says "collision checking"). parry3d supplies the shapes, GJK for box-box,
//! segment-segment closest points and the ray casts; capsule-box and the floor are closed forms.
//!
//! ## Bodies at a configuration `q` (all from [`Robot::link_frames`])
//! - **Base column** ([`Body::Base`]): capsule from the origin of frame 0 to the origin of frame 1,
//!   radius [`Robot::base_radius`].
//! - **Links** ([`Body::Link`]`(i)`): one capsule per `robot.links[i]`, the segment between the
//!   origins of `from_frame` and `to_frame`, radius `radius`. Entries whose frame index is above 5
//!   are skipped ([`Scene::check_robot`] reports them).
//! - **Camera** ([`Body::Camera`]): the box [`Robot::camera_body`], posed at
//!   `0T_5 * Translation(center)` (frame 5's axes).
//!
//! ## Checked pairs
//! 1. **Floor** (when `floor_z` is set; the half-space `z >= floor_z` is free): every link capsule
//!    and the camera box. The base column is never checked against the floor (it stands on it).
//!    Closed form: capsule `min(z_a, z_b) - r - floor_z`, box `min vertex z - floor_z`.
//! 2. **Self collision**, only between bodies that share no joint:
//!    - camera box vs base column;
//!    - camera box vs every link with `to_frame <= 2` (for `crs-a255`: the upper arm, `links[0]`);
//!    - base column vs every link with `from_frame >= 2` (for `crs-a255`: forearm `links[1]` and
//!      hand `links[2]`).
//!
//!    Not checked: neighbours along the chain (base-upper arm, upper arm-forearm,
//!    forearm-hand, hand-camera) and, by choice, upper arm-hand (never within reach inside the
//!    `crs-a255` limits: 0 of 100 000 random `q`) and forearm-camera (the forearm capsule's end
//!    cap around the wrist, r = 35 mm, meets the camera box 50.8 mm out once the wrist pitches
//!    back ~25 deg, 39 % of random `q`: an artefact of the capsule, not a real collision).
//! 3. **Obstacles**: every body (base column, links, camera) against every obstacle box.
//!
//! Bodies touching (distance exactly 0) count as in contact.
//!
//! ## Speed
//! [`Scene::new`] precomputes each obstacle's cuboid, inverse rotation and bounding radius. Each
//! body-box pair first takes a cheap lower bound (the body's AABB in the box frame against the
//! box, and a bounding-sphere bound) and is only measured exactly when that bound does not already
//! decide the question (contact test: bound > 0; clearance: bound >= the smallest distance so
//! far). Exact measures: capsule-box in closed form (segment against the box in the box frame,
//! a convex piecewise quadratic in the segment parameter, minus the radius), capsule-capsule in
//! closed form (parry's segment-segment closest points), box-box (camera against an obstacle) by
//! parry's GJK.
//!
//! ## Conservative distances
//! parry's GJK stops when its upper and lower bounds agree to ~5e-8 relative and reports the upper
//! bound. The GJK distance is replaced by the separation of the two boxes along the returned axis
//! (two support-point evaluations), a certified lower bound on the true distance that equals it
//! when GJK converged. [`Scene::clearance`] is therefore never larger than the true clearance (up
//! to rounding, ~1e-15 m), which the planner's clearance-bounded edge check needs.

use crate::robot::Robot;
use crate::{ModelError, Vec5, N_JOINTS};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::query::details::closest_points_segment_segment_with_locations_nD;
use parry3d_f64::query::gjk::{self, CSOPoint, GJKResult, VoronoiSimplex};
use parry3d_f64::query::{Ray, RayCast};
use parry3d_f64::shape::{Cuboid, Segment, SupportMap};

/// How far short of a target corner the occlusion ray stops (m): 0.1 mm.
///
/// Large enough that a corner lying on a box face (or a rounding error of ~1e-9 m inside it) is
/// not reported as occluded by its support, for rays down to a grazing angle of ~1e-4 rad to
/// that face; small enough that any real occluder (the thinnest we model is a 2 mm plate) between
/// the camera and the corner is still hit.
pub const OCCLUSION_EPSILON_M: f64 = 1e-4;

/// An oriented box (OBB) obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Box frame in the base frame: the box is `[-h, h]` in its own frame.
    pub pose: Isometry3<f64>,
    /// Half extents along the box's own x, y, z axes (m), all >= 0.
    pub half_extents: Vector3<f64>,
}

impl Obstacle {
    /// A box centred at `center` (base frame, m), turned by `rotation` (box axes in the base
    /// frame), with `half_extents` (m) along its own axes. Negative half extents are taken by
    /// absolute value.
    pub fn new(
        center: Point3<f64>,
        half_extents: Vector3<f64>,
        rotation: UnitQuaternion<f64>,
    ) -> Self {
        Obstacle {
            pose: Isometry3::from_parts(Translation3::from(center.coords), rotation),
            half_extents: half_extents.abs(),
        }
    }

    /// The 8 corners in the base frame. Vertex `k` has local coordinates `(sx hx, sy hy, sz hz)`
    /// with `sx = +1` if bit 0 of `k` is set else `-1`, `sy` from bit 1, `sz` from bit 2.
    pub fn vertices(&self) -> [Point3<f64>; 8] {
        let h = self.half_extents;
        std::array::from_fn(|k| {
            let s = |bit: usize| if k & (1 << bit) != 0 { 1.0 } else { -1.0 };
            self.pose * Point3::new(s(0) * h.x, s(1) * h.y, s(2) * h.z)
        })
    }
}

/// One body of the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Body {
    /// The base column (frame 0 to frame 1).
    Base,
    /// `robot.links[i]`.
    Link(usize),
    /// The camera box.
    Camera,
}

/// A checked pair of bodies: the first contact found ([`Scene::first_contact`], in the check order
/// of the module docs: floor, self, obstacles; not the deepest one), or the nearest pair
/// ([`Scene::nearest`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Contact {
    /// `body` touches `obstacles[obstacle]`.
    Obstacle { body: Body, obstacle: usize },
    /// `body` reaches below the floor.
    Floor { body: Body },
    /// Two bodies of the arm touch.
    SelfCollision { a: Body, b: Body },
}

impl std::fmt::Display for Body {
    /// `base`, `link i`, `camera`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Body::Base => f.write_str("base"),
            Body::Link(i) => write!(f, "link {i}"),
            Body::Camera => f.write_str("camera"),
        }
    }
}

impl std::fmt::Display for Contact {
    /// The two bodies, e.g. `camera vs obstacle 0`, `link 1 vs floor`, `camera vs base`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Contact::Obstacle { body, obstacle } => write!(f, "{body} vs obstacle {obstacle}"),
            Contact::Floor { body } => write!(f, "{body} vs floor"),
            Contact::SelfCollision { a, b } => write!(f, "{a} vs {b}"),
        }
    }
}

/// Precomputed data of one obstacle.
#[derive(Debug, Clone)]
struct BoxShape {
    cuboid: Cuboid,
    pose: Isometry3<f64>,
    inv_pose: Isometry3<f64>,
    /// World-to-box rotation `R^T`.
    rot_t: Matrix3<f64>,
    center: Vector3<f64>,
    /// Bounding-sphere radius `|h|`.
    radius: f64,
}

impl BoxShape {
    fn new(o: &Obstacle) -> Self {
        let h = o.half_extents.abs();
        BoxShape {
            cuboid: Cuboid::new(h),
            pose: o.pose,
            inv_pose: o.pose.inverse(),
            rot_t: o.pose.rotation.to_rotation_matrix().matrix().transpose(),
            center: o.pose.translation.vector,
            radius: h.norm(),
        }
    }
}

/// A capsule in the base frame.
#[derive(Debug, Clone, Copy)]
struct Cap {
    a: Point3<f64>,
    b: Point3<f64>,
    r: f64,
}

/// The camera box in the base frame at one `q`.
#[derive(Debug, Clone)]
struct CamBox {
    cuboid: Cuboid,
    pose: Isometry3<f64>,
    /// World-to-box rotation `R^T`.
    rot_t: Matrix3<f64>,
    center: Vector3<f64>,
    radius: f64,
}

/// The collision scene: obstacles and floor, with precomputed shapes.
///
/// The public fields are for reading; the queries use the copies [`Scene::new`] precomputed, so
/// build a new `Scene` to change the obstacles.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The obstacle boxes, as given to [`Scene::new`].
    pub obstacles: Vec<Obstacle>,
    /// Height of the floor (m, base frame), or `None` for no floor.
    pub floor_z: Option<f64>,
    boxes: Vec<BoxShape>,
}

/// What a scan over the pairs is for.
#[derive(Clone, Copy, PartialEq)]
enum Mode {
    /// Stop at the first pair in contact.
    Contact,
    /// Smallest distance; stop at the first contact.
    Clearance,
}

/// Result of a scan: smallest distance seen (a lower bound once pruned pairs are counted) and
/// the first contact.
struct Scan {
    best: f64,
    contact: Option<Contact>,
    /// The pair whose distance is `best`.
    nearest: Option<Contact>,
}

impl Scan {
    /// The cut-off below which a pair must be evaluated exactly.
    fn cutoff(&self, mode: Mode) -> f64 {
        match mode {
            Mode::Contact => 0.0,
            Mode::Clearance => self.best,
        }
    }

    /// Records a pair's distance; true when the scan is over (a contact). NaN counts as contact.
    fn record(&mut self, d: f64, contact: Contact) -> bool {
        if d <= 0.0 || d.is_nan() {
            self.best = if d.is_nan() { 0.0 } else { d };
            self.contact = Some(contact);
            self.nearest = Some(contact);
            return true;
        }
        if d < self.best {
            self.best = d;
            self.nearest = Some(contact);
        }
        false
    }
}

impl Scene {
    /// A scene with these obstacles and, if `floor_z` is given, the floor `z = floor_z` (free
    /// space above it).
    pub fn new(obstacles: Vec<Obstacle>, floor_z: Option<f64>) -> Self {
        let boxes = obstacles.iter().map(BoxShape::new).collect();
        Scene {
            obstacles,
            floor_z,
            boxes,
        }
    }

    /// Checks the robot's collision geometry: link frame indices within 0..=5, radii and camera
    /// half extents finite and >= 0. The queries skip links with bad frame indices instead of
    /// panicking; call this once where the robot is built.
    pub fn check_robot(robot: &Robot) -> Result<(), ModelError> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        for (i, l) in robot.links.iter().enumerate() {
            if l.from_frame > N_JOINTS || l.to_frame > N_JOINTS {
                return Err(ModelError::Robot(format!(
                    "links[{i}]: frame indices must be 0..=5"
                )));
            }
            if !ok(l.radius) {
                return Err(ModelError::Robot(format!(
                    "links[{i}].radius must be finite and >= 0"
                )));
            }
        }
        if !ok(robot.base_radius) {
            return Err(ModelError::Robot(
                "base_radius must be finite and >= 0".into(),
            ));
        }
        let cb = &robot.camera_body;
        if !cb.half_extents.iter().all(|&v| ok(v)) || !cb.center.iter().all(|v| v.is_finite()) {
            return Err(ModelError::Robot(
                "camera_body half extents must be finite and >= 0".into(),
            ));
        }
        Ok(())
    }

    /// The first contact of the arm at `q` (order: floor, self collision, obstacles; see the
    /// module docs), or `None` when it is free. A non-finite `q` is reported as a contact.
    pub fn first_contact(&self, robot: &Robot, q: &Vec5) -> Option<Contact> {
        self.scan(robot, q, Mode::Contact).contact
    }

    /// True when any checked pair touches at `q`.
    pub fn collides(&self, robot: &Robot, q: &Vec5) -> bool {
        self.first_contact(robot, q).is_some()
    }

    /// The smallest distance (m) between any checked pair at `q`: `> 0` exactly when
    /// [`Scene::collides`] is false, `<= 0` in contact (the scan stops at the first contact and
    /// the value is then not a penetration depth). Never above the true clearance (module docs).
    /// Finite for finite `q` (the camera against the base column is always checked). The base
    /// column and the links between frames 0 and 1 against an obstacle count only when in
    /// contact: they do not move, so that distance says nothing about a motion, and a box a few
    /// millimetres from the base would otherwise put every configuration inside the margins.
    ///
    /// Using it to bound a motion: the base column does not move (frames 0 and 1 stay put when
    /// `a1 = 0`, as [`Robot::check_structure`] requires; `q1` only spins it about its own axis), the obstacles and floor are static, so for every pair
    /// but one, nothing can start touching while every body point moves less than the clearance.
    /// The exception is camera vs upper arm, where both bodies move: bound their relative
    /// displacement (in the upper arm's frame the camera moves only through `q3..q5`), or
    /// simply keep every point's displacement below half the clearance.
    pub fn clearance(&self, robot: &Robot, q: &Vec5) -> f64 {
        self.scan(robot, q, Mode::Clearance).best
    }

    /// [`Scene::clearance`] and the pair of bodies that has it (the first contact when the scan
    /// met one); `None` only for a scene with no checked pair.
    pub fn nearest(&self, robot: &Robot, q: &Vec5) -> (f64, Option<Contact>) {
        let s = self.scan(robot, q, Mode::Clearance);
        (s.best, s.nearest)
    }

    /// The first obstacle (nearest the eye) that the segment from `eye` to `corner` passes
    /// through, the segment stopping [`OCCLUSION_EPSILON_M`] short of `corner`. An eye inside a
    /// box is occluded by it; a corner closer than the epsilon is never occluded. Boxes are solid.
    pub fn occluder(&self, eye: &Point3<f64>, corner: &Point3<f64>) -> Option<usize> {
        let dir = corner - eye;
        let len = dir.norm();
        if len <= OCCLUSION_EPSILON_M || len.is_nan() {
            return None;
        }
        let ray = Ray::new(*eye, dir / len);
        let max_toi = len - OCCLUSION_EPSILON_M;
        let mut best: Option<(usize, f64)> = None;
        for (i, b) in self.boxes.iter().enumerate() {
            // bounding-sphere early-out: distance from the box centre to the ray segment
            let c = b.center - eye.coords;
            let t = c.dot(&ray.dir).clamp(0.0, max_toi);
            if (c - ray.dir * t).norm_squared() > b.radius * b.radius {
                continue;
            }
            let limit = best.map_or(max_toi, |(_, toi)| toi);
            if let Some(toi) = b.cuboid.cast_ray(&b.pose, &ray, limit, true) {
                if best.is_none_or(|(_, t)| toi < t) {
                    best = Some((i, toi));
                }
            }
        }
        best.map(|(i, _)| i)
    }

    fn scan(&self, robot: &Robot, q: &Vec5, mode: Mode) -> Scan {
        let frames = robot.link_frames(q);
        let mut s = Scan {
            best: f64::INFINITY,
            contact: None,
            nearest: None,
        };
        let origin = |i: usize| -> Option<Point3<f64>> {
            frames.get(i).map(|f| Point3::from(f.translation.vector))
        };
        let link_cap = |i: usize| -> Option<Cap> {
            let l = robot.links[i];
            Some(Cap {
                a: origin(l.from_frame)?,
                b: origin(l.to_frame)?,
                r: l.radius,
            })
        };
        let base = Cap {
            a: Point3::from(frames[0].translation.vector),
            b: Point3::from(frames[1].translation.vector),
            r: robot.base_radius,
        };
        let cam = {
            let cb = &robot.camera_body;
            let pose = frames[N_JOINTS] * Translation3::from(cb.center);
            let h = cb.half_extents.abs();
            CamBox {
                cuboid: Cuboid::new(h),
                rot_t: pose.rotation.to_rotation_matrix().matrix().transpose(),
                center: pose.translation.vector,
                pose,
                radius: h.norm(),
            }
        };
        let n_links = robot.links.len();

        // 1. floor
        if let Some(fz) = self.floor_z {
            for i in 0..n_links {
                if let Some(c) = link_cap(i) {
                    let d = c.a.z.min(c.b.z) - c.r - fz;
                    if s.record(
                        d,
                        Contact::Floor {
                            body: Body::Link(i),
                        },
                    ) {
                        return s;
                    }
                }
            }
            // min vertex z: centre z - sum_i |R_zi| h_i (row z of R = column z of R^T)
            let h = cam.cuboid.half_extents;
            let col = cam.rot_t.column(2);
            let d =
                cam.center.z - col[0].abs() * h.x - col[1].abs() * h.y - col[2].abs() * h.z - fz;
            if s.record(d, Contact::Floor { body: Body::Camera }) {
                return s;
            }
        }

        // 2. self collision
        let d = cam_capsule(&cam, &base, s.cutoff(mode));
        if s.record(
            d,
            Contact::SelfCollision {
                a: Body::Camera,
                b: Body::Base,
            },
        ) {
            return s;
        }
        for (i, l) in robot.links.iter().enumerate() {
            if l.to_frame <= 2 {
                if let Some(c) = link_cap(i) {
                    let d = cam_capsule(&cam, &c, s.cutoff(mode));
                    if s.record(
                        d,
                        Contact::SelfCollision {
                            a: Body::Camera,
                            b: Body::Link(i),
                        },
                    ) {
                        return s;
                    }
                }
            }
        }
        for (i, l) in robot.links.iter().enumerate() {
            if l.from_frame >= 2 {
                if let Some(c) = link_cap(i) {
                    let d = capsule_capsule(&base, &c);
                    if s.record(
                        d,
                        Contact::SelfCollision {
                            a: Body::Link(i),
                            b: Body::Base,
                        },
                    ) {
                        return s;
                    }
                }
            }
        }

        // 3. obstacles; the base column and the links between frames 0 and 1 do not move, so
        // against an obstacle they count only in contact (no margin can apply to them)
        for (k, b) in self.boxes.iter().enumerate() {
            let d = box_capsule(b, &base, s.cutoff(mode));
            if d <= 0.0
                && s.record(
                    d,
                    Contact::Obstacle {
                        body: Body::Base,
                        obstacle: k,
                    },
                )
            {
                return s;
            }
            for i in 0..n_links {
                if let Some(c) = link_cap(i) {
                    let d = box_capsule(b, &c, s.cutoff(mode));
                    if robot.links[i].to_frame <= 1 && d > 0.0 {
                        continue;
                    }
                    if s.record(
                        d,
                        Contact::Obstacle {
                            body: Body::Link(i),
                            obstacle: k,
                        },
                    ) {
                        return s;
                    }
                }
            }
            let d = box_cam(b, &cam, s.cutoff(mode));
            if s.record(
                d,
                Contact::Obstacle {
                    body: Body::Camera,
                    obstacle: k,
                },
            ) {
                return s;
            }
        }
        s
    }
}

/// Distance from a capsule to an obstacle box, or a lower bound of it that exceeds `cutoff`.
fn box_capsule(b: &BoxShape, c: &Cap, cutoff: f64) -> f64 {
    let a = Point3::from(b.rot_t * (c.a.coords - b.center));
    let e = Point3::from(b.rot_t * (c.b.coords - b.center));
    segment_box_local(&a, &e, c.r, &b.cuboid, b.radius, cutoff)
}

/// Distance from a capsule to the camera box, or a lower bound of it that exceeds `cutoff`.
fn cam_capsule(cam: &CamBox, c: &Cap, cutoff: f64) -> f64 {
    let a = Point3::from(cam.rot_t * (c.a.coords - cam.center));
    let e = Point3::from(cam.rot_t * (c.b.coords - cam.center));
    segment_box_local(&a, &e, c.r, &cam.cuboid, cam.radius, cutoff)
}

/// Distance between the capsule `(a, e, r)` and the cuboid, both in the cuboid's frame, or a lower
/// bound of it that exceeds `cutoff`. `bound_r` is the cuboid's bounding-sphere radius.
fn segment_box_local(
    a: &Point3<f64>,
    e: &Point3<f64>,
    r: f64,
    cuboid: &Cuboid,
    bound_r: f64,
    cutoff: f64,
) -> f64 {
    let h = &cuboid.half_extents;
    // AABB of the capsule against the box
    let lo = a.coords.inf(&e.coords).add_scalar(-r);
    let hi = a.coords.sup(&e.coords).add_scalar(r);
    let gap = Vector3::from_fn(|i, _| (lo[i] - h[i]).max(-h[i] - hi[i]).max(0.0));
    let mut lb = gap.norm();
    if lb > cutoff {
        return lb;
    }
    // bounding sphere of the box against the segment
    lb = lb.max(point_segment_distance(&Point3::origin(), a, e) - bound_r - r);
    if lb > cutoff {
        return lb;
    }
    segment_aabb_sq_distance(&a.coords, &e.coords, h).sqrt() - r
}

/// Squared distance between the segment `a e` and the box `[-h, h]` (closed form). The squared
/// distance of `a + t (e - a)` to the box is a convex piecewise quadratic in `t`, with breaks
/// where a coordinate crosses a face plane; its minimum is the smallest of the clamped vertex of
/// each piece, each evaluated directly at its point (no cancellation near contact).
fn segment_aabb_sq_distance(a: &Vector3<f64>, e: &Vector3<f64>, h: &Vector3<f64>) -> f64 {
    let d = e - a;
    let mut ts = [0.0f64; 8];
    let mut n = 1;
    for i in 0..3 {
        if d[i] != 0.0 {
            for s in [-h[i], h[i]] {
                let t = (s - a[i]) / d[i];
                if t > 0.0 && t < 1.0 {
                    ts[n] = t;
                    n += 1;
                }
            }
        }
    }
    ts[n] = 1.0;
    n += 1;
    // insertion sort of the (at most 6) interior breaks
    for k in 2..n - 1 {
        let mut j = k;
        while j > 1 && ts[j - 1] > ts[j] {
            ts.swap(j - 1, j);
            j -= 1;
        }
    }
    let sq_at = |t: f64| -> f64 {
        let x = a + d * t;
        (0..3)
            .map(|i| {
                let o = (x[i].abs() - h[i]).max(0.0);
                o * o
            })
            .sum()
    };
    let mut best = f64::INFINITY;
    for k in 0..n - 1 {
        let (t0, t1) = (ts[k], ts[k + 1]);
        let tm = 0.5 * (t0 + t1);
        // the quadratic of this piece: axes outside the slab at its middle
        let (mut qa, mut qb) = (0.0, 0.0);
        for i in 0..3 {
            let x = a[i] + tm * d[i];
            let face = if x > h[i] {
                h[i]
            } else if x < -h[i] {
                -h[i]
            } else {
                continue;
            };
            qa += d[i] * d[i];
            qb += (a[i] - face) * d[i];
        }
        let t = if qa > 0.0 {
            (-qb / qa).clamp(t0, t1)
        } else {
            t0
        };
        best = best.min(sq_at(t));
        if best == 0.0 {
            break;
        }
    }
    best
}

/// Distance between an obstacle box and the camera box, or a lower bound that exceeds `cutoff`.
fn box_cam(b: &BoxShape, cam: &CamBox, cutoff: f64) -> f64 {
    // the camera's bounding sphere against the obstacle (in the obstacle frame)
    let c = b.rot_t * (cam.center - b.center);
    let h = &b.cuboid.half_extents;
    let out = Vector3::from_fn(|i, _| (c[i].abs() - h[i]).max(0.0));
    let lb = out.norm() - cam.radius;
    if lb > cutoff {
        return lb;
    }
    let pos12 = b.inv_pose * cam.pose;
    let dir = -pos12.translation.vector;
    gjk_lower_distance(&pos12, &b.cuboid, &cam.cuboid, &dir)
}

/// Distance between two capsules (closed form, Ericson's segment-segment closest points).
fn capsule_capsule(c1: &Cap, c2: &Cap) -> f64 {
    let (l1, l2) = closest_points_segment_segment_with_locations_nD((&c1.a, &c1.b), (&c2.a, &c2.b));
    let p1 = Segment::new(c1.a, c1.b).point_at(&l1);
    let p2 = Segment::new(c2.a, c2.b).point_at(&l2);
    (p1 - p2).norm() - c1.r - c2.r
}

fn point_segment_distance(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

/// GJK distance between `g1` (at the identity) and `g2` (at `pos12`), replaced by the shapes'
/// separation along the GJK axis: a certified lower bound (module docs). 0 when they intersect
/// or GJK fails. `dir` is the initial search direction (from `g2` towards `g1`).
fn gjk_lower_distance<G1, G2>(pos12: &Isometry3<f64>, g1: &G1, g2: &G2, dir: &Vector3<f64>) -> f64
where
    G1: SupportMap,
    G2: SupportMap,
{
    let dir = if dir.norm_squared() > 1e-30 {
        *dir
    } else {
        Vector3::x()
    };
    let mut simplex = VoronoiSimplex::new();
    simplex.reset(CSOPoint::from_shapes(pos12, g1, g2, &dir));
    match gjk::closest_points(pos12, g1, g2, f64::MAX, true, &mut simplex) {
        GJKResult::ClosestPoints(p1, p2, _) => {
            let d = p2 - p1;
            let dist = d.norm();
            if dist <= 0.0 || dist.is_nan() {
                return 0.0;
            }
            let n = d / dist;
            // separation along n: min over g2 of n.x minus max over g1 of n.x
            let max1 = n.dot(&g1.local_support_point(&n).coords);
            let min2 = n.dot(&g2.support_point(pos12, &-n).coords);
            (min2 - max1).min(dist)
        }
        _ => 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_box_distance_matches_hand_values() {
        let cuboid = Cuboid::new(Vector3::new(0.1, 0.2, 0.3));
        let r = cuboid.half_extents.norm();
        // a segment parallel to the x face, 0.05 outside it, radius 0.01
        let a = Point3::new(0.15, -0.1, 0.0);
        let b = Point3::new(0.15, 0.1, 0.0);
        let d = segment_box_local(&a, &b, 0.01, &cuboid, r, 0.0);
        assert!((d - 0.04).abs() < 1e-12, "{d}");
        // diagonal from the (x, y) edge: closest point (0.2, 0.3, 0) to the edge (0.1, 0.2, z)
        let a = Point3::new(0.2, 0.3, -0.1);
        let b = Point3::new(0.2, 0.3, 0.1);
        let d = segment_box_local(&a, &b, 0.0, &cuboid, r, f64::INFINITY);
        assert!((d - 0.02f64.sqrt()).abs() < 1e-12, "{d}");
        // touching at the radius, and 1 mm off
        let a = Point3::new(0.0, 0.0, 0.35);
        let b = Point3::new(0.0, 0.0, 0.5);
        assert!(segment_box_local(&a, &b, 0.05, &cuboid, r, 0.0) <= 0.0);
        assert!((segment_box_local(&a, &b, 0.049, &cuboid, r, 0.0) - 0.001).abs() < 1e-12);
        // piercing
        let a = Point3::new(-1.0, 0.0, 0.0);
        let b = Point3::new(1.0, 0.0, 0.0);
        assert!(segment_box_local(&a, &b, 0.0, &cuboid, r, 0.0) <= 0.0);
    }

    /// Ternary search on the convex distance along the segment, against the closed form and
    /// against parry's GJK (segment vs cuboid).
    #[test]
    fn segment_box_closed_form_matches_oracle_and_gjk() {
        let h = Vector3::new(0.1, 0.05, 0.2);
        let cuboid = Cuboid::new(h);
        let point_box =
            |p: &Vector3<f64>| Vector3::from_fn(|i, _| (p[i].abs() - h[i]).max(0.0)).norm();
        // a small deterministic generator (no dev-dependency needed here)
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 0.8 - 0.4
        };
        for checked in 0..2000 {
            let a = Vector3::new(next(), next(), next());
            let mut e = Vector3::new(next(), next(), next());
            if checked % 7 == 0 {
                e = a; // degenerate segments too
            }
            if checked % 5 == 0 {
                e.x = a.x; // axis-parallel components
            }
            let f = |t: f64| point_box(&(a + (e - a) * t));
            let (mut lo, mut hi) = (0.0f64, 1.0f64);
            for _ in 0..200 {
                let m1 = lo + (hi - lo) / 3.0;
                let m2 = hi - (hi - lo) / 3.0;
                if f(m1) < f(m2) {
                    hi = m2;
                } else {
                    lo = m1;
                }
            }
            let oracle = f(0.5 * (lo + hi)).min(f(0.0)).min(f(1.0));
            let closed = segment_aabb_sq_distance(&a, &e, &h).sqrt();
            assert!(
                (closed - oracle).abs() < 1e-12,
                "{a} {e}: {closed} vs {oracle}"
            );
            let seg = Segment::new(Point3::from(a), Point3::from(e));
            let gjk = parry3d_f64::query::distance(
                &Isometry3::identity(),
                &cuboid,
                &Isometry3::identity(),
                &seg,
            )
            .unwrap();
            assert!(
                (closed - gjk).abs() < 1e-9,
                "{a} {e}: {closed} vs gjk {gjk}"
            );
        }
    }

    #[test]
    fn gjk_lower_bound_is_exact_for_boxes() {
        let c1 = Cuboid::new(Vector3::new(0.1, 0.2, 0.3));
        let c2 = Cuboid::new(Vector3::new(0.05, 0.05, 0.05));
        // face-face: 0.1 apart along x
        let pos = Isometry3::translation(0.25, 0.0, 0.0);
        let d = gjk_lower_distance(&pos, &c1, &c2, &-pos.translation.vector);
        assert!((d - 0.1).abs() < 1e-12, "{d}");
        // edge-edge: c2's (-x, -y) edge facing c1's (+x, +y) edge along the diagonal; then c2
        // turned 90 deg about the diagonal, so that its edge crosses c1's
        let rot = UnitQuaternion::identity();
        let r2 = 0.05 * std::f64::consts::SQRT_2;
        let off = 0.03;
        let dir = Vector3::new(1.0, 1.0, 0.0).normalize();
        let center = Vector3::new(0.1, 0.2, 0.0) + dir * (off + r2);
        let pos = Isometry3::from_parts(center.into(), rot);
        let d = gjk_lower_distance(&pos, &c1, &c2, &-center);
        assert!((d - off).abs() < 1e-12, "{d}");
        let turn = UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(dir),
            std::f64::consts::FRAC_PI_2,
        );
        // the turn keeps c2's edge centre line on the diagonal: still `off` away
        let pos = Isometry3::from_parts(center.into(), turn);
        let d = gjk_lower_distance(&pos, &c1, &c2, &-center);
        assert!((d - off).abs() < 1e-12, "{d}");
        // overlapping
        let pos = Isometry3::translation(0.1, 0.0, 0.0);
        assert_eq!(
            gjk_lower_distance(&pos, &c1, &c2, &-pos.translation.vector),
            0.0
        );
    }

    #[test]
    fn lower_bound_returned_only_above_cutoff() {
        let cuboid = Cuboid::new(Vector3::new(0.1, 0.1, 0.1));
        let r = cuboid.half_extents.norm();
        let a = Point3::new(1.0, 1.0, 1.0);
        let b = Point3::new(1.0, 1.0, 2.0);
        let exact = (3.0f64 * 0.81).sqrt();
        let pruned = segment_box_local(&a, &b, 0.0, &cuboid, r, 0.0);
        assert!(pruned > 0.0 && pruned <= exact + 1e-12);
        let full = segment_box_local(&a, &b, 0.0, &cuboid, r, f64::INFINITY);
        assert!((full - exact).abs() < 1e-12, "{full} vs {exact}");
    }

    #[test]
    fn capsule_capsule_closed_form() {
        let c1 = Cap {
            a: Point3::new(0.0, 0.0, 0.0),
            b: Point3::new(0.0, 0.0, 1.0),
            r: 0.1,
        };
        let c2 = Cap {
            a: Point3::new(0.5, -1.0, 0.5),
            b: Point3::new(0.5, 1.0, 0.5),
            r: 0.2,
        };
        assert!((capsule_capsule(&c1, &c2) - 0.2).abs() < 1e-15);
    }
}
