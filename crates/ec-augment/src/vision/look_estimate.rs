//! One look's grasp estimate in the approach frame: refined onto the part the detection lies on,
//! its yaw cue measured, and the single-frame estimate evaluations use.

use ec_control::{Detection, Look};
use nalgebra::{Isometry3, Translation3};

use super::approach::{facing_turn, turned_about_vertical, ApproachFrame};
use super::depth_yaw::DepthYaw;
use super::estimate::{estimate_grasp, with_finger_yaw, GraspEstimate};
use super::grasp_types::{GraspParams, YawParams};
use super::knob::knob_top;
use super::part_axis::part_footprint;
use super::yaw_prior::YawCue;

/// `estimate` (approach frame) in the base frame, turned to face the surface it measured.
pub(super) fn in_base(frame: &ApproachFrame, estimate: GraspEstimate) -> GraspEstimate {
    GraspEstimate { pose: turned_about_vertical(&frame.pose_to_base(&estimate.pose), estimate.facing), ..estimate }
}

/// The depth at `estimate` (approach frame) shows a part with an axis.
pub(super) fn shows_a_bar(look: &Look, estimate: &GraspEstimate, params: &GraspParams) -> bool {
    let near = nalgebra::Point3::from(estimate.pose.translation.vector);
    part_footprint(look, &near, params.yaw.grasp_width, &params.yaw.depth).is_some_and(|f| f.believable(&params.yaw.depth))
}

/// The prior's yaw cue around `estimate` on `look` (both in the approach frame), if any.
pub(super) fn measure_yaw(look: &Look, estimate: &GraspEstimate, params: &YawParams, cue: YawCue) -> Option<DepthYaw> {
    let centre = nalgebra::Point3::from(estimate.pose.translation.vector);
    cue.measure(look, &centre, params.grasp_width, &params.depth)
}

/// `estimate` moved onto the top of the part it lies on, the knob prior's depth below it (as is
/// without a knob prior, with `refine_position` off, or where the depth shows no part): a knob's
/// top ([`knob_top`]), or — where the yaw cue is the grasped part's own axis — the middle of the
/// bar's footprint ([`part_footprint`]), whose middle along the bar comes from `reference` (an
/// earlier estimate; this one without) where the view cuts both its ends off. `look`, `estimate`
/// and `reference` in the approach frame.
pub fn refine(
    look: &Look,
    estimate: GraspEstimate,
    params: &GraspParams,
    reference: Option<&nalgebra::Point3<f64>>,
    seen_length: Option<f64>,
) -> GraspEstimate {
    let Some(prior) = params.knob_prior.filter(|_| params.refine_position) else { return estimate };
    let near = nalgebra::Point3::from(estimate.pose.translation.vector);
    let (width, depth) = (params.yaw.grasp_width, &params.yaw.depth);
    // A bar's footprint also gives the surface it stands on, which a level grasp turns to face.
    // Where the image cuts one end off, the middle is half a length from the other: this bar's
    // own, as an earlier look saw it whole, before the learned one (drawer 2's bar is 100 mm,
    // drawer 1's 120: half the learned length put 6 of 50 grasps 12 mm along the bar).
    let top = match params.yaw.prior.map(|p| p.cue) {
        Some(YawCue::PartAxis) => part_footprint(look, &near, width, depth).map(|f| {
            let whole = (!f.clipped).then(|| f.length());
            (f.grasp_point(reference.unwrap_or(&near), seen_length.or(prior.length)), facing_turn(&params.frame(), &f.surface_normal()), whole)
        }),
        _ => knob_top(look, &near, width, depth).map(|k| (k.top, 0.0, None)),
    };
    match top {
        Some((top, facing, whole_length)) => {
            let position = Translation3::new(top.x, top.y, top.z - prior.below_top);
            GraspEstimate { pose: Isometry3::from_parts(position, estimate.pose.rotation), facing, whole_length, ..estimate }
        }
        None => estimate,
    }
}

/// One look's grasp estimate from `detection` as the grasp loop makes it, without fusion over
/// looks: refined onto the knob's top ([`refine`]), its yaw from the prior's cue where that is
/// believable and `params` has a yaw prior (else the yaw head's); and the cue's measurement (of
/// the edges without a prior). The estimate is in the base frame, the measurement's yaw about
/// the approach. For evaluations of single frames.
pub fn estimate_grasp_with_yaw(look: &Look, detection: &Detection, params: &GraspParams) -> Option<(GraspEstimate, Option<DepthYaw>)> {
    let frame = params.frame();
    let work = frame.look(look);
    let estimate = refine(&work, estimate_grasp(&work, detection, params.below_surface)?, params, None, None);
    let prior = params.yaw.geometry_prior();
    let measured = measure_yaw(&work, &estimate, &params.yaw, prior.map_or(YawCue::Edges, |p| p.cue));
    let estimate = match (measured.filter(|m| m.believable), prior) {
        (Some(m), Some(prior)) => GraspEstimate { pose: with_finger_yaw(&estimate.pose, prior.finger_yaw(m.edge_yaw)), ..estimate },
        _ => estimate,
    };
    Some((in_base(&frame, estimate), measured))
}
