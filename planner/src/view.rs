//! What the camera sees at a pose, as far as the planner can know it: the target's image
//! transferred from the scaled partial reconstruction (Eq. 3.3-3.6), and the obstacles projected
//! with the estimated intrinsics (Eq. 3.7-3.9). The target's true geometry is never used.
//!
//! ## Transfer
//! [`View`] holds the reconstructed target points in the base frame, `bM = bT_i iM` with
//! `bT_i = FK(q_init)` and `iM` from [`Reconstruction::points_initial`]. At a camera pose `bT_k`
//! the pixel is `C^ (kM / kZ)` with `kM = bT_k^-1 bM` and the depth ratio `rho = kZ / d*`; this is
//! [`Reconstruction::image_at`] with `kT_i = bT_k^-1 bT_i` (Eq. 3.4 corrected), i.e. Eq. 3.6.
//!
//! ## Visibility (Algorithm 5, line 4)
//! Every feature in front of the camera (`rho > 0`) and inside the image by `fov_margin_px`
//! ([`model::Camera::border_margin`]); the camera on the visible side of the target plane.
//!
//! ## Occlusion (Sec. 3.4)
//! Each obstacle box is first clipped to the part that can hide the target: in front of the
//! near plane `Z = Z_NEAR` and on the camera's side of the target plane. Its vertices are the box
//! corners inside both half-spaces, the box edges' crossings of either plane (inside the other),
//! and the ends of the planes' common line inside the box. So an obstacle vertex behind the camera
//! never projects to a mirrored pixel, and a box wholly behind the target plane is empty. The
//! clipped vertices are projected (Eq. 3.9), their convex hull taken (Andrew's monotone chain, in
//! place of Qhull), and:
//! - **Method 1** (default, Sec. 3.4.1): the separating-axis test between that hull and the hull of
//!   the transferred features, on the edge normals of both; touching counts as occluded.
//! - **Method 2** (`geometric_verification = true`, Sec. 3.4.2): a feature inside or on the
//!   obstacle's hull (signed triangle areas, Eq. 3.15) is occluded; the rest of the target may be
//!   covered. Method 1's overlap test implies method 2's, so the option *relaxes* the check to the
//!   features.
//!
//! Both take a margin, `occlusion_margin_px` ([`View::with_occlusion_margin`]; the thesis has
//! none): method 1 needs a gap of at least that along one of the axes, method 2 grows the
//! obstacle's hull by it along every edge normal. The predicted image of an obstacle is off by
//! what the calibration error moves it relative to the target, which the tracked pixels do not
//! correct; a gap along an axis is a lower bound on the Euclidean gap, so the check stays
//! conservative. It covers small errors only: with every intrinsic 40 % off the shelf of
//! thesis-occlusion is predicted 300-550 px from where it is seen (README, results).
//!
//! Not modelled: the arm occluding its own camera (the camera looks away from the arm).

use crate::uncertainty::Hypothesis;
use model::homography::Reconstruction;
use model::scene::Obstacle;
use model::Intrinsics;
use nalgebra::{Isometry3, Matrix3, Point2, Point3, Vector3};

/// Near plane of the occlusion clipping (m, camera frame).
pub const Z_NEAR: f64 = 1e-3;

/// The 12 edges of a box, as pairs of [`Obstacle::vertices`] indices (differing in one bit).
const BOX_EDGES: [(usize, usize); 12] = [
    (0, 1),
    (2, 3),
    (4, 5),
    (6, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];

/// Why a state fails the view constraints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ViewFailure {
    /// A feature is behind the camera (or the camera behind the target plane).
    Behind,
    /// A feature is outside the image or closer to its border than the margin.
    OutOfView,
    /// An obstacle hides the target (index into the scene's obstacles).
    Occluded(usize),
    /// The features move too fast to check the path at the required step.
    Unresolved,
}

