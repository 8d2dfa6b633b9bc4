//! One look's grasp estimate in the approach frame: refined onto the part the detection lies on,
//! its yaw cue measured, and the single-frame estimate evaluations use.

use ec_control::{Detection, Look};
use nalgebra::{Isometry3, Translation3, Vector3};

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

/// An estimate (base frame) that lies farther than `gate` (m) from the last accepted grasp `last`,
/// or, with `depth_gate`, deeper than it along `last`'s approach axis by more than that: an
/// outlier. On the way down a bar fills little of its box and the box's median depth may fall on
/// what stands behind it: drawer 2's last estimates jumped 32–35 mm deep, onto the drawer front,
/// inside a distance gate grown to 6 cm by a second without a look, and the hand drove into the
/// front (2 of its 4 collisions at n = 50).
pub(super) fn is_outlier(estimate: &Isometry3<f64>, last: &Isometry3<f64>, gate: f64, depth_gate: Option<f64>) -> bool {
    let moved = estimate.translation.vector - last.translation.vector;
    let deeper = moved.dot(&(last.rotation * Vector3::z()));
    moved.norm() > gate || depth_gate.is_some_and(|g| deeper > g)
}

/// The part stands still: the last `looks` estimates (`recent`, newest last) lie within
/// `tolerance` (m) of the newest.
pub(super) fn is_steady(recent: &[Vector3<f64>], looks: usize, tolerance: f64) -> bool {
    let Some(newest) = recent.last() else { return false };
    recent.len() >= looks && recent.iter().all(|e| (e - newest).norm() <= tolerance)
}

/// The part is followed while it moves: the last `looks` estimates each lie within `tolerance`
/// (m) of the one before. A cabinet pushed during the approach never stood still, so the position
/// gate never held, and a box on the front or the cabinet 5–8 cm from the bar was taken (drawer
/// 2: 3 of the 4 failed grasps recorded).
pub(super) fn is_followed(recent: &[Vector3<f64>], looks: usize, tolerance: f64) -> bool {
    recent.len() >= looks.max(2) && recent.windows(2).all(|w| (w[1] - w[0]).norm() <= tolerance)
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn a_part_moved_at_a_steady_pace_is_followed_but_not_steady() {
        // 1.5 mm per look, as drawer 2's cabinet pushed during the approach (0.1 s between looks).
        let moving: Vec<Vector3<f64>> = (0..6).map(|i| Vector3::new(0.6 + 0.0015 * f64::from(i), 0.0, 0.27)).collect();
        assert!(!is_steady(&moving, 6, 0.003));
        assert!(is_followed(&moving, 6, 0.003));
        // Too few looks, or one jump onto what stands behind the bar: not followed.
        assert!(!is_followed(&moving[..5], 6, 0.003));
        let mut jumped = moving.clone();
        jumped[3].x += 0.05;
        assert!(!is_followed(&jumped, 6, 0.003));
        // Standing still is both.
        let still = vec![Vector3::new(0.6, 0.0, 0.27); 6];
        assert!(is_steady(&still, 6, 0.003) && is_followed(&still, 6, 0.003));
    }

    #[test]
    fn a_jump_deeper_along_the_approach_is_an_outlier_on_the_way_down() {
        // A level grasp approaching along base +x.
        let level = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        let last = Isometry3::from_parts(Translation3::new(0.6, 0.1, 0.27), level);
        let at = |dx: f64, dy: f64| Isometry3::from_parts(Translation3::new(0.6 + dx, 0.1 + dy, 0.27), level);
        // 3.3 cm deeper: within a grown 6 cm gate, an outlier only with the depth gate.
        assert!(!is_outlier(&at(0.033, 0.0), &last, 0.06, None));
        assert!(is_outlier(&at(0.033, 0.0), &last, 0.06, Some(0.03)));
        // As far toward the camera or to the side: not deeper, kept.
        assert!(!is_outlier(&at(-0.033, 0.0), &last, 0.06, Some(0.03)));
        assert!(!is_outlier(&at(0.0, 0.033), &last, 0.06, Some(0.03)));
        // Beyond the distance gate: an outlier either way.
        assert!(is_outlier(&at(0.0, 0.07), &last, 0.06, None));
    }
}
