//! The visual grasp's parameters, phases, observer, outcome and errors ([`super::execute_grasp`]).

use ec_control::{EeCommand, Interrupt, Look, PbvsGains, RunError};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::judge::GraspFailure;

use super::error::{check, VisionError};
use super::estimate::GraspEstimate;
use super::height_map::DepthYawParams;
use super::knob::KnobPrior;
use super::yaw_prior::YawPrior;

/// Where to scan when the first look finds nothing: a tour (`moves::stops`) of `region` in the plane
/// across the approach around the observation pose ([`GraspParams::observation_pose`]), `advance`
/// closer to the surface than it, a look at each stop; stops the hand would take below the
/// [`GraspParams::floor`] are raised.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SearchParams {
    /// How far the stops lie from the observation pose along the approach (m).
    pub advance: f64,
    /// The stops' offsets from the observation pose across the approach, in the approach frame
    /// (its x range, y range; m): for a grasp from above, the base x and y.
    pub region: ((f64, f64), (f64, f64)),
    /// Spacing of the stops (m).
    pub step: f64,
    /// Simulated time the search may take (s).
    pub timeout: f64,
}

impl Default for SearchParams {
    /// A Panda's table-top workspace in front of it, from the observation pose 0.5 m above the
    /// table (x 0.3–0.7 m, y ±0.4 m). From a TCP 0.35 m above the table the camera sees about
    /// 0.43 × 0.32 m of it, so 0.15 m stops overlap; a detector trained on one knob finds other
    /// knobs far more often from there than from 0.5 m (lock 3's ball: ~50 % of the views at
    /// 0.35–0.40 m of camera distance against none beyond 0.4 m). The 28 stops take ~2 s each:
    /// 60 s is one pass. (Locks at |y| 0.36–0.44: y ±0.3 found 6 of 10, ±0.4 all 10.)
    fn default() -> Self {
        Self { advance: 0.15, region: ((-0.2, 0.2), (-0.4, 0.4)), step: 0.15, timeout: 60.0 }
    }
}

/// Where the grasp's yaw comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum YawSource {
    /// The depth geometry around the detection ([`super::depth_yaw`]) with the learned
    /// [`YawPrior`]; a look whose geometry is not believable keeps the yaw fused so far (the
    /// detector's yaw head only until a first believable look).
    Geometry,
    /// The detector's yaw head on every look.
    Head,
}

/// How the grasp's yaw is estimated and fused over the approach.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct YawParams {
    pub source: YawSource,
    /// From the model card (learned on its dataset's labels); [`YawSource::Geometry`] without a
    /// prior falls back to the head.
    pub prior: Option<YawPrior>,
    /// The demonstrated gripper width (m): the scale of the geometry's window.
    pub grasp_width: f64,
    pub depth: DepthYawParams,
    /// A believable yaw within this (rad) of the fused one refines it; one farther feeds a
    /// rival yaw, which takes over once its evidence (the sum of its looks' edge ratios) exceeds
    /// the fused yaw's.
    pub jump_gate: f64,
    /// Weight of a new believable yaw in the fused one (base frame).
    pub fuse_weight: f64,
    /// Evidence fades by this factor with every believable look.
    pub evidence_fade: f64,
}

impl YawParams {
    /// The prior the geometry's yaw needs, when the geometry is the source and one was learned.
    pub fn geometry_prior(&self) -> Option<YawPrior> {
        self.prior.filter(|_| self.source == YawSource::Geometry)
    }
}

impl Default for YawParams {
    fn default() -> Self {
        Self {
            source: YawSource::Geometry,
            prior: None,
            grasp_width: 0.03,
            depth: DepthYawParams::default(),
            jump_gate: 0.35,
            fuse_weight: 0.5,
            evidence_fade: 0.9,
        }
    }
}

/// The hand's lowest point stays this high above the table (m).
pub const DEFAULT_FLOOR: f64 = 0.03;

