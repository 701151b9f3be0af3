//! The 5-DOF CRS A255 / Catalyst-5 arm: D-H kinematics (Eq. 2.7-2.8), geometric Jacobians, the
//! camera mount `5T_c` (Eq. 4.1, corrected) and analytic inverse kinematics.
//!
//! ## Zero and sign convention of the built-in `crs-a255`
//! Table 2.1 taken literally, with `theta_i = q_i` (sign 1, offset 0):
//! - `q = 0`: upper arm and forearm horizontal along base +x, the camera looking straight down
//!   (base -z), camera centre at (0.508, 0, 0.1178) m for lambda = 8 mm.
//! - `q2 > 0` raises the upper arm (90 deg = upright), `q3 > 0` raises the forearm relative to
//!   the upper arm, `q4 > 0` pitches the optical axis forward/up: the axis leaves the vertical by
//!   `q2 + q3 + q4` in the arm's plane. `q1` turns the arm plane about base +z, `q5` rolls the
//!   camera about its optical axis.
//!
//! The thesis never states its convention and its printed joint angles do not fit Table 2.1
//! (NOTES.md); vservo's scenarios are written in this one.
//!
//! ## Joint limits
//! The A255's published range-of-motion table was not available to us; the built-in limits are
//! our choice, of the A255's size: waist +-175 deg, shoulder -30..+120 deg, elbow -150..+150 deg,
//! wrist pitch +-110 deg, tool roll +-180 deg. Speed and acceleration limits are the A255 User
//! Guide's (UMI-33-255-A): 3.67, 3.67, 3.67, 11.8, 23.6 rad/s and 8.7, 8.7, 8.7, 39.3, 78.5 rad/s^2.

use crate::error::ModelError;
use crate::se3;
use crate::{Jacobian, Vec5, N_JOINTS};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

/// The elbow branch of a configuration ([`Robot::branch`]): the sign of the elbow's sine, 0 at
/// the stretched or folded elbow where the two meet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Branch(pub i8);

impl std::fmt::Display for Branch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self.0 {
            1 => "elbow up",
            -1 => "elbow down",
            _ => "elbow stretched",
        })
    }
}

impl Branch {
    /// True when no branch change lies between the two: equal signs, or 0 in either.
    pub fn meets(&self, other: &Branch) -> bool {
        self.0 * other.0 >= 0
    }
}

/// [`Robot::branch`] counts an elbow whose sine is within this of 0 (15 deg) as stretched or
/// folded, on both branches. The controller does pass the stretched elbow by a few degrees
/// (thesis-occlusion's goal is at -9 deg from a start at +16 deg, and converges); it turned back
/// on a random scene's plan from -45 to +132 deg. At 3 deg, thesis-occlusion under 1 px of noise
/// got a path with 15 px of tracking error instead of 8.6 px.
pub const BRANCH_ELBOW_SIN: f64 = 0.26;

/// One standard D-H row: `T = Rz(theta) Tz(d) Tx(a) Rx(alpha)` with
/// `theta = sign * q + offset` (Eq. 2.7 with the erratum of NOTES.md fixed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhRow {
    pub alpha: f64,
    pub a: f64,
    pub d: f64,
    pub offset: f64,
    pub sign: f64,
}

impl DhRow {
    /// The D-H angle of this joint for the joint reading `q`.
    pub fn theta(&self, q: f64) -> f64 {
        self.sign * q + self.offset
    }

    /// The joint reading for a D-H angle (inverse of [`DhRow::theta`]).
    pub fn q_of_theta(&self, theta: f64) -> f64 {
        (theta - self.offset) * self.sign
    }

    /// `i-1 T_i` (Eq. 2.7, corrected: entry (2,2) is `+cos(alpha) cos(theta)`).
    pub fn transform(&self, q: f64) -> Isometry3<f64> {
        // Rz(theta) Tz(d) Tx(a) Rx(alpha): the rotation is q_z(theta) q_x(alpha), whose matrix is
        // Eq. 2.7 with entry (2,2) = +cos(alpha) cos(theta); built as quaternions for speed.
        let theta = self.theta(q);
        let (st, ct) = (0.5 * theta).sin_cos();
        let (sa, ca) = (0.5 * self.alpha).sin_cos();
        let rot = nalgebra::Quaternion::new(ct * ca, ct * sa, st * sa, st * ca);
        let (s, c) = theta.sin_cos();
        Isometry3::from_parts(
            Translation3::new(self.a * c, self.a * s, self.d),
            UnitQuaternion::new_unchecked(rot),
        )
    }

