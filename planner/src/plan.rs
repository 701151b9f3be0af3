//! What a query starts from and what it returns: [`QueryInput`], [`Plan`] with its
//! [`PlanReport`], and [`PlanError`] with its [`FailureKind`]. Plain data: no module of the crate
//! is imported here, so the query and the post-processing can both use these types.

use model::{Intrinsics, Reference, Vec5};
use nalgebra::Point2;

/// What a query needs: pixels only, plus the start configuration and the estimated camera.
#[derive(Debug, Clone, PartialEq)]
pub struct QueryInput {
    /// The initial image `s_i` (px), measured at `q_init`.
    pub s_init: Vec<Point2<f64>>,
    /// The desired image `s*` (px).
    pub s_desired: Vec<Point2<f64>>,
    /// The arm's configuration when `s_init` was taken.
    pub q_init: Vec5,
    /// Estimated intrinsics `C^`.
    pub intrinsics: Intrinsics,
    /// Estimated desired depth `d^*` (m).
    pub d_star: f64,
    /// Relative uncertainty of `intrinsics` the path is planned over
    /// ([`model::camera::IntrinsicsBox`]); 0 plans with the estimate alone.
    pub intrinsics_uncertainty: f64,
    /// When no path holds over the set, plan with the estimate alone
    /// ([`PlanReport::uncertainty_held`] is then 0).
    pub uncertainty_fallback: bool,
}

/// Why a query failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FailureKind {
    /// The images or parameters are unusable.
    InvalidInput,
    /// `q_init` itself violates a constraint.
    StartInvalid,
    /// No decomposition and IK branch gives a goal the arm reaches under the constraints.
    GoalUnreachable,
    /// No roadmap node can be reached from `q_init` under the constraints.
    StartNotConnectable,
    /// No roadmap node reaches `q_goal` under the constraints.
    GoalNotConnectable,
    /// Start and goal are connected to the roadmap but no path satisfies the constraints.
    NoPath,
}

impl FailureKind {
    /// Short machine-readable code (`--json`'s `reason` starts with it).
    pub fn code(&self) -> &'static str {
        match self {
            FailureKind::InvalidInput => "invalid_input",
            FailureKind::StartInvalid => "start_invalid",
            FailureKind::GoalUnreachable => "goal_unreachable",
            FailureKind::StartNotConnectable => "start_not_connectable",
            FailureKind::GoalNotConnectable => "goal_not_connectable",
            FailureKind::NoPath => "no_path",
        }
    }
}

/// A failed query: what and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {message}", kind.code())]
pub struct PlanError {
    pub kind: FailureKind,
    pub message: String,
    /// Time spent before failing (ms).
    pub query_ms: f64,
    /// Configurations checked before failing, every pass (`[planner] max_query_states`).
    pub checked_states: u64,
}

impl PlanError {
    /// A failure of `kind`; its time is filled in by the query.
    pub fn new(kind: FailureKind, message: impl Into<String>) -> PlanError {
        PlanError {
            kind,
            message: message.into(),
            query_ms: 0.0,
            checked_states: 0,
        }
    }
}

/// Figures of a successful or failed search.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SearchStats {
    pub goal_candidates: usize,
    pub goals_tried: usize,
    pub start_links: usize,
    pub goal_links: usize,
    pub expanded: usize,
    pub edges_checked: usize,
    pub edges_failed: usize,
    pub checked_states: u64,
    /// Intrinsics hypotheses every path state passed besides the estimate (the corners of the
    /// uncertainty set, [`crate::uncertainty`]).
    pub hypotheses: usize,
    /// Corners of the set the measured images rule out: no homography decomposition explains
    /// them, or they predict `q_init` or the goal occluded (`View::drop_contradicted`).
    pub hypotheses_dropped: usize,
    /// The query's candidate nodes: the roadmap nodes its ends' link search may try (the `5k`
    /// nearest within `2D` of `q_init` and of the goal), for the last goal tried.
    pub candidate_nodes: usize,
    /// Of those, the ones whose own state passes the view constraints (sees the target).
    pub candidate_nodes_visible: usize,
    /// Camera poses drawn for view samples ([`crate::query`], view sampling), all goals and
    /// rounds tried (so are the next three).
    pub view_draws: usize,
    /// Valid view samples added to the graph.
    pub view_samples: usize,
    /// View samples with at least one checked edge.
    pub view_samples_connected: usize,
    /// Checked edges at view samples.
    pub view_edges: usize,
    /// Samples of the route graph (`query` module docs, item 4).
    pub route_states: usize,
    /// Its searches ([`crate::route::RouteSearch`]) ...
    pub route_rounds: usize,
    /// ... the links they checked ...
    pub route_links_checked: usize,
    /// ... and whether one found the route.
    pub route_found: bool,
}