impl std::fmt::Display for ViewFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ViewFailure::Behind => f.write_str("the target is behind the camera"),
            ViewFailure::OutOfView => f.write_str("a feature leaves the image margin"),
            ViewFailure::Occluded(i) => write!(f, "obstacle {i} occludes the target"),
            ViewFailure::Unresolved => f.write_str("the image moves too fast to be checked"),
        }
    }
}

/// The image the planner predicts at one camera pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Predicted {
    /// Pixels (Eq. 3.6).
    pub px: Vec<Point2<f64>>,
    /// Depth ratios `Z / d*` (Eq. 3.3).
    pub rho: Vec<f64>,
    /// Smallest distance of a feature inside the image border (px); `-inf` when one is behind.
    pub min_margin: f64,
}

/// Clipped box as the projection sees it: obstacle corners and the box's frame.
#[derive(Debug, Clone)]
struct Box3 {
    vertices: [Point3<f64>; 8],
    pose: Isometry3<f64>,
    half: Vector3<f64>,
}

/// The target and its plane as one intrinsics hypothesis reconstructs them, in the base frame.
#[derive(Debug, Clone)]
struct Estimate {
    k: Intrinsics,
    /// Reconstructed target points (m, scaled by the d* error).
    points_b: Vec<Point3<f64>>,
    /// Target plane: `n . X = c`, `n` pointing away from the cameras.
    plane_n: Vector3<f64>,
    plane_c: f64,
}

impl Estimate {
    fn new(k: Intrinsics, recon: &Reconstruction, b_t_i: &Isometry3<f64>) -> Estimate {
        let points_b = recon.points_initial().iter().map(|p| b_t_i * p).collect();
        let (n_i, d_i) = recon.plane_initial();
        let plane_n = b_t_i.rotation * n_i;
        let plane_c = d_i + plane_n.dot(&b_t_i.translation.vector);
        Estimate {
            k,
            points_b,
            plane_n,
            plane_c,
        }
    }
}

/// Another hypothesis of the intrinsics uncertainty set ([`crate::uncertainty`]).
#[derive(Debug, Clone)]
struct Alternative {
    hypothesis: Hypothesis,
    est: Estimate,
}

/// The planner's model of the camera's view (module docs).
#[derive(Debug, Clone)]
pub struct View {
    est: Estimate,
    /// The nominal reconstruction and `bT_i`, for the planned image's homography.
    recon: Reconstruction,
    b_t_i: Isometry3<f64>,
    width: f64,
    height: f64,
    /// Required margin inside the image (px).
    pub margin_px: f64,
    d_star: f64,
    boxes: Vec<Box3>,
    geometric_verification: bool,
    /// Required gap between the target's and an obstacle's projected hulls (px, module docs).
    pub occlusion_margin_px: f64,
    /// The uncertainty set's hypotheses a path state must pass as well ([`Self::with_hypotheses`]).
    alternatives: Vec<Alternative>,
}

impl View {
    /// The view for one reconstruction: `b_t_i` is the initial camera pose `FK(q_init)`.
    pub fn new(
        recon: &Reconstruction,
        b_t_i: &Isometry3<f64>,
        image_size: (u32, u32),
        margin_px: f64,
        obstacles: &[Obstacle],
        geometric_verification: bool,
    ) -> View {
        View {
            est: Estimate::new(*recon.intrinsics(), recon, b_t_i),
            recon: recon.clone(),
            b_t_i: *b_t_i,
            width: f64::from(image_size.0),
            height: f64::from(image_size.1),
            margin_px,
            d_star: recon.d_star(),
            boxes: obstacles
                .iter()
                .map(|o| Box3 {
                    vertices: o.vertices(),
                    pose: o.pose,
                    half: o.half_extents,
                })
                .collect(),
            geometric_verification,
            occlusion_margin_px: 0.0,
            alternatives: Vec::new(),
        }
    }

