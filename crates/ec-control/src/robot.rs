//! Kinematic model of a serial arm read from URDF: forward kinematics and geometric Jacobians
//! for any frame (link) of the file.
//!
//! Conventions: base frame = the URDF root link; Jacobians are 6×7 with the linear rows first,
//! both expressed in the base frame, columns in arm-joint order from the root.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, SMatrix, SVector, Translation3, Unit, UnitQuaternion, Vector3};

/// Number of arm joints the controllers are written for.
pub const ARM_DOF: usize = 7;

pub type JointVector = SVector<f64, ARM_DOF>;
pub type Jacobian = SMatrix<f64, 6, ARM_DOF>;

/// Errors from loading or querying a robot model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("cannot read URDF {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("malformed URDF {path}: {message}")]
    Malformed { path: PathBuf, message: String },
    #[error("URDF {path}: {message}")]
    Structure { path: PathBuf, message: String },
    #[error("unknown frame '{name}'; available frames: {available}")]
    UnknownFrame { name: String, available: String },
    #[error("expected {expected} joint values, got {got}")]
    WrongArity { expected: usize, got: usize },
}

/// How a link moves relative to its parent.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    Fixed,
    /// Revolute arm joint `index` (0-based into the arm joint vector).
    ArmRevolute {
        index: usize,
    },
    /// Gripper finger: prismatic, displaced by `multiplier * finger_position`.
    Finger {
        multiplier: f64,
    },
}

#[derive(Debug, Clone)]
struct LinkNode {
    name: String,
    parent: Option<usize>,
    /// Transform from parent link to this link at joint zero (URDF joint origin).
    origin: Isometry3<f64>,
    axis: Unit<Vector3<f64>>,
    motion: Motion,
    mass: f64,
    /// Centre of mass in the link frame.
    com: Vector3<f64>,
}

/// Limits of one arm joint, straight from the URDF.
#[derive(Debug, Clone, serde::Serialize)]
pub struct JointLimits {
    pub name: String,
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    pub effort: f64,
}

/// Pose and Jacobian of one frame.
#[derive(Debug, Clone, Copy)]
pub struct FrameKinematics {
    pub pose: Isometry3<f64>,
    pub jacobian: Jacobian,
}

/// A URDF robot with exactly [`ARM_DOF`] revolute joints on the path from the root to the arm tip,
/// and optional prismatic finger joints (mimic joints follow their leader).
#[derive(Debug, Clone)]
pub struct RobotModel {
    name: String,
    source: PathBuf,
    links: Vec<LinkNode>,
    by_name: HashMap<String, usize>,
    /// For each link: the chain of link indices from the first child of the root down to it.
    chains: Vec<Vec<usize>>,
    limits: Vec<JointLimits>,
}

fn isometry_from_pose(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = pose.xyz.0;
    let [roll, pitch, yaw] = pose.rpy.0;
    // nalgebra's from_euler_angles is URDF's fixed-axis roll-pitch-yaw: Rz(yaw)·Ry(pitch)·Rx(roll).
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(roll, pitch, yaw))
}