    /// `i-1 T_i` as the matrix printed in Eq. 2.7 (corrected), for checks.
    pub fn matrix(&self, q: f64) -> Matrix3<f64> {
        let (st, ct) = self.theta(q).sin_cos();
        let (sa, ca) = self.alpha.sin_cos();
        #[rustfmt::skip]
        let r = Matrix3::new(
            ct, -ca * st,  sa * st,
            st,  ca * ct, -sa * ct,
            0.0,      sa,       ca,
        );
        r
    }
}

/// A capsule around a link segment, for collision checking.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkCapsule {
    /// Index of the frame the segment starts at (0 = base, 5 = flange).
    pub from_frame: usize,
    /// Index of the frame the segment ends at.
    pub to_frame: usize,
    /// Radius (m).
    pub radius: f64,
}

/// The camera body: a box in the flange frame (frame 5), between the flange and the lens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraBody {
    /// Half extents along x5, y5, z5 (m).
    pub half_extents: Vector3<f64>,
    /// Centre of the box in frame 5 (m).
    pub center: Vector3<f64>,
}

/// The arm: kinematics, limits and collision geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    /// Five D-H rows (Table 2.1).
    pub dh: [DhRow; N_JOINTS],
    /// Lower joint limits (rad).
    pub lower: Vec5,
    /// Upper joint limits (rad).
    pub upper: Vec5,
    /// Joint speed limits (rad/s).
    pub max_velocity: Vec5,
    /// Joint acceleration limits (rad/s^2).
    pub max_acceleration: Vec5,
    /// Camera mount `5T_c` (Eq. 4.1).
    pub mount: Isometry3<f64>,
    /// One capsule per moving link.
    pub links: Vec<LinkCapsule>,
    /// The base column (frame 0 to frame 1), excluded from floor checks.
    pub base_radius: f64,
    /// The camera body.
    pub camera_body: CameraBody,
}

/// One inverse-kinematics answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// Joint readings (rad).
    pub q: Vec5,
    /// Distance between the requested and the reached camera centre (m).
    pub residual_m: f64,
    /// Geodesic angle between the requested and the reached camera orientation (rad).
    pub residual_rad: f64,
}

/// `5T_c` of Eq. 4.1, corrected (NOTES.md): a +90 deg turn about z5 and `77.424 mm + lambda`
/// along it.
pub fn camera_mount(focal_length_m: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.077_424 + focal_length_m),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
    )
}

impl Robot {
    /// The built-in `crs-a255`: Table 2.1 (mm converted to m), the mount of Eq. 4.1 for the given
    /// lens focal length `lambda` (m), the limits stated in the module docs.
    pub fn crs_a255(focal_length_m: f64) -> Robot {
        use std::f64::consts::FRAC_PI_2;
        let row = |alpha, a, d| DhRow {
            alpha,
            a,
            d,
            offset: 0.0,
            sign: 1.0,
        };
        let deg = f64::to_radians;
        Robot {
            dh: [
                row(FRAC_PI_2, 0.0, 0.254),
                row(0.0, 0.254, 0.0),
                row(0.0, 0.254, 0.0),
                row(FRAC_PI_2, 0.0, 0.0),
                row(0.0, 0.0, 0.0508),
            ],
            lower: Vec5::new(
                deg(-175.0),
                deg(-30.0),
                deg(-150.0),
                deg(-110.0),
                deg(-180.0),
            ),
            upper: Vec5::new(deg(175.0), deg(120.0), deg(150.0), deg(110.0), deg(180.0)),
            max_velocity: Vec5::new(3.67, 3.67, 3.67, 11.8, 23.6),
            max_acceleration: Vec5::new(8.7, 8.7, 8.7, 39.3, 78.5),
            mount: camera_mount(focal_length_m),
            links: vec![
                // upper arm: shoulder (frame 1) to elbow (frame 2)
                LinkCapsule {
                    from_frame: 1,
                    to_frame: 2,
                    radius: 0.045,
                },
                // forearm: elbow to wrist (frame 3)
                LinkCapsule {
                    from_frame: 2,
                    to_frame: 3,
                    radius: 0.035,
                },
                // hand: wrist to flange (frame 5)
                LinkCapsule {
                    from_frame: 3,
                    to_frame: 5,
                    radius: 0.03,
                },
            ],
            base_radius: 0.08,
            camera_body: CameraBody {
                half_extents: Vector3::new(0.025, 0.025, 0.5 * (0.077_424 + focal_length_m)),
                center: Vector3::new(0.0, 0.0, 0.5 * (0.077_424 + focal_length_m)),
            },
        }
    }