    /// The same view checking every path state under `hypotheses` too ([`crate::uncertainty`]):
    /// the camera that shows the planned image under each, and what it sees. Measured states
    /// ([`Self::check_measured`]) are not.
    pub fn with_hypotheses(mut self, hypotheses: Vec<Hypothesis>) -> View {
        self.alternatives = hypotheses
            .into_iter()
            .map(|h| Alternative {
                est: Estimate::new(h.k, &h.recon, &self.b_t_i),
                hypothesis: h,
            })
            .collect();
        self
    }

    /// Drops the hypotheses the measured images contradict, and returns how many: at a measured
    /// camera pose `b_t_k` (`q_init`'s, the goal's) the image shows every feature unoccluded, so
    /// intrinsics under which an obstacle's image meets the target's there (no margin) cannot
    /// have taken it, as a corner no decomposition explains cannot ([`Hypothesis::new`]). Without
    /// this, a corner of the 5 % set that predicted the goal of `case-no-path-0` occluded closed
    /// every edge out of it.
    pub fn drop_contradicted(&mut self, measured: &[Isometry3<f64>]) -> usize {
        let before = self.alternatives.len();
        let images: Vec<Matrix3<f64>> = measured.iter().map(|p| self.homography_of(p)).collect();
        let alternatives = std::mem::take(&mut self.alternatives);
        self.alternatives = alternatives
            .into_iter()
            .filter(|alt| !images.iter().any(|g| self.contradicts(alt, g)))
            .collect();
        before - self.alternatives.len()
    }

    /// True when `alt` predicts an obstacle over the target at the measured state whose image's
    /// homography is `g` ([`Self::homography_of`]).
    fn contradicts(&self, alt: &Alternative, g: &Matrix3<f64>) -> bool {
        self.pose_under(alt, g).is_some_and(|pose| {
            let p = self.predict_with(&alt.est, &pose);
            p.min_margin > f64::NEG_INFINITY
                && self.occluder_within(&alt.est, &pose, &p.px, 0.0).is_some()
        })
    }

    /// How many hypotheses besides the nominal one a path state must pass.
    pub fn hypotheses(&self) -> usize {
        self.alternatives.len()
    }

    /// The same view with the occlusion margin `margin_px` (module docs); `View::new` has none.
    pub fn with_occlusion_margin(mut self, margin_px: f64) -> View {
        self.occlusion_margin_px = margin_px;
        self
    }

    /// The image size (px) the margins are measured in: width, height.
    pub fn image_size(&self) -> (f64, f64) {
        (self.width, self.height)
    }

    /// Number of features.
    pub fn n_features(&self) -> usize {
        self.est.points_b.len()
    }

    /// The reconstructed target in the base frame: the centroid of its points and the unit
    /// normal of its plane on the cameras' side.
    pub fn target(&self) -> (Point3<f64>, Vector3<f64>) {
        let n = self.est.points_b.len().max(1) as f64;
        let c = self
            .est
            .points_b
            .iter()
            .fold(Vector3::zeros(), |a, p| a + p.coords)
            / n;
        (Point3::from(c), -self.est.plane_n)
    }

    /// A camera pose that looks at the reconstructed target ([`Self::target`]): its centre at
    /// `depth_m` from the centroid in the direction `dir` (a unit vector), the optical axis
    /// through the centroid; its image x axis is `x_ref` made perpendicular to the optical axis,
    /// then rolled by `roll` (rad) about it. The query's view samples ([`crate::query`]) draw
    /// these.
    pub fn pose_looking_at_target(
        &self,
        dir: &Vector3<f64>,
        depth_m: f64,
        x_ref: &Vector3<f64>,
        roll: f64,
    ) -> Isometry3<f64> {
        let (c, _) = self.target();
        pose_looking_at(&(c + dir * depth_m), &c, x_ref, roll)
    }
}

