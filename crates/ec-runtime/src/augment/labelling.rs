//! Labelling one dataset frame (`ec augment vision`): its grasp label from kinematics and the
//! intrinsics, what it shows of the yaw and knob cues, its PNGs — all on any thread
//! ([`LabelContext::label`]) — and the in-order part that writes it and gathers the priors
//! ([`Committed`]).

use std::collections::BTreeMap;

use ec_augment::vision::{
    finger_yaw, knob_top, label_with_margin, part_footprint, surface_offset, upper_median, ApproachFrame, DepthYawParams, KnobPrior, YawCue, YawPrior,
    MIN_ELONGATION,
};
use ec_control::Look;
use nalgebra::Point3;
use serde_json::json;

use super::dataset::{DatasetWriter, EncodedFrame, Job};
use super::demonstration::DemoSource;

/// What a labelled frame needs besides itself.
pub(crate) struct LabelContext<'d> {
    pub demo: &'d DemoSource,
    /// How far behind the seen surface the grasp may lie and still count as visible (m).
    pub margin: f64,
    pub frame: ApproachFrame,
}

/// A frame labelled, measured and encoded, ready to be committed.
pub(crate) struct LabelledFrame {
    encoded: EncodedFrame,
    cues: Option<CueMeasures>,
    /// The grasp's depth below the visible surface (positive frames).
    offset: Option<f64>,
}

impl LabelContext<'_> {
    pub(crate) fn new(demo: &DemoSource, margin: f64) -> LabelContext<'_> {
        LabelContext { demo, margin, frame: ApproachFrame::of_grasp(&demo.grasp().pose) }
    }

    pub(crate) fn label(&self, index: usize, look: Look, rgb: Vec<u8>, width: u32, height: u32) -> anyhow::Result<LabelledFrame> {
        let grasp = self.demo.grasp();
        let label = label_with_margin(&look.camera_pose, &look.intrinsics, &grasp.pose, grasp.width, Some(&look.depth), self.margin);
        let offset = if label.visible { surface_offset(&self.frame.look(&look), &label) } else { None };
        let cues = label.visible.then(|| CueMeasures::of(&self.frame, &look, self.demo));
        let job = Job { index, time: look.time, width, height, rgb, depth: look.depth, label, camera_pose: look.camera_pose };
        Ok(LabelledFrame { encoded: job.encode()?, cues, offset })
    }
}

/// The dataset being written and the priors being gathered, one labelled frame after another.
pub(crate) struct Committed {
    pub writer: DatasetWriter,
    pub priors: PriorSamples,
    /// The grasp's depth below the visible surface, per positive frame.
    pub offsets: Vec<f64>,
}

impl Committed {
    pub(crate) fn new(writer: DatasetWriter) -> Self {
        Self { writer, priors: PriorSamples::new(), offsets: Vec::new() }
    }

    pub(crate) fn commit(&mut self, frame: LabelledFrame) -> anyhow::Result<()> {
        self.writer.write(frame.encoded)?;
        self.priors.add(frame.cues);
        self.offsets.extend(frame.offset);
        Ok(())
    }
}

/// What one visible frame shows of each cue, in the demonstrated approach's frame.
struct CueMeasures {
    knob: Option<(Point3<f64>, Point3<f64>)>,
    bar: Option<(Point3<f64>, Point3<f64>)>,
    length: Option<f64>,
    elongation: Option<f64>,
    axis: Option<(f64, f64)>,
    edge: Option<(f64, f64)>,
}

impl CueMeasures {
    fn of(frame: &ApproachFrame, look: &Look, demo: &DemoSource) -> Self {
        let look = frame.look(look);
        let grasp_pose = frame.pose_to_work(&demo.grasp().pose);
        let grasp = Point3::from(grasp_pose.translation.vector);
        let (width, params) = (demo.grasp().width, DepthYawParams::default());
        let finger = finger_yaw(&(grasp_pose.rotation * nalgebra::Vector3::y()));
        let knob = knob_top(&look, &grasp, width, &params).map(|k| (k.top, grasp));
        let footprint = part_footprint(&look, &grasp, width, &params);
        let edge = YawCue::Edges.measure(&look, &grasp, width, &params).filter(|m| m.believable).map(|m| (m.edge_yaw, finger));
        Self {
            knob,
            bar: footprint.as_ref().map(|f| (f.grasp_point(&grasp, None), grasp)),
            length: footprint.as_ref().filter(|f| !f.clipped).map(|f| f.length()),
            elongation: footprint.as_ref().map(|f| f.elongation),
            axis: footprint.as_ref().filter(|f| f.believable(&params)).map(|f| (f.axis_yaw, finger)),
            edge,
        }
    }
}

/// Pairs (cue yaw, demonstrated finger yaw) from the labelled frames for each yaw cue, in the
/// demonstrated approach's frame, for the [`YawPrior`] the grasp's depth geometry needs: which
/// cue shows the grasp's yaw, and where the fingers sit relative to it, is learned from the
/// demonstration, not assumed.
pub(crate) struct PriorSamples {
    edges: Vec<(f64, f64)>,
    axes: Vec<(f64, f64)>,
    /// The grasped part's elongation on every visible frame that showed it.
    elongations: Vec<f64>,
    /// (the knob's top, the labelled grasp) and (the middle of the part's footprint, the grasp).
    knobs: Vec<(Point3<f64>, Point3<f64>)>,
    bars: Vec<(Point3<f64>, Point3<f64>)>,
    /// The part's length on the frames that showed it whole.
    lengths: Vec<f64>,
    tried: usize,
}

impl PriorSamples {
    fn new() -> Self {
        Self { edges: Vec::new(), axes: Vec::new(), elongations: Vec::new(), knobs: Vec::new(), bars: Vec::new(), lengths: Vec::new(), tried: 0 }
    }

    /// A frame's measures; `None` for a frame where the grasp was not visible.
    fn add(&mut self, cues: Option<CueMeasures>) {
        let Some(m) = cues else { return };
        self.tried += 1;
        self.knobs.extend(m.knob);
        self.bars.extend(m.bar);
        self.lengths.extend(m.length);
        self.elongations.extend(m.elongation);
        self.axes.extend(m.axis);
        self.edges.extend(m.edge);
    }

    /// The cue: the grasped part's own axis where it has one on most frames (a handle bar), else
    /// the edges around it (a knob on a lock).
    fn cue(&self) -> YawCue {
        let mut elongations = self.elongations.clone();
        match upper_median(&mut elongations) {
            Some(e) if e >= MIN_ELONGATION => YawCue::PartAxis,
            _ => YawCue::Edges,
        }
    }

    /// Into the dataset's description: `yaw_prior` (JSON, or null) and how many frames it used.
    pub(crate) fn describe(&self, meta: &mut BTreeMap<String, String>) {
        let cue = self.cue();
        let prior = YawPrior::learn(cue, if cue == YawCue::PartAxis { &self.axes } else { &self.edges });
        meta.insert("yaw_prior".into(), prior.map(|p| json!(p).to_string()).unwrap_or_else(|| "null".into()));
        meta.insert("yaw_prior_tried".into(), self.tried.to_string());
        let knob = match cue {
            YawCue::PartAxis => KnobPrior::learn(&self.bars).map(|k| KnobPrior { length: upper_median(&mut self.lengths.clone()), ..k }),
            YawCue::Edges => KnobPrior::learn(&self.knobs),
        };
        meta.insert("knob_prior".into(), knob.map(|p| json!(p).to_string()).unwrap_or_else(|| "null".into()));
    }
}
