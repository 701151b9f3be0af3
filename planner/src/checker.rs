//! The validity checker of a query (the planner's "space information"): the local planner, the
//! view model of one reconstruction and the step rule of PRMCONSTRAINT (Algorithm 5). The query
//! and the post-processing both check paths through it; it knows nothing of either.
//!
//! Every segment of a joint polyline is split in joint space until no feature, and no vertex of
//! an obstacle box in or near the image ([`View::obstacle_px`]), moves more than
//! [`Checker::step_px`] between two checked states; every checked state must pass
//! [`View::check`]. See [`crate::query`] for why this bounds the margin between checks. The
//! thesis's rule (Algorithm 5) bounds the features alone: a box nearer the camera than the target
//! moves faster in the image, and could hide a corner between two checked states.

use crate::local::{LocalFailure, LocalPlanner, LocalStats, Margins};
use crate::view::{View, ViewFailure};
use model::Vec5;
use nalgebra::Point2;

/// Deepest bisection of a segment by the feature-motion rule (2^20 states).
const MAX_VIEW_DEPTH: u32 = 20;

/// The checks of one query: local planner, view model and step rule.
pub struct Checker<'a> {
    pub lp: LocalPlanner<'a>,
    pub view: View,
    /// Largest feature motion between two checked states (px).
    pub step_px: f64,
    /// Configurations whose image was measured (`q_init`, the goal): there the measured image
    /// decides occlusion ([`View::check_measured`]).
    pub measured: Vec<Vec5>,
    /// The margins of a path that starts or ends at a `measured` configuration, and of a whole
    /// path ([`Self::check_polyline`]): [`crate::local::Margins::at_end`] of both ends.
    pub end_margins: Margins,
}

/// Why a query-time local path failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
pub enum PathFailure {
    #[error("{0}")]
    Local(LocalFailure),
    #[error("{0}")]
    View(ViewFailure),
}

/// Largest distance between corresponding points of two images (px); a `NaN` point (not
/// imaged, [`View::obstacle_px`]) is skipped.
pub fn max_motion(a: &[Point2<f64>], b: &[Point2<f64>]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).norm())
        .filter(|d| !d.is_nan())
        .fold(0.0, f64::max)
}

impl<'a> Checker<'a> {
    /// The view check of one state: the points of the step rule (the features, then the
    /// obstacles' vertices) and the smallest margin.
    fn state(&self, q: &Vec5, states: &mut u64) -> Result<(Vec<Point2<f64>>, f64), ViewFailure> {
        *states += 1;
        let pose = self.lp.robot.fk(q);
        let (pred, res) = if self.measured.contains(q) {
            self.view.check_measured(&pose)
        } else {
            self.view.check(&pose)
        };
        res?;
        let mut px = pred.px;
        px.extend(self.view.obstacle_px(&pose));
        Ok((px, pred.min_margin))
    }

    /// PRMCONSTRAINT's view part on a joint polyline (module docs): the smallest margin seen.
    pub fn view_check(&self, poly: &[Vec5], states: &mut u64) -> Result<f64, ViewFailure> {
        let Some(first) = poly.first() else {
            return Ok(f64::INFINITY);
        };
        let (mut prev, mut min_margin) = self.state(first, states)?;
        for w in poly.windows(2) {
            let (next, m) = self.state(&w[1], states)?;
            min_margin = min_margin.min(m);
            let mut stack = vec![(w[0], prev.clone(), w[1], next.clone(), 0u32)];
            while let Some((qa, pa, qb, pb, depth)) = stack.pop() {
                if max_motion(&pa, &pb) <= self.step_px {
                    continue;
                }
                if depth >= MAX_VIEW_DEPTH {
                    return Err(ViewFailure::Unresolved);
                }
                let qm = (qa + qb) * 0.5;
                let (pm, m) = self.state(&qm, states)?;
                min_margin = min_margin.min(m);
                stack.push((qm, pm.clone(), qb, pb, depth + 1));
                stack.push((qa, pa, qm, pm, depth + 1));
            }
            prev = next;
        }
        Ok(min_margin)
    }

    /// Every constraint on a new local path from `qa` to `qb`: IK polyline, exact collision
    /// check, view check. Returns the polyline.
    pub fn connect(
        &self,
        qa: &Vec5,
        qb: &Vec5,
        stats: &mut LocalStats,
    ) -> Result<Vec<Vec5>, PathFailure> {
        let end_lp;
        let lp = if self.measured.contains(qa) || self.measured.contains(qb) {
            end_lp = self.lp.clone().with_margins(self.end_margins);
            &end_lp
        } else {
            &self.lp
        };
        let poly = match lp.connect(qa, qb, stats) {
            Ok(poly) => poly,
            // the workspace line cannot be followed (a branch change, a limit on the way): the
            // joint line, under the same checks
            Err(
                LocalFailure::Jump
                | LocalFailure::EndMismatch
                | LocalFailure::Limits
                | LocalFailure::OutOfReach,
            ) => lp.joint_line(qa, qb, stats).map_err(PathFailure::Local)?,
            Err(e) => return Err(PathFailure::Local(e)),
        };
        self.view_check(&poly, &mut stats.checked_states)
            .map_err(PathFailure::View)?;
        Ok(poly)
    }

    /// Collision and view checks of an arbitrary joint polyline (a smoothed path from end to
    /// end, so under [`Self::end_margins`]).
    pub fn check_polyline(
        &self,
        poly: &[Vec5],
        stats: &mut LocalStats,
    ) -> Result<f64, PathFailure> {
        let lp = self.lp.clone().with_margins(self.end_margins);
        if poly.iter().any(|q| !lp.margins.within_limits(lp.robot, q)) {
            return Err(PathFailure::Local(LocalFailure::Limits));
        }
        if !lp.one_branch(poly) {
            return Err(PathFailure::Local(LocalFailure::Jump));
        }
        lp.certify(poly, stats).map_err(PathFailure::Local)?;
        self.view_check(poly, &mut stats.checked_states)
            .map_err(PathFailure::View)
    }
}