/// The camera pose at `eye` whose optical axis passes through `at`; its image x axis is `x_ref`
/// made perpendicular to the optical axis, then rolled by `roll` (rad) about it.
pub fn pose_looking_at(
    eye: &Point3<f64>,
    at: &Point3<f64>,
    x_ref: &Vector3<f64>,
    roll: f64,
) -> Isometry3<f64> {
    {
        let z = (at - eye).try_normalize(1e-9).unwrap_or(-Vector3::z());
        let x0 = (x_ref - z * x_ref.dot(&z))
            .try_normalize(1e-6)
            .unwrap_or_else(|| {
                z.cross(&Vector3::z())
                    .try_normalize(1e-6)
                    .unwrap_or(Vector3::x())
            });
        let y0 = z.cross(&x0);
        let x = x0 * roll.cos() + y0 * roll.sin();
        let y = z.cross(&x);
        let r = nalgebra::Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
        Isometry3::from_parts(
            nalgebra::Translation3::from(eye.coords),
            nalgebra::UnitQuaternion::from_rotation_matrix(&r),
        )
    }
}

impl View {
    fn border_margin(&self, p: &Point2<f64>) -> f64 {
        model::camera::border_margin(p, self.width, self.height)
    }

    /// The predicted image at the camera pose `b_t_k` (module docs).
    pub fn predict(&self, b_t_k: &Isometry3<f64>) -> Predicted {
        self.predict_with(&self.est, b_t_k)
    }

    fn predict_with(&self, est: &Estimate, b_t_k: &Isometry3<f64>) -> Predicted {
        let inv = b_t_k.inverse();
        let mut px = Vec::with_capacity(est.points_b.len());
        let mut rho = Vec::with_capacity(est.points_b.len());
        let mut min_margin = f64::INFINITY;
        for p in &est.points_b {
            let m = inv * p;
            let pix = est.k.project(&m);
            if m.z > 0.0 {
                min_margin = min_margin.min(self.border_margin(&pix));
            } else {
                min_margin = f64::NEG_INFINITY;
            }
            px.push(pix);
            rho.push(m.z / self.d_star);
        }
        Predicted {
            px,
            rho,
            min_margin,
        }
    }

    /// The image of every obstacle box's 8 vertices at the camera pose `b_t_k`, under the
    /// estimate, for the step rule ([`crate::checker`]): a box nearer the camera than the target
    /// moves faster in the image than the features, so the features' motion alone does not bound
    /// how far its silhouette moves between two checked states. A vertex behind the near plane,
    /// or projecting more than one image size beyond the border, is `NaN` (it cannot set the
    /// step: [`crate::checker::max_motion`] skips it).
    pub fn obstacle_px(&self, b_t_k: &Isometry3<f64>) -> Vec<Point2<f64>> {
        let inv = b_t_k.inverse();
        let (w, h) = (self.width, self.height);
        let nan = Point2::new(f64::NAN, f64::NAN);
        self.boxes
            .iter()
            .flat_map(|b| b.vertices.iter())
            .map(|v| {
                let m = inv * v;
                if m.z < Z_NEAR {
                    return nan;
                }
                let p = self.est.k.project(&m);
                let near = (-w..=2.0 * w).contains(&p.x) && (-h..=2.0 * h).contains(&p.y);
                if near {
                    p
                } else {
                    nan
                }
            })
            .collect()
    }

    /// The pixel homography from the initial image to the planned image at `b_t_k` (Eq. 3.5), the
    /// same for every hypothesis.
    fn homography_of(&self, b_t_k: &Isometry3<f64>) -> Matrix3<f64> {
        self.recon.homography_at(&(b_t_k.inverse() * self.b_t_i))
    }

    /// The camera pose that shows the planned image, whose pixel homography from the initial image
    /// is `g` (Eq. 3.5), under hypothesis `alt` ([`crate::uncertainty`], step 2).
    fn pose_under(&self, alt: &Alternative, g: &Matrix3<f64>) -> Option<Isometry3<f64>> {
        let k_t_i_alt = alt.hypothesis.pose_for(g)?;
        Some(self.b_t_i * k_t_i_alt.inverse())
    }