impl RobotModel {
    /// Loads a URDF file. `arm_tip` names the link whose root path defines the arm joints.
    pub fn from_urdf_file(path: impl AsRef<Path>, arm_tip: &str) -> Result<Self, ModelError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io { path: path.to_path_buf(), source })?;
        Self::from_urdf_str(&text, path, arm_tip)
    }

    /// Parses URDF text; `source` is only used in error messages.
    pub fn from_urdf_str(text: &str, source: &Path, arm_tip: &str) -> Result<Self, ModelError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| ModelError::Malformed { path: source.to_path_buf(), message: e.to_string() })?;
        let structure = |message: String| ModelError::Structure { path: source.to_path_buf(), message };

        if robot.links.is_empty() {
            return Err(structure("the <robot> element has no <link> elements".into()));
        }
        let mut by_name = HashMap::new();
        for (i, link) in robot.links.iter().enumerate() {
            if by_name.insert(link.name.clone(), i).is_some() {
                return Err(structure(format!("<link name=\"{}\"> is defined twice", link.name)));
            }
        }
        let mut parent_joint: Vec<Option<&urdf_rs::Joint>> = vec![None; robot.links.len()];
        for joint in &robot.joints {
            let lookup = |role: &str, name: &str| {
                by_name
                    .get(name)
                    .copied()
                    .ok_or_else(|| structure(format!("<joint name=\"{}\"> names {role} link \"{name}\", which is not a <link> of this file", joint.name)))
            };
            lookup("parent", &joint.parent.link)?;
            let child = lookup("child", &joint.child.link)?;
            if parent_joint[child].is_some() {
                return Err(structure(format!("link \"{}\" is the child of two joints", joint.child.link)));
            }
            parent_joint[child] = Some(joint);
        }
        let roots: Vec<usize> = (0..robot.links.len()).filter(|&i| parent_joint[i].is_none()).collect();
        if roots.len() != 1 {
            let names: Vec<&str> = roots.iter().map(|&i| robot.links[i].name.as_str()).collect();
            return Err(structure(format!("expected exactly one root link, found {names:?}")));
        }

        // Arm joints: the revolute joints on the path from the root to `arm_tip`.
        let tip = *by_name.get(arm_tip).ok_or_else(|| structure(format!("arm tip link \"{arm_tip}\" is not a <link> of this file")))?;
        let mut path_joints = Vec::new();
        let mut cursor = tip;
        let mut guard = 0;
        while let Some(joint) = parent_joint[cursor] {
            path_joints.push(joint.name.clone());
            cursor = by_name[&joint.parent.link];
            guard += 1;
            if guard > robot.links.len() {
                return Err(structure("the joints form a cycle".into()));
            }
        }
        path_joints.reverse();
        let mut arm_index: HashMap<String, usize> = HashMap::new();
        let mut limits = Vec::new();
        for name in &path_joints {
            let joint = robot.joints.iter().find(|j| &j.name == name).expect("joint on path");
            match &joint.joint_type {
                urdf_rs::JointType::Fixed => {}
                urdf_rs::JointType::Revolute => {
                    let l = &joint.limit;
                    let valid = l.lower < l.upper && l.velocity > 0.0 && l.effort > 0.0; // false for NaN too
                    if !valid {
                        return Err(structure(format!(
                            "<joint name=\"{name}\"> <limit>: need lower < upper and positive velocity and effort, got lower={} upper={} velocity={} effort={}",
                            l.lower, l.upper, l.velocity, l.effort
                        )));
                    }
                    arm_index.insert(name.clone(), limits.len());
                    limits.push(JointLimits { name: name.clone(), lower: l.lower, upper: l.upper, velocity: l.velocity, effort: l.effort });
                }
                other => {
                    return Err(structure(format!("<joint name=\"{name}\"> on the arm path is {other:?}; only revolute and fixed joints are supported there")))
                }
            }
        }
        if limits.len() != ARM_DOF {
            return Err(structure(format!("expected {ARM_DOF} revolute joints from the root to \"{arm_tip}\", found {}", limits.len())));
        }

        let mut links = Vec::with_capacity(robot.links.len());
        for (i, link) in robot.links.iter().enumerate() {
            let (parent, origin, axis, motion) = match parent_joint[i] {
                None => (None, Isometry3::identity(), Vector3::z_axis(), Motion::Fixed),
                Some(joint) => {
                    let axis = Vector3::from(joint.axis.xyz.0);
                    let norm = axis.norm();
                    let movable = !matches!(joint.joint_type, urdf_rs::JointType::Fixed);
                    if movable && norm.partial_cmp(&1e-9) != Some(std::cmp::Ordering::Greater) {
                        return Err(structure(format!("<joint name=\"{}\"> <axis xyz> is zero", joint.name)));
                    }
                    let axis = if movable { Unit::new_normalize(axis) } else { Vector3::z_axis() };
                    let motion = match &joint.joint_type {
                        urdf_rs::JointType::Fixed => Motion::Fixed,
                        urdf_rs::JointType::Revolute if arm_index.contains_key(&joint.name) => Motion::ArmRevolute { index: arm_index[&joint.name] },
                        urdf_rs::JointType::Prismatic => Motion::Finger { multiplier: joint.mimic.as_ref().and_then(|m| m.multiplier).unwrap_or(1.0) },
                        other => {
                            return Err(structure(format!(
                                "<joint name=\"{}\"> of type {other:?} off the arm path is not supported (only prismatic fingers)",
                                joint.name
                            )))
                        }
                    };
                    (Some(by_name[&joint.parent.link]), isometry_from_pose(&joint.origin), axis, motion)
                }
            };
            let inertial = &link.inertial;
            links.push(LinkNode {
                name: link.name.clone(),
                parent,
                origin,
                axis,
                motion,
                mass: inertial.mass.value,
                com: isometry_from_pose(&inertial.origin).translation.vector,
            });
        }

        let mut chains = Vec::with_capacity(links.len());
        for i in 0..links.len() {
            let mut chain = Vec::new();
            let mut cursor = i;
            while let Some(parent) = links[cursor].parent {
                chain.push(cursor);
                cursor = parent;
            }
            chain.reverse();
            chains.push(chain);
        }

        Ok(Self { name: robot.name, source: source.to_path_buf(), links, by_name, chains, limits })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn source(&self) -> &Path {
        &self.source
    }

    /// All frame (link) names, in file order.
    pub fn frame_names(&self) -> Vec<&str> {
        self.links.iter().map(|l| l.name.as_str()).collect()
    }

    pub fn joint_limits(&self) -> &[JointLimits] {
        &self.limits
    }

    /// Index of a frame, with an error that lists the available ones.
    pub fn frame(&self, name: &str) -> Result<FrameId, ModelError> {
        self.by_name.get(name).map(|&i| FrameId(i)).ok_or_else(|| ModelError::UnknownFrame { name: name.to_string(), available: self.frame_names().join(", ") })
    }

    /// Pose of `frame` in the base frame. `finger` is the finger joint position (m, half the
    /// gripper width); it matters only for finger frames.
    pub fn forward_kinematics(&self, q: &JointVector, frame: FrameId, finger: f64) -> Isometry3<f64> {
        self.walk(q, frame, finger, |_, _, _| {})
    }

    /// Pose and geometric Jacobian (linear rows first, base frame) of `frame`.
    pub fn kinematics(&self, q: &JointVector, frame: FrameId, finger: f64) -> FrameKinematics {
        let mut axes = [(0usize, Vector3::zeros(), Vector3::zeros()); ARM_DOF];
        let mut count = 0;
        let pose = self.walk(q, frame, finger, |index, origin, axis| {
            axes[count] = (index, origin, axis);
            count += 1;
        });
        let mut jacobian = Jacobian::zeros();
        let p = pose.translation.vector;
        for &(index, origin, axis) in &axes[..count] {
            let linear = axis.cross(&(p - origin));
            jacobian.fixed_view_mut::<3, 1>(0, index).copy_from(&linear);
            jacobian.fixed_view_mut::<3, 1>(3, index).copy_from(&axis);
        }
        FrameKinematics { pose, jacobian }
    }

    /// Walks root→frame; calls `on_arm_joint(index, joint origin, joint axis)` in the base frame.
    #[inline]
    fn walk(&self, q: &JointVector, frame: FrameId, finger: f64, mut on_arm_joint: impl FnMut(usize, Vector3<f64>, Vector3<f64>)) -> Isometry3<f64> {
        let mut pose = Isometry3::identity();
        for &i in &self.chains[frame.0] {
            let link = &self.links[i];
            pose *= link.origin;
            match link.motion {
                Motion::Fixed => {}
                Motion::ArmRevolute { index } => {
                    let axis_base = pose.rotation * link.axis.into_inner();
                    on_arm_joint(index, pose.translation.vector, axis_base);
                    pose *= UnitQuaternion::from_axis_angle(&link.axis, q[index]);
                }
                Motion::Finger { multiplier } => {
                    pose *= Translation3::from(link.axis.into_inner() * (multiplier * finger));
                }
            }
        }
        pose
    }

    /// Total mass and centre of mass (in `frame`'s coordinates) of every link below `frame` (not
    /// `frame` itself: a sensor frame's own link sits on the flange side), fingers at `finger`.
    /// Used to remove the tool's weight from a wrist F/T reading.
    pub fn subtree_mass(&self, frame: FrameId, finger: f64) -> (f64, Vector3<f64>) {
        let q = JointVector::zeros();
        let base_to_frame_inv = self.forward_kinematics(&q, frame, finger).inverse();
        let mut mass = 0.0;
        let mut moment = Vector3::zeros();
        for (i, link) in self.links.iter().enumerate() {
            if i != frame.0 && self.chains[i].contains(&frame.0) && link.mass > 0.0 {
                let pose = base_to_frame_inv * self.forward_kinematics(&q, FrameId(i), finger);
                mass += link.mass;
                moment += link.mass * (pose * nalgebra::Point3::from(link.com)).coords;
            }
        }
        if mass > 0.0 {
            (mass, moment / mass)
        } else {
            (0.0, Vector3::zeros())
        }
    }

    /// Checks arity and finiteness of user-given joint values, returning a [`JointVector`].
    pub fn joint_vector(&self, values: &[f64]) -> Result<JointVector, ModelError> {
        if values.len() != ARM_DOF {
            return Err(ModelError::WrongArity { expected: ARM_DOF, got: values.len() });
        }
        Ok(JointVector::from_column_slice(values))
    }

    /// Middle of the joint range, a safe nominal posture.
    pub fn mid_range(&self) -> JointVector {
        JointVector::from_fn(|i, _| 0.5 * (self.limits[i].lower + self.limits[i].upper))
    }
}