impl SearchStats {
    /// The share of the candidate nodes that see the target (`NaN` without candidates).
    pub fn visible_share(&self) -> f64 {
        self.candidate_nodes_visible as f64 / self.candidate_nodes as f64
    }

    /// One line on the candidate nodes and the view samples, for reports and failures.
    pub fn view_summary(&self) -> String {
        format!(
            "{} of {} candidate nodes see the target ({:.1} %); {} view samples from {} draws, {} \
             connected by {} edges",
            self.candidate_nodes_visible,
            self.candidate_nodes,
            100.0 * self.visible_share(),
            self.view_samples,
            self.view_draws,
            self.view_samples_connected,
            self.view_edges
        ) + &if self.route_rounds > 0 {
            format!(
                "; route graph of {} samples: {} after {} searches checking {} links",
                self.route_states,
                if self.route_found {
                    "joined"
                } else {
                    "no route"
                },
                self.route_rounds,
                self.route_links_checked
            )
        } else {
            String::new()
        }
    }
}

/// The report of a plan (`vservo plan --json` prints it).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanReport {
    pub roadmap_nodes: usize,
    /// Nodes of the A* path, start and goal included.
    pub path_nodes: usize,
    /// Waypoints after smoothing, start and goal included.
    pub waypoints: usize,
    /// When the reference passes each interior waypoint of the path (s).
    pub waypoint_times_s: Vec<f64>,
    pub samples: usize,
    pub duration_s: f64,
    /// Smallest margin of s*(t) inside the image, evaluated every millisecond (px).
    pub min_fov_margin_px: f64,
    /// Smallest distance of a joint to its limit over the reference's samples (deg); at least
    /// `[planner] joint_limit_margin_deg`.
    pub min_joint_margin_deg: f64,
    /// Smallest clearance over the reference's samples (m); at least `[planner]
    /// min_clearance_m` (between samples too, by the certified check).
    pub min_clearance_m: f64,
    /// Goal selection, connection and A* (Algorithm 3), in ms.
    pub query_ms: f64,
    /// Post-processing and the reference, in ms.
    pub post_ms: f64,
    pub goal_blend_px: f64,
    /// The smoothing applied (`none`, `shortcut`, `spline`, or `shortcut (spline rejected: ..)`),
    /// with `(polyline timing: ..)` when the smooth curve was rejected (`post` module docs).
    pub smoothing: String,
    pub path_cost: f64,
    pub q_goal: Vec5,
    pub goal_residual_m: f64,
    pub goal_residual_rad: f64,
    pub goal_image_error_px: f64,
    /// The camera's travel against the straight line between the ends.
    pub camera_path: crate::post::CameraPath,
    pub search: SearchStats,
    /// The relative intrinsics uncertainty the path holds over: the query's
    /// `intrinsics_uncertainty`, or 0 when no path held over the set and the query fell back to
    /// the estimate alone ([`QueryInput::uncertainty_fallback`]).
    pub uncertainty_held: f64,
}

impl PlanReport {
    /// Whether a path that holds over the `held` intrinsics uncertainty was planned by the
    /// fallback to the estimate alone when the `asked` set left none.
    pub fn fell_back(asked: f64, held: f64) -> bool {
        held < asked
    }

    /// The warning a user sees when the query asked for `asked` intrinsics uncertainty and the
    /// path holds over less (it fell back to the estimate alone); `None` otherwise.
    pub fn fallback_warning(asked: f64, held: f64) -> Option<String> {
        Self::fell_back(asked, held).then(|| {
            format!(
                "warning: no path holds over the {} % intrinsics uncertainty set; this one keeps \
                 the view constraints under the estimate alone ([estimate] uncertainty_fallback)",
                100.0 * asked
            )
        })
    }
}

/// A plan: the reference file and its report.
#[derive(Debug, Clone)]
pub struct Plan {
    pub reference: Reference,
    pub report: PlanReport,
    /// The certified joint path the reference follows (every vertex is a reference sample).
    pub path: Vec<Vec5>,
    /// The reconstruction (Sec. 3.2) of the goal the plan reaches, under the estimate.
    pub reconstruction: model::homography::Reconstruction,
}