    /// Checks a state: features in view by the margin, camera in front of the target plane, no
    /// occlusion, under the nominal intrinsics and every hypothesis of [`Self::with_hypotheses`].
    /// Returns the nominal prediction either way.
    pub fn check(&self, b_t_k: &Isometry3<f64>) -> (Predicted, Result<(), ViewFailure>) {
        let pred = self.predict(b_t_k);
        let res = self.check_predicted(b_t_k, &pred).and_then(|()| {
            if self.alternatives.is_empty() {
                return Ok(());
            }
            let g = self.homography_of(b_t_k);
            for alt in &self.alternatives {
                let Some(pose) = self.pose_under(alt, &g) else {
                    return Err(ViewFailure::Behind);
                };
                let p = self.predict_with(&alt.est, &pose);
                self.check_with(&alt.est, &pose, &p, true)?;
            }
            Ok(())
        });
        (pred, res)
    }

    /// [`Self::check`] at a configuration whose image was measured (`q_init`, and the goal of the
    /// desired image): the measured image shows every feature, so the measurement, not the
    /// prediction of the obstacles' images under the estimated intrinsics, decides occlusion
    /// there, and the uncertainty set's hypotheses are not asked; the field-of-view and the
    /// in-front tests stay.
    pub fn check_measured(&self, b_t_k: &Isometry3<f64>) -> (Predicted, Result<(), ViewFailure>) {
        let pred = self.predict(b_t_k);
        let res = self.check_with(&self.est, b_t_k, &pred, false);
        (pred, res)
    }

    /// The nominal checks of [`Self::check`] for an already computed prediction at `b_t_k`.
    fn check_predicted(&self, b_t_k: &Isometry3<f64>, pred: &Predicted) -> Result<(), ViewFailure> {
        self.check_with(&self.est, b_t_k, pred, true)
    }

    fn check_with(
        &self,
        est: &Estimate,
        b_t_k: &Isometry3<f64>,
        pred: &Predicted,
        occlusion: bool,
    ) -> Result<(), ViewFailure> {
        if pred.min_margin == f64::NEG_INFINITY {
            return Err(ViewFailure::Behind);
        }
        // the camera centre must be on the cameras' side of the plane: n . t < c
        let d_k = est.plane_c - est.plane_n.dot(&b_t_k.translation.vector);
        if !(d_k > 0.0) {
            return Err(ViewFailure::Behind);
        }
        if !(pred.min_margin >= self.margin_px) {
            return Err(ViewFailure::OutOfView);
        }
        if occlusion {
            if let Some(i) = self.occluder_with(est, b_t_k, &pred.px) {
                return Err(ViewFailure::Occluded(i));
            }
        }
        Ok(())
    }

    /// The first obstacle whose clipped projection meets the target (module docs), nominal
    /// intrinsics.
    pub fn occluder(&self, b_t_k: &Isometry3<f64>, target_px: &[Point2<f64>]) -> Option<usize> {
        self.occluder_with(&self.est, b_t_k, target_px)
    }

    fn occluder_with(
        &self,
        est: &Estimate,
        b_t_k: &Isometry3<f64>,
        target_px: &[Point2<f64>],
    ) -> Option<usize> {
        self.occluder_within(est, b_t_k, target_px, self.occlusion_margin_px)
    }

    /// [`Self::occluder_with`] with the occlusion margin `m` (px).
    fn occluder_within(
        &self,
        est: &Estimate,
        b_t_k: &Isometry3<f64>,
        target_px: &[Point2<f64>],
        m: f64,
    ) -> Option<usize> {
        if self.boxes.is_empty() {
            return None;
        }
        let inv = b_t_k.inverse();
        // target plane in the camera frame: n_k . M = d_k
        let n_k = inv.rotation * est.plane_n;
        let d_k = est.plane_c - est.plane_n.dot(&b_t_k.translation.vector);
        let target = convex_hull(target_px);
        let mut pts3: Vec<Point3<f64>> = Vec::with_capacity(40);
        let mut pts2: Vec<Point2<f64>> = Vec::with_capacity(40);
        for (bi, b) in self.boxes.iter().enumerate() {
            pts3.clear();
            clip_box(&inv, b, &n_k, d_k, &mut pts3);
            if pts3.is_empty() {
                continue;
            }
            pts2.clear();
            pts2.extend(pts3.iter().map(|m| est.k.project(m)));
            let hull = convex_hull(&pts2);
            let hit = if self.geometric_verification {
                target_px.iter().any(|p| point_near_convex(&hull, p, m))
            } else {
                !separated_by(&target, &hull, m)
            };
            if hit {
                return Some(bi);
            }
        }
        None
    }
}