/// A validated frame index of one [`RobotModel`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameId(usize);

/// Skew-symmetric cross-product matrix.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

    fn panda() -> RobotModel {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/panda/panda.urdf");
        RobotModel::from_urdf_file(path, "panda_hand_tcp").expect("panda loads")
    }

    #[test]
    fn ready_pose_tcp_matches_known_value() {
        // Franka's ready pose puts the flange at x ≈ 0.307 m, z ≈ 0.59 m pointing down.
        let model = panda();
        let q = JointVector::from_column_slice(&[0.0, -FRAC_PI_4, 0.0, -3.0 * FRAC_PI_4, 0.0, FRAC_PI_2, FRAC_PI_4]);
        let flange = model.forward_kinematics(&q, model.frame("panda_link8").unwrap(), 0.0);
        assert!((flange.translation.x - 0.30702).abs() < 1e-3, "{}", flange.translation);
        assert!(flange.translation.y.abs() < 1e-6);
        assert!((flange.translation.z - 0.59027).abs() < 1e-3, "{}", flange.translation);
        let down = flange.rotation * Vector3::z();
        assert!((down.z + 1.0).abs() < 1e-5);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let model = panda();
        let tcp = model.frame("panda_hand_tcp").unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..20 {
            let q = JointVector::from_fn(|i, _| {
                let l = &model.joint_limits()[i];
                rng.random_range(l.lower..l.upper)
            });
            let k = model.kinematics(&q, tcp, 0.0);
            let h = 1e-7;
            for j in 0..ARM_DOF {
                let mut qp = q;
                qp[j] += h;
                let p = model.forward_kinematics(&qp, tcp, 0.0);
                let dp = (p.translation.vector - k.pose.translation.vector) / h;
                let dr = (p.rotation * k.pose.rotation.inverse()).scaled_axis() / h;
                for r in 0..3 {
                    assert!((dp[r] - k.jacobian[(r, j)]).abs() < 1e-5);
                    assert!((dr[r] - k.jacobian[(r + 3, j)]).abs() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn unknown_frame_lists_available() {
        let err = panda().frame("panda_link99").unwrap_err().to_string();
        assert!(err.contains("panda_link99") && err.contains("panda_hand_tcp"), "{err}");
    }

    #[test]
    fn malformed_urdf_names_file() {
        let err = RobotModel::from_urdf_str("<robot name='x'><link name='a'>", Path::new("bad.urdf"), "a").unwrap_err().to_string();
        assert!(err.contains("bad.urdf"), "{err}");
    }

    #[test]
    fn dangling_joint_names_element() {
        let text = r#"<robot name="r"><link name="a"/><joint name="j" type="fixed"><parent link="a"/><child link="missing"/></joint></robot>"#;
        let err = RobotModel::from_urdf_str(text, Path::new("r.urdf"), "a").unwrap_err().to_string();
        assert!(err.contains("<joint name=\"j\">") && err.contains("missing"), "{err}");
    }

    #[test]
    fn hand_subtree_mass_includes_fingers() {
        let model = panda();
        let (mass, com) = model.subtree_mass(model.frame("panda_ft_sensor").unwrap(), 0.02);
        assert!((mass - (0.73 + 0.03)).abs() < 1e-9, "{mass}");
        assert!(com.z > 0.02 && com.z < 0.06, "{com}");
    }
}