/// Parameters of [`super::execute_grasp`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GraspParams {
    /// Held still before a look from rest (s).
    pub observe_settle: f64,
    /// Simulated time between estimates while servoing (s).
    pub refresh_period: f64,
    /// Camera-to-target distance (m) below which the estimate is no longer refreshed.
    pub min_range: f64,
    /// The pre-grasp pose lies this far above the estimate, against the approach (m) …
    pub pregrasp_height: f64,
    /// … and the descent starts once the TCP is this close to it (m) …
    pub pregrasp_tolerance: f64,
    /// … and the last `steady_looks` estimates lie within `steady_tolerance` (m) of the newest: a
    /// part still being moved would leave the estimate frozen for the descent behind.
    pub steady_looks: usize,
    pub steady_tolerance: f64,
    /// Once the estimate has been steady, a look's estimate farther than `position_gate` (m) plus
    /// `part_speed` (m/s) times the time since the last accepted one (at most 1 s of it) is an
    /// outlier and is dropped: close to a bar a detection may fire on another part of the cabinet
    /// (drawer 2: 3 of 4 failures, an estimate 4–16 cm off late in the approach, taken as the
    /// target). A hook moves a part by a few cm/s. During the descent an estimate deeper along the
    /// approach than the last by more than `position_gate` is an outlier too, however long since.
    pub position_gate: f64,
    pub part_speed: f64,
    pub score_threshold: f64,
    /// Where the yaw cue is the grasped part's own axis (a bar), a detection from this score on
    /// counts when the depth at it shows that axis: a box detector cannot tell a uniform bar's
    /// middle from the rest of it, and scores it low (drawer 1's held-out funnel frames: top
    /// box median 0.50, 97 % at 0.2 or more).
    pub verified_score_threshold: f64,
    /// For a bar handle, the sidecar proposes raised bar-shaped parts where the model finds
    /// nothing (at a score between the two thresholds, so each is checked like any low-score
    /// bar detection).
    pub bar_proposals: bool,
    /// The grasp position below the surface seen at the box centre (the dataset's
    /// `grasp_below_surface`, m).
    pub below_surface: f64,
    /// Approaching without a new estimate for this long (s) is a lost target (on the way down the
    /// last estimate is kept).
    pub lost_timeout: f64,
    pub search: SearchParams,
    /// A target whose depth geometry is believable on fewer than one in this many estimates
    /// (checked from this many on) is not the demonstrated part: it is dropped and the grasp
    /// searches again, skipping detections within `reject_radius` (m) of it (0: never dropped).
    /// Only with a geometry yaw prior.
    pub verify_within: usize,
    pub reject_radius: f64,
    pub pbvs: PbvsGains,
    /// Finger opening during the approach, from which closing starts (m), and the grasp force (N).
    pub open_width: f64,
    pub close_force: f64,
    pub lift_height: f64,
    /// Speed of the search and lift moves (m/s).
    pub speed: f64,
    /// Simulated time the whole grasp may take (s).
    pub timeout: f64,
    pub yaw: YawParams,
    /// From the model card: where the grasp lies below the knob's top. With it (and
    /// `refine_position`), each estimate moves onto the top of the part the detection lies on
    /// ([`super::knob_top`]): a detector may fire beside a knob it has never seen.
    pub knob_prior: Option<KnobPrior>,
    pub refine_position: bool,
    /// The demonstrated grasp's approach direction (base frame): the grasp, its estimates and its
    /// yaw Ψ live in its [`super::ApproachFrame`]. Straight down for a lock; level toward the front
    /// for a drawer.
    pub approach: [f64; 3],
    /// The demonstrated grasp pose (base frame; x, y, z, qw, qx, qy, qz) from the model card, when
    /// known: a level approach observes from it ([`super::observation_pose_for`]).
    pub demonstrated_grasp: Option<[f64; 7]>,
    /// The turn about the approach (rad, from the demonstrated grasp's) a level observation pose
    /// takes: the funnel's roll centre, from the model card.
    pub observation_roll: f64,
    /// The lowest the hand may go (base z of its lowest point, m): the table top (z = 0) and a
    /// margin. Search stops are raised above it.
    pub floor: f64,
}