/// The vertices (camera frame) of `box ∩ {Z >= Z_NEAR} ∩ {n_k . M <= d_k}`.
fn clip_box(
    c_t_b: &Isometry3<f64>,
    b: &Box3,
    n_k: &Vector3<f64>,
    d_k: f64,
    out: &mut Vec<Point3<f64>>,
) {
    let v: [Point3<f64>; 8] = std::array::from_fn(|i| c_t_b * b.vertices[i]);
    let f1 = |p: &Point3<f64>| p.z - Z_NEAR;
    let f2 = |p: &Point3<f64>| d_k - n_k.dot(&p.coords);
    let tol = 1e-12;
    let mut any_inside = false;
    let mut any_outside = false;
    for p in &v {
        if f1(p) >= 0.0 && f2(p) >= 0.0 {
            out.push(*p);
            any_inside = true;
        } else {
            any_outside = true;
        }
    }
    if !any_outside {
        return;
    }
    let _ = any_inside;
    for (a, bb) in BOX_EDGES {
        let (pa, pb) = (&v[a], &v[bb]);
        for plane in 0..2 {
            let (fa, fb) = if plane == 0 {
                (f1(pa), f1(pb))
            } else {
                (f2(pa), f2(pb))
            };
            if (fa < 0.0) != (fb < 0.0) {
                let t = fa / (fa - fb);
                let x = pa + (pb - pa) * t;
                let other = if plane == 0 { f2(&x) } else { f1(&x) };
                if other >= -tol {
                    out.push(x);
                }
            }
        }
    }
    // the common line of the two planes, inside the box
    let u = Vector3::z().cross(n_k);
    let nxy2 = n_k.x * n_k.x + n_k.y * n_k.y;
    if u.norm_squared() > 1e-18 && nxy2 > 1e-18 {
        let s = (d_k - n_k.z * Z_NEAR) / nxy2;
        let p0 = Point3::new(n_k.x * s, n_k.y * s, Z_NEAR);
        // into the box frame: box pose in the camera frame
        let c_t_o = c_t_b * b.pose;
        let o_t_c = c_t_o.inverse();
        let p0l = o_t_c * p0;
        let ul = o_t_c.rotation * u;
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..3 {
            let h = b.half[i];
            if ul[i].abs() < 1e-15 {
                if p0l[i].abs() > h {
                    return;
                }
            } else {
                let ta = (-h - p0l[i]) / ul[i];
                let tb = (h - p0l[i]) / ul[i];
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        if t0 <= t1 {
            out.push(p0 + u * t0);
            out.push(p0 + u * t1);
        }
    }
}

fn cross(o: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

/// Convex hull, counter-clockwise in (x right, y up) terms, without collinear points (Andrew's
/// monotone chain). 0, 1 or 2 points for degenerate input.
pub fn convex_hull(points: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let mut p: Vec<Point2<f64>> = points.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    // one chain over the points in the given order: the lower hull forward, the upper backward
    fn chain<'a>(hull: &mut Vec<Point2<f64>>, points: impl Iterator<Item = &'a Point2<f64>>) {
        let start = hull.len();
        for q in points {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(*q);
        }
        hull.pop();
    }
    let mut hull: Vec<Point2<f64>> = Vec::with_capacity(2 * p.len());
    chain(&mut hull, p.iter());
    chain(&mut hull, p.iter().rev());
    if hull.len() < 2 {
        // all collinear: keep the extremes
        return vec![p[0], p[p.len() - 1]];
    }
    hull
}

/// The separating-axis test (Eq. 3.10-3.14) of two convex polygons given as hulls (any vertex
/// count >= 1): true when an edge normal of either separates them strictly.
pub fn separated(a: &[Point2<f64>], b: &[Point2<f64>]) -> bool {
    separated_by(a, b, 0.0)
}

/// [`separated`] with a margin: true when the projections on an edge normal (unit length) of
/// either hull are more than `margin` apart (Eq. 3.11 with the margin added); `margin = 0` is
/// [`separated`]. Such a gap implies a Euclidean distance above `margin`.
pub fn separated_by(a: &[Point2<f64>], b: &[Point2<f64>], margin: f64) -> bool {
    if a.is_empty() || b.is_empty() {
        return true;
    }
    // the edge normals of a hull (one for a segment, none for a point), without allocating: this
    // runs for every obstacle at every checked state and hypothesis
    fn axes(poly: &[Point2<f64>]) -> impl Iterator<Item = nalgebra::Vector2<f64>> + '_ {
        let n = poly.len();
        let m = match n {
            0 | 1 => 0,
            2 => 1,
            _ => n,
        };
        (0..m).map(move |i| {
            let e = poly[(i + 1) % n] - poly[i];
            nalgebra::Vector2::new(e.y, -e.x) // (u, v)^perp = (v, -u)
        })
    }
    if a.len() < 2 && b.len() < 2 {
        return if margin > 0.0 {
            (a[0] - b[0]).norm() > margin
        } else {
            a[0] != b[0]
        };
    }
    // two segments: their directions too
    let segments = (a.len() == 2 && b.len() == 2)
        .then(|| [a[1] - a[0], b[1] - b[0]])
        .into_iter()
        .flatten();
    let mut all = axes(a).chain(axes(b)).chain(segments);
    all.any(|axis| {
        let len = axis.norm();
        if !(len > 0.0) {
            return false;
        }
        let (amin, amax) = interval(a, &axis);
        let (bmin, bmax) = interval(b, &axis);
        let gap = margin * len; // the margin in the axis's (unnormalised) units
        amin > bmax + gap || amax < bmin - gap // Eq. 3.11
    })
}

fn interval(poly: &[Point2<f64>], axis: &nalgebra::Vector2<f64>) -> (f64, f64) {
    poly.iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            let d = axis.dot(&p.coords);
            (lo.min(d), hi.max(d))
        })
}