    /// Checks that the description has the A255's structure, which the analytic IK needs:
    /// `alpha = (90, 0, 0, 90, 0) deg`, `a1 = a4 = a5 = 0`, `d2 = d3 = d4 = 0`, `a2, a3 > 0`,
    /// signs of +-1, and a mount that is a turn about z5 plus a shift along it.
    pub fn check_structure(&self) -> Result<(), ModelError> {
        use std::f64::consts::FRAC_PI_2;
        let tol = 1e-9;
        let want_alpha = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, 0.0];
        for (i, (row, alpha)) in self.dh.iter().zip(want_alpha).enumerate() {
            if (row.alpha - alpha).abs() > tol {
                return Err(ModelError::Robot(format!(
                    "dh[{i}].alpha_deg must be {} (the A255 structure the analytic IK solves)",
                    alpha.to_degrees()
                )));
            }
            if (row.sign.abs() - 1.0).abs() > tol {
                return Err(ModelError::Robot(format!("dh[{i}].sign must be 1 or -1")));
            }
        }
        let zero = |v: f64| v.abs() <= tol;
        if !(zero(self.dh[0].a) && zero(self.dh[3].a) && zero(self.dh[4].a)) {
            return Err(ModelError::Robot(
                "dh a_m of joints 1, 4 and 5 must be 0".into(),
            ));
        }
        if !(zero(self.dh[1].d) && zero(self.dh[2].d) && zero(self.dh[3].d)) {
            return Err(ModelError::Robot(
                "dh d_m of joints 2, 3 and 4 must be 0".into(),
            ));
        }
        if self.dh[1].a <= 0.0 || self.dh[2].a <= 0.0 {
            return Err(ModelError::Robot(
                "dh a_m of joints 2 and 3 must be > 0".into(),
            ));
        }
        let m = &self.mount;
        if m.translation.vector.xy().norm() > tol
            || (m.rotation * Vector3::z() - Vector3::z()).norm() > 1e-9
        {
            return Err(ModelError::Robot(
                "the camera mount must be a turn about z5 and a shift along z5".into(),
            ));
        }
        for i in 0..N_JOINTS {
            if !(self.lower[i] < self.upper[i]) {
                return Err(ModelError::Robot(format!(
                    "joint {} limits: lower must be below upper",
                    i + 1
                )));
            }
        }
        Ok(())
    }

    /// `0T_i` for i = 0..=5 (frame 0 is the base, frame 5 the flange), Eq. 2.8 without `5T_c`.
    pub fn link_frames(&self, q: &Vec5) -> [Isometry3<f64>; N_JOINTS + 1] {
        let mut frames = [Isometry3::identity(); N_JOINTS + 1];
        for (i, row) in self.dh.iter().enumerate() {
            frames[i + 1] = frames[i] * row.transform(q[i]);
        }
        frames
    }

    /// True when the bearing of `p` about the base axis is within 90 deg of the waist's
    /// direction at `q` (the arm plane's front half). The optical axis of this 5-DOF arm lies in
    /// its arm plane (the waist's vertical plane through the base axis), so it sees a point off
    /// that axis only with the plane near it, from the front (`true`) or reaching back
    /// (`false`); a motion from one to the other turns the plane across the point.
    pub fn faces(&self, q: &Vec5, p: &nalgebra::Point3<f64>) -> bool {
        (self.dh[0].theta(q[0]) - p.y.atan2(p.x)).cos() >= 0.0
    }

    /// Camera pose in the base frame, `0T_c = 0T_1 1T_2 2T_3 3T_4 4T_5 5T_c` (Eq. 2.8).
    pub fn fk(&self, q: &Vec5) -> Isometry3<f64> {
        self.link_frames(q)[N_JOINTS] * self.mount
    }

    /// Geometric Jacobian of the camera in the base frame: rows `[v; w]` where `v` is the velocity
    /// of the camera centre and `w` the angular velocity, both in base coordinates; column `i` is
    /// `sign_i [z_{i-1} x (p_c - o_{i-1}); z_{i-1}]`.
    pub fn jacobian_base(&self, q: &Vec5) -> Jacobian {
        let frames = self.link_frames(q);
        let p_c = (frames[N_JOINTS] * self.mount).translation.vector;
        let mut j = Jacobian::zeros();
        for (i, (frame, row)) in frames.iter().zip(&self.dh).enumerate() {
            let z = frame.rotation * Vector3::z() * row.sign;
            let o = frame.translation.vector;
            j.fixed_view_mut::<3, 1>(0, i)
                .copy_from(&z.cross(&(p_c - o)));
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        j
    }

    /// Geometric Jacobian in the camera frame: `blockdiag(R^T, R^T) J_base`, so that
    /// `J_c qdot` is the camera twist `[v; w]` of Eq. 2.18.
    pub fn jacobian_camera(&self, q: &Vec5) -> Jacobian {
        let r_t = self.fk(q).rotation.inverse().to_rotation_matrix();
        let jb = self.jacobian_base(q);
        let mut j = Jacobian::zeros();
        j.fixed_view_mut::<3, 5>(0, 0)
            .copy_from(&(r_t.matrix() * jb.fixed_view::<3, 5>(0, 0)));
        j.fixed_view_mut::<3, 5>(3, 0)
            .copy_from(&(r_t.matrix() * jb.fixed_view::<3, 5>(3, 0)));
        j
    }

    /// True when every joint is inside its limits (inclusive).
    pub fn within_limits(&self, q: &Vec5) -> bool {
        (0..N_JOINTS).all(|i| q[i] >= self.lower[i] && q[i] <= self.upper[i])
    }

    /// Joint positions normalised to [-1, 1] (the limits), as in Fig. 4.9.5.
    pub fn normalized(&self, q: &Vec5) -> Vec5 {
        Vec5::from_fn(|i, _| 2.0 * (q[i] - self.lower[i]) / (self.upper[i] - self.lower[i]) - 1.0)
    }

    /// The elbow branch of `q` ([`Self::ik_all`]'s elbow up/down). The two meet only where the
    /// elbow is stretched or folded, at the edge of the reach, where the arm cannot move the camera
    /// along the upper arm: an image-space controller, which follows the camera, turns back there
    /// onto its own branch, so a path it can track keeps the branch. (The waist branches meet with
    /// the wrist centre on the base axis, which the arm passes with the waist held: no barrier.)
    pub fn branch(&self, q: &Vec5) -> Branch {
        let s3 = self.elbow_sin(q);
        Branch(if s3.abs() <= BRANCH_ELBOW_SIN {
            0
        } else {
            s3.signum() as i8
        })
    }

    /// The side of the elbow at `q`: the sign of its angle, even inside the stretched band of
    /// [`Self::branch`] (0 only exactly stretched or folded). The controller keeps this side
    /// (its IK keeps the sign of the elbow angle from cycle to cycle): where both branches give the
    /// same camera motion, nothing in the image turns it over. A path that starts at `q` keeps to
    /// states whose [`Self::branch`] meets this side.
    pub fn elbow_side(&self, q: &Vec5) -> Branch {
        let s3 = self.elbow_sin(q);
        Branch(if s3 == 0.0 { 0 } else { s3.signum() as i8 })
    }

    /// The sine of the elbow angle at `q` (0 stretched or folded; its sign is the elbow's side).
    pub fn elbow_sin(&self, q: &Vec5) -> f64 {
        self.dh[2].theta(q[2]).sin()
    }

    /// True when a path that starts at `from` can end at `to`: `to`'s [`Self::branch`] meets
    /// `from`'s [`Self::elbow_side`]. The one rule for a reachable end: the planner's goal
    /// candidates and the random-scene generator both ask it.
    pub fn keeps_side(&self, from: &Vec5, to: &Vec5) -> bool {
        self.branch(to).meets(&self.elbow_side(from))
    }

    /// Distance (m) the camera centre is kept from the wrist centre: `d5 + |5t_c|`.
    fn wrist_to_camera(&self) -> f64 {
        self.dh[4].d + self.mount.translation.vector.z
    }

    /// The closest pose the arm can take to `target` (the camera pose in the base frame).
    ///
    /// **What "closest" means.** A 5-DOF arm reaches a 5-dimensional set of camera poses: the
    /// optical axis must lie in the arm's vertical plane through the base axis and the camera
    /// centre. The closest reachable pose keeps the camera centre where it was asked, turns the
    /// optical axis into that plane by the smallest angle (orthogonal projection of the axis on
    /// the plane), and chooses the roll about the new axis that best aligns the image x axis with
    /// the requested one. If the camera centre is then out of reach, the elbow is stretched (or
    /// folded) as far as it goes and the residual says by how much the centre is missed.
    /// For a reachable pose all four branches are exact.
    ///
    /// Returns every branch (waist front/back x elbow up/down, and every `2 pi` alias of a joint)
    /// that lies inside the joint limits, each with its residual. `waist_hint` picks the waist
    /// angle when the camera centre is on the base axis (else it is unused).
    pub fn ik_all(
        &self,
        target: &Isometry3<f64>,
        waist_hint: Option<f64>,
    ) -> Result<Vec<IkSolution>, ModelError> {
        let thetas = self.ik_thetas(target, waist_hint)?;
        let mut out = Vec::new();
        for theta in thetas {
            let q0 = Vec5::from_fn(|i, _| self.dh[i].q_of_theta(theta[i]));
            self.push_aliases(q0, 0, &mut out);
        }
        let mut sols: Vec<IkSolution> = out
            .into_iter()
            .map(|q| {
                let reached = self.fk(&q);
                let (residual_m, residual_rad) = se3::pose_residual(&reached, target);
                IkSolution {
                    q,
                    residual_m,
                    residual_rad,
                }
            })
            .collect();
        sols.dedup_by(|a, b| (a.q - b.q).norm() < 1e-12);
        Ok(sols)
    }

    /// The branch of [`Robot::ik_all`] nearest `seed` in the (unweighted) joint-space distance.
    /// Errors with [`ModelError::OutsideLimits`] when no branch is inside the limits.
    pub fn ik_nearest(
        &self,
        target: &Isometry3<f64>,
        seed: &Vec5,
    ) -> Result<IkSolution, ModelError> {
        let seed_theta0 = self.dh[0].theta(seed[0]);
        let mut best: Option<(f64, Vec5)> = None;
        let mut qs = Vec::with_capacity(8);
        for theta in self.ik_thetas(target, Some(seed_theta0))? {
            let q0 = Vec5::from_fn(|i, _| self.dh[i].q_of_theta(theta[i]));
            qs.clear();
            self.push_aliases(q0, 0, &mut qs);
            for q in &qs {
                let d = (q - seed).norm_squared();
                if best.as_ref().is_none_or(|(bd, _)| d < *bd) {
                    best = Some((d, *q));
                }
            }
        }
        let (_, q) = best.ok_or(ModelError::OutsideLimits)?;
        let (residual_m, residual_rad) = se3::pose_residual(&self.fk(&q), target);
        Ok(IkSolution {
            q,
            residual_m,
            residual_rad,
        })
    }

    fn push_aliases(&self, mut q: Vec5, joint: usize, out: &mut Vec<Vec5>) {
        use std::f64::consts::TAU;
        if joint == N_JOINTS {
            out.push(q);
            return;
        }
        // bring q[joint] to the lowest alias >= lower, then walk up through the range
        let lo = self.lower[joint];
        let k = ((lo - q[joint]) / TAU).ceil();
        let mut v = q[joint] + k * TAU;
        // tolerate rounding right at the limits
        if v - TAU >= lo - 1e-12 {
            v -= TAU;
        }
        while v <= self.upper[joint] + 1e-12 {
            q[joint] = v.clamp(self.lower[joint], self.upper[joint]);
            self.push_aliases(q, joint + 1, out);
            v += TAU;
        }
    }

    /// D-H angles of the (up to) four branches of the closest reachable pose.
    fn ik_thetas(
        &self,
        target: &Isometry3<f64>,
        waist_hint: Option<f64>,
    ) -> Result<Vec<[f64; N_JOINTS]>, ModelError> {
        let r_c = target.rotation.to_rotation_matrix();
        let p = target.translation.vector;
        let z_c = r_c * Vector3::z();
        let x_c = r_c * Vector3::x();
        let horizontal = p.xy().norm();
        let phi = if horizontal > 1e-9 {
            p.y.atan2(p.x)
        } else {
            waist_hint.ok_or(ModelError::Singular(
                "camera centre on the base axis and no seed for the waist",
            ))?
        };
        // The arm's plane: normal n = (sin phi, -cos phi, 0) (= z1 at theta1 = phi).
        let n = Vector3::new(phi.sin(), -phi.cos(), 0.0);
        let z_in = z_c - n * z_c.dot(&n);
        if z_in.norm() < 1e-9 {
            return Err(ModelError::Singular(
                "optical axis perpendicular to the arm's plane",
            ));
        }
        let z = z_in.normalize();
        let x_in = x_c - z * x_c.dot(&z);
        let x = if x_in.norm() > 1e-9 {
            x_in.normalize()
        } else {
            // x_c is along the new axis: any roll is as good; keep the plane normal.
            n
        };
        let y = z.cross(&x);
        let r_reach = Matrix3::from_columns(&[x, y, z]);
        // Frame 5 orientation and wrist centre (frame 3 = frame 4 origin).
        let r5 = r_reach * self.mount.rotation.inverse().to_rotation_matrix().matrix();
        let w = p - z * self.wrist_to_camera();

        let d1 = self.dh[0].d;
        let (a2, a3) = (self.dh[1].a, self.dh[2].a);
        let mut out = Vec::with_capacity(4);
        for theta1 in [phi, phi + std::f64::consts::PI] {
            let (s1, c1) = theta1.sin_cos();
            let x1 = Vector3::new(c1, s1, 0.0);
            let z1 = Vector3::new(s1, -c1, 0.0);
            let r = w.dot(&x1);
            let h = w.z - d1;
            let c3 = ((r * r + h * h - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)).clamp(-1.0, 1.0);
            for elbow in [1.0, -1.0] {
                let theta3 = elbow * c3.acos();
                let theta2 = h.atan2(r) - (a3 * theta3.sin()).atan2(a2 + a3 * theta3.cos());
                let phi3 = theta2 + theta3;
                // frame 3 axes in base: x3 in the plane at phi3 above x1, y3 = z1 x x3.
                let x3 = x1 * phi3.cos() + Vector3::z() * phi3.sin();
                let y3 = z1.cross(&x3);
                let z5 = r5 * Vector3::z();
                // z4 = sin(theta4) x3 - cos(theta4) y3
                let theta4 = z5.dot(&x3).atan2(-z5.dot(&y3));
                // frame 4: x4 = cos(theta4) x3 + sin(theta4) y3, y4 = z4 x x4 ... = z3 (= z1)
                let x4 = x3 * theta4.cos() + y3 * theta4.sin();
                let y4 = z1;
                let x5 = r5 * Vector3::x();
                let theta5 = x5.dot(&y4).atan2(x5.dot(&x4));
                out.push([theta1, theta2, theta3, theta4, theta5]);
            }
        }
        Ok(out)
    }
}