impl Default for GraspParams {
    /// 10 Hz refreshes follow a part moved at a few cm/s to within millimetres; the estimate is
    /// frozen 15 cm from the target (the last ~7 cm of the TCP's descent with the Panda's camera),
    /// above the funnel's bottom so the detector saw such views; 10 cm of pre-grasp height keeps
    /// the fingers clear of the part while the yaw aligns.
    fn default() -> Self {
        Self {
            observe_settle: 0.3,
            refresh_period: 0.1,
            min_range: 0.15,
            pregrasp_height: 0.10,
            pregrasp_tolerance: 0.01,
            steady_looks: 6,
            steady_tolerance: 0.003,
            position_gate: 0.03,
            part_speed: 0.03,
            score_threshold: 0.5,
            verified_score_threshold: 0.2,
            bar_proposals: true,
            below_surface: 0.0,
            lost_timeout: 1.0,
            search: SearchParams::default(),
            verify_within: 8,
            reject_radius: 0.05,
            pbvs: PbvsGains::default(),
            open_width: 0.08,
            close_force: 40.0,
            lift_height: 0.10,
            speed: 0.15,
            timeout: 90.0,
            yaw: YawParams::default(),
            knob_prior: None,
            refine_position: true,
            approach: [0.0, 0.0, -1.0],
            demonstrated_grasp: None,
            observation_roll: 0.0,
            floor: DEFAULT_FLOOR,
        }
    }
}

impl GraspParams {
    /// [`Self::demonstrated_grasp`] as a pose.
    pub fn demonstrated_grasp_pose(&self) -> Option<Isometry3<f64>> {
        self.demonstrated_grasp.map(|[x, y, z, qw, qx, qy, qz]| {
            Isometry3::from_parts(nalgebra::Translation3::new(x, y, z), nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qw, qx, qy, qz)))
        })
    }

    /// The observation pose grasps with these parameters start from.
    pub fn observation_pose(&self) -> Isometry3<f64> {
        match self.demonstrated_grasp_pose() {
            Some(grasp) => super::observation_pose_for(&grasp, self.observation_roll),
            None => super::observation_pose(),
        }
    }

    /// The frame of [`Self::approach`].
    pub fn frame(&self) -> super::ApproachFrame {
        super::ApproachFrame::from_approach(&nalgebra::Vector3::from(self.approach))
    }

    pub fn validate(&self) -> Result<(), VisionError> {
        check(self.observe_settle >= 0.0, "observe_settle", self.observe_settle, "must not be negative")?;
        check(self.refresh_period > 0.0, "refresh_period", self.refresh_period, "must be positive")?;
        check(self.min_range >= 0.0, "min_range", self.min_range, "must not be negative")?;
        check(self.pregrasp_height >= 0.0, "pregrasp_height", self.pregrasp_height, "must not be negative")?;
        check(self.pregrasp_tolerance > 0.0, "pregrasp_tolerance", self.pregrasp_tolerance, "must be positive")?;
        check(self.steady_tolerance > 0.0, "steady_tolerance", self.steady_tolerance, "must be positive")?;
        check(self.position_gate > 0.0, "position_gate", self.position_gate, "must be positive")?;
        check(self.part_speed >= 0.0, "part_speed", self.part_speed, "must not be negative")?;
        check(self.lost_timeout > 0.0, "lost_timeout", self.lost_timeout, "must be positive")?;
        check(self.reject_radius >= 0.0, "reject_radius", self.reject_radius, "must not be negative")?;
        check(self.search.step > 0.0, "search.step", self.search.step, "must be positive")?;
        check(self.search.advance.is_finite(), "search.advance", self.search.advance, "must be a number")?;
        let norm = (self.approach[0].powi(2) + self.approach[1].powi(2) + self.approach[2].powi(2)).sqrt();
        check(norm > 1e-6 && norm.is_finite(), "approach", norm, "must be a direction (a non-zero vector)")?;
        check(self.floor.is_finite(), "floor", self.floor, "must be a number")?;
        let ((x0, x1), (y0, y1)) = self.search.region;
        check(x0 <= x1 && y0 <= y1, "search.region", x1 - x0, "ranges must be (low, high)")?;
        check(self.speed > 0.0, "speed", self.speed, "must be positive")?;
        check(self.yaw.grasp_width > 0.0, "yaw.grasp_width", self.yaw.grasp_width, "must be positive")?;
        check(self.yaw.depth.window_factor >= 1.0, "yaw.depth.window_factor", self.yaw.depth.window_factor, "must be at least 1")?;
        check(self.yaw.depth.min_cell > 0.0, "yaw.depth.min_cell", self.yaw.depth.min_cell, "must be positive")?;
        check(self.yaw.jump_gate > 0.0, "yaw.jump_gate", self.yaw.jump_gate, "must be positive")?;
        check((0.0..=1.0).contains(&self.yaw.fuse_weight) && self.yaw.fuse_weight > 0.0, "yaw.fuse_weight", self.yaw.fuse_weight, "must be in (0, 1]")?;
        check((0.0..1.0).contains(&self.yaw.evidence_fade), "yaw.evidence_fade", self.yaw.evidence_fade, "must be in [0, 1)")?;
        check(self.timeout > 0.0, "timeout", self.timeout, "must be positive")
    }
}