/// Geometric verification (Eq. 3.15): `p` inside or on the convex hull `hull` (from
/// [`convex_hull`]): every signed triangle area with consecutive hull vertices is `>= 0`.
pub fn point_in_convex(hull: &[Point2<f64>], p: &Point2<f64>) -> bool {
    match hull.len() {
        0 => false,
        1 => hull[0] == *p,
        2 => {
            cross(&hull[0], &hull[1], p).abs() <= 1e-12 * (hull[1] - hull[0]).norm_squared()
                && (p - hull[0]).dot(&(hull[1] - hull[0])) >= 0.0
                && (p - hull[1]).dot(&(hull[0] - hull[1])) >= 0.0
        }
        n => (0..n).all(|i| cross(&hull[i], &hull[(i + 1) % n], p) >= 0.0),
    }
}

/// [`point_in_convex`] for the hull grown by `margin` along its edge normals: `p` is no further
/// than `margin` outside any edge line (for a hull of fewer than 3 points: within `margin` of
/// it). `margin = 0` is [`point_in_convex`].
pub fn point_near_convex(hull: &[Point2<f64>], p: &Point2<f64>, margin: f64) -> bool {
    if !(margin > 0.0) {
        return point_in_convex(hull, p);
    }
    match hull.len() {
        0 => false,
        1 => (p - hull[0]).norm() <= margin,
        2 => {
            let e = hull[1] - hull[0];
            let t = ((p - hull[0]).dot(&e) / e.norm_squared()).clamp(0.0, 1.0);
            (p - (hull[0] + e * t)).norm() <= margin
        }
        n => (0..n).all(|i| {
            let (a, b) = (&hull[i], &hull[(i + 1) % n]);
            // signed distance to the left of a -> b (inside is >= 0)
            cross(a, b, p) >= -margin * (b - a).norm()
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sq(x: f64, y: f64, s: f64) -> Vec<Point2<f64>> {
        convex_hull(&[
            Point2::new(x, y),
            Point2::new(x + s, y),
            Point2::new(x + s, y + s),
            Point2::new(x, y + s),
            Point2::new(x + 0.5 * s, y + 0.5 * s),
        ])
    }

    #[test]
    fn hull_and_sat() {
        let a = sq(0.0, 0.0, 1.0);
        assert_eq!(a.len(), 4);
        assert!(!separated(&a, &sq(0.5, 0.5, 1.0)));
        assert!(separated(&a, &sq(1.5, 0.0, 1.0)));
        // touching counts as overlapping
        assert!(!separated(&a, &sq(1.0, 0.0, 1.0)));
        // diagonal gap: separated only along an edge normal of a rotated square
        let d = convex_hull(&[
            Point2::new(1.6, 0.9),
            Point2::new(2.3, 1.6),
            Point2::new(1.6, 2.3),
            Point2::new(0.9, 1.6),
        ]);
        assert!(separated(&a, &d));
        assert!(point_in_convex(&a, &Point2::new(0.3, 0.7)));
        assert!(!point_in_convex(&a, &Point2::new(1.3, 0.7)));
        // a segment crossing the square, and one beside it
        let s = convex_hull(&[Point2::new(-1.0, 0.5), Point2::new(2.0, 0.6)]);
        assert!(!separated(&a, &s));
        let s2 = convex_hull(&[Point2::new(-1.0, 1.5), Point2::new(2.0, 1.6)]);
        assert!(separated(&a, &s2));
    }

    #[test]
    fn sat_and_verification_with_a_margin() {
        let a = sq(0.0, 0.0, 1.0);
        // a gap of 0.5 along x: separated by 0.4, not by 0.6
        let b = sq(1.5, 0.0, 1.0);
        assert!(separated_by(&a, &b, 0.4));
        assert!(!separated_by(&a, &b, 0.6));
        assert!(separated_by(&a, &b, 0.0));
        // the diagonal square of `hull_and_sat`: its edge normals are unit (1, 1)/sqrt2 and the
        // gap along it is (1.6 + 0.9 - 2) / sqrt2 = 0.354
        let d = convex_hull(&[
            Point2::new(1.6, 0.9),
            Point2::new(2.3, 1.6),
            Point2::new(1.6, 2.3),
            Point2::new(0.9, 1.6),
        ]);
        assert!(separated_by(&a, &d, 0.35));
        assert!(!separated_by(&a, &d, 0.36));
        // grown hull: 0.3 outside the right edge is within 0.4, not within 0.2
        let p = Point2::new(1.3, 0.5);
        assert!(point_near_convex(&a, &p, 0.4));
        assert!(!point_near_convex(&a, &p, 0.2));
        assert!(!point_near_convex(&a, &p, 0.0));
        assert!(point_near_convex(&a, &Point2::new(0.5, 0.5), 0.0));
        // single points and segments
        let o = [Point2::new(0.0, 0.0)];
        assert!(separated_by(&o, &[Point2::new(0.3, 0.4)], 0.45));
        assert!(!separated_by(&o, &[Point2::new(0.3, 0.4)], 0.55));
        let seg = [Point2::new(0.0, 0.0), Point2::new(1.0, 0.0)];
        assert!(point_near_convex(&seg, &Point2::new(0.5, 0.2), 0.25));
        assert!(!point_near_convex(&seg, &Point2::new(1.5, 0.0), 0.25));
    }
}