/// What the grasp is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspPhase {
    Observe,
    Search,
    Approach,
    /// At the pre-grasp pose, to another branch of the arm in joint space (see
    /// [`super::reach::other_branch`]), then the approach again.
    Rebranch,
    Descend,
    Close,
    Lift,
}

/// Told about every step, every phase and every look (with the estimate chosen from it); an
/// [`Interrupt`] stops the grasp, as in the contact augmentation's observer.
pub trait GraspObserver<P> {
    fn step(&mut self, plant: &P, command: &EeCommand, phase: GraspPhase) -> Result<(), Interrupt>;
    fn phase(&mut self, _plant: &P, _phase: GraspPhase) -> Result<(), Interrupt> {
        Ok(())
    }
    fn look(&mut self, _plant: &P, _look: &Look, _estimate: Option<&GraspEstimate>) -> Result<(), Interrupt> {
        Ok(())
    }
}

/// No observer.
impl<P> GraspObserver<P> for () {
    fn step(&mut self, _: &P, _: &EeCommand, _: GraspPhase) -> Result<(), Interrupt> {
        Ok(())
    }
}

/// How the grasp went.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GraspOutcome {
    /// Closed at the estimated grasp pose and lifted.
    pub reached: bool,
    pub phase_failed: Option<GraspPhase>,
    /// The visual grasp's own stop: [`GraspFailure::NothingDetected`], `LostTarget`,
    /// `Collision` or `Timeout`.
    pub reason: Option<GraspFailure>,
    /// Looks taken and the estimates they gave.
    pub looks: usize,
    pub estimates: usize,
    pub searched: bool,
    /// Looks whose depth geometry gave a believable yaw, those whose yaw jumped from the fused
    /// one without the next look agreeing, and those with an estimate but no believable yaw.
    pub yaw_believable: usize,
    pub yaw_jumps_rejected: usize,
    /// Looks whose estimate lay beyond the position gate of a steady estimate (dropped).
    #[serde(default)]
    pub position_jumps_rejected: usize,
    pub yaw_unverified: usize,
    /// Targets given up on the way (lost, or never verified by their geometry) before searching
    /// again.
    #[serde(default)]
    pub targets_dropped: usize,
    /// The estimate the grasp went to (the last one).
    pub final_estimate: Option<Isometry3<f64>>,
    /// The TCP's pose in the frame of the part's grasp as seen: a bar held turned about the
    /// finger axis for the joints (the part's grasp frame is `final_pose · held⁻¹`).
    #[serde(default = "Isometry3::identity")]
    pub held: Isometry3<f64>,
    /// TCP pose and finger opening at the end.
    pub final_pose: Isometry3<f64>,
    pub gripper_width: f64,
    /// Simulated time taken (s).
    pub duration: f64,
}

/// Why a grasp could not go on.
#[derive(Debug, thiserror::Error)]
pub enum GraspError<E: std::error::Error + 'static> {
    #[error(transparent)]
    Run(#[from] RunError<E>),
    #[error(transparent)]
    Params(#[from] VisionError),
}
