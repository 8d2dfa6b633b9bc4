//! Pure-Rust test plants, so controllers, events and augmentation are unit-tested in milliseconds
//! (the MuJoCo tests are the integration layer).
//!
//! The end-effector plants apply the commanded impedance (`K(x_d ⊖ x) + D(ẋ_d − ẋ) + f_ff`, the
//! same gains as [`ImpedanceGains::default`]) to a point mass that is free or that a constraint
//! lets move along its free coordinates, and report the wrench the hand applies to the
//! environment.
//! - [`FreeHand`]: free in space, with an optional floor and a constant offset in the reported
//!   force;
//! - [`PrismaticPlant`]: a slide along a direction the controller does not know, with friction
//!   and end stops;
//! - [`RevolutePlant`]: an arc about an axis (a door, radius > 0) or a pure turn (a handle,
//!   radius 0), with a return spring;
//! - [`PassagePlant`]: the L-shaped narrow passage of a lock: a vertical slot with play that
//!   continues past the junction (overshoot) and a narrow channel branching off at the junction.
//!
//! [`UnitInertiaArm`] is the joint-space one: a unit-inertia double integrator for joint-space
//! controllers and for [`crate::ArmEndEffector`] over it.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};

use crate::cartesian::{EeCommand, EeState};
use crate::control_loop::Plant;
use crate::impedance::ImpedanceGains;
use crate::{ArmCommand, ArmState, JointVector};

/// A test plant never fails.
#[derive(Debug, thiserror::Error)]
#[error("test plant error")]
pub struct Never;

#[derive(Debug, Clone, Copy)]
struct Impedance {
    k: Vector6<f64>,
    d: Vector6<f64>,
}

impl Impedance {
    fn new(gains: &ImpedanceGains) -> Self {
        let kt = gains.translational_stiffness;
        let kr = gains.rotational_stiffness;
        let dt = 2.0 * gains.damping_ratio * (kt * gains.nominal_mass).sqrt();
        let dr = 2.0 * gains.damping_ratio * (kr * gains.nominal_inertia).sqrt();
        Self { k: Vector6::new(kt, kt, kt, kr, kr, kr), d: Vector6::new(dt, dt, dt, dr, dr, dr) }
    }

    /// Wrench the robot's impedance applies at the hand (base frame).
    fn wrench(&self, pose: &Isometry3<f64>, twist: &Vector6<f64>, command: &EeCommand) -> Vector6<f64> {
        let mut error = Vector6::zeros();
        error.fixed_rows_mut::<3>(0).copy_from(&(command.setpoint.translation.vector - pose.translation.vector));
        error.fixed_rows_mut::<3>(3).copy_from(&(command.setpoint.rotation * pose.rotation.inverse()).scaled_axis());
        self.k.component_mul(&error) + self.d.component_mul(&(command.twist - twist)) + command.wrench
    }
}

/// Width of the handle the constrained plants' fingers hold (m).
const HANDLE: f64 = 0.03;

/// Where the hand is one period on: its pose, its twist and the wrench it applies.
struct Motion {
    pose: Isometry3<f64>,
    twist: Vector6<f64>,
    applied: Vector6<f64>,
}

/// What every end-effector test plant shares: the robot's impedance at the hand, its latest
/// state, the period, and how far the fingers close.
#[derive(Debug, Clone)]
struct Hand {
    impedance: Impedance,
    state: EeState,
    dt: f64,
    /// The fingers close no further than this: the width of what they hold (0: nothing).
    grip: f64,
}

impl Hand {
    /// The hand at rest at `pose`, its fingers `width` apart and closing no further than `grip`.
    fn at(pose: Isometry3<f64>, width: f64, grip: f64) -> Self {
        let state = EeState { time: 0.0, pose, twist: Vector6::zeros(), applied: Vector6::zeros(), gripper_width: width };
        Self { impedance: Impedance::new(&ImpedanceGains::default()), state, dt: 0.001, grip }
    }

    /// The wrench `command` makes the impedance apply at the hand now.
    fn wrench(&self, command: &EeCommand) -> Vector6<f64> {
        self.impedance.wrench(&self.state.pose, &self.state.twist, command)
    }

    /// One period later, the hand where `motion` took it.
    fn advance(&mut self, motion: Motion, command: &EeCommand) -> &EeState {
        let Motion { pose, twist, applied } = motion;
        self.state = EeState { time: self.state.time + self.dt, pose, twist, applied, gripper_width: command.gripper_width.max(self.grip) };
        &self.state
    }
}

/// The [`Plant`] of an end-effector test plant: the impedance's wrench on the hand in, the hand
/// where the plant's `respond` lets it go in one period out.
macro_rules! hand_plant {
    ($($plant:ty),+) => {$(
        impl Plant for $plant {
            type State = EeState;
            type Command = EeCommand;
            type Error = Never;

            fn state(&self) -> &EeState {
                &self.hand.state
            }

            fn step(&mut self, command: &EeCommand) -> Result<&EeState, Never> {
                let w = self.hand.wrench(command);
                let motion = self.respond(&w);
                Ok(self.hand.advance(motion, command))
            }

            fn dt(&self) -> f64 {
                self.hand.dt
            }
        }
    )+};
}

hand_plant!(FreeHand, PrismaticPlant, RevolutePlant, PassagePlant);

fn lin(w: &Vector6<f64>) -> Vector3<f64> {
    w.fixed_rows::<3>(0).into_owned()
}

fn ang(w: &Vector6<f64>) -> Vector3<f64> {
    w.fixed_rows::<3>(3).into_owned()
}

fn six(a: Vector3<f64>, b: Vector3<f64>) -> Vector6<f64> {
    let mut w = Vector6::zeros();
    w.fixed_rows_mut::<3>(0).copy_from(&a);
    w.fixed_rows_mut::<3>(3).copy_from(&b);
    w
}

/// Coulomb friction of magnitude `limit` opposing `velocity`, smoothed below 1 mm/s.
fn friction(velocity: f64, limit: f64) -> f64 {
    -limit * (velocity / 1e-3).tanh()
}

/// A hand in free space under the impedance, with an optional floor (a stiff spring below a
/// height) and a constant offset in the force it reports. Its fingers close on nothing: it
/// reports the commanded width (a rig with a part between them sets what it reports,
/// [`FreeHand::set_gripper_width`]).
#[derive(Debug, Clone)]
pub struct FreeHand {
    /// Height (base z, m) below which a floor pushes the hand back with
    /// [`FreeHand::FLOOR_STIFFNESS`]; None: no floor.
    pub floor: Option<f64>,
    /// Added to the force the hand reports (N, base frame): a sensor's offset.
    pub bias: Vector3<f64>,
    /// Mass (kg) and rotational inertia (kg·m²): the impedance's nominal ones.
    pub mass: f64,
    pub inertia: f64,
    hand: Hand,
}

impl FreeHand {
    /// The floor's stiffness (N/m).
    pub const FLOOR_STIFFNESS: f64 = 2.0e4;

    /// The hand at rest at `pose`, its fingers open (8 cm), no floor, no offset.
    pub fn at(pose: Isometry3<f64>) -> Self {
        let gains = ImpedanceGains::default();
        Self { floor: None, bias: Vector3::zeros(), mass: gains.nominal_mass, inertia: gains.nominal_inertia, hand: Hand::at(pose, 0.08, 0.0) }
    }

    /// A floor at height `z`.
    pub fn with_floor(mut self, z: f64) -> Self {
        self.floor = Some(z);
        self
    }

    /// Reports `bias` on top of the force the hand applies, from the start.
    pub fn with_bias(mut self, bias: Vector3<f64>) -> Self {
        self.bias = bias;
        self.hand.state.applied.fixed_rows_mut::<3>(0).copy_from(&bias);
        self
    }

    /// What the fingers report until the next step.
    pub fn set_gripper_width(&mut self, width: f64) {
        self.hand.state.gripper_width = width;
    }

    fn respond(&mut self, w: &Vector6<f64>) -> Motion {
        let (s, dt) = (&self.hand.state, self.hand.dt);
        // The floor pushes back; the hand applies the opposite of what it receives.
        let depth = self.floor.map_or(0.0, |f| (f - s.pose.translation.z).max(0.0));
        let contact = Vector3::new(0.0, 0.0, Self::FLOOR_STIFFNESS * depth);
        let v = lin(&s.twist) + (lin(w) + contact) / self.mass * dt;
        let omega = ang(&s.twist) + ang(w) / self.inertia * dt;
        let pose =
            Isometry3::from_parts(Translation3::from(s.pose.translation.vector + v * dt), UnitQuaternion::from_scaled_axis(omega * dt) * s.pose.rotation);
        Motion { pose, twist: six(v, omega), applied: six(self.bias - contact, Vector3::zeros()) }
    }
}

/// A slide along `axis` (unknown to the controller) through the hand's start position.
#[derive(Debug, Clone)]
pub struct PrismaticPlant {
    pub axis: Vector3<f64>,
    pub origin: Isometry3<f64>,
    /// Travel limits along the axis (m).
    pub range: (f64, f64),
    /// Coulomb friction (N) and mass (kg) of the moving part with the hand.
    pub friction_n: f64,
    pub mass: f64,
    pub s: f64,
    pub ds: f64,
    hand: Hand,
}

impl PrismaticPlant {
    pub fn new(origin: Isometry3<f64>, axis: Vector3<f64>, range: (f64, f64)) -> Self {
        let hand = Hand::at(origin, HANDLE, HANDLE);
        Self { axis: axis.normalize(), origin, range, friction_n: 1.0, mass: 1.0, s: 0.0, ds: 0.0, hand }
    }

    fn respond(&mut self, w: &Vector6<f64>) -> Motion {
        let along = lin(w).dot(&self.axis);
        let before = self.ds;
        let mut acc = (along + friction(self.ds, self.friction_n)) / self.mass;
        self.ds += acc * self.hand.dt;
        self.s += self.ds * self.hand.dt;
        if self.s <= self.range.0 || self.s >= self.range.1 {
            self.s = self.s.clamp(self.range.0, self.range.1);
            self.ds = 0.0;
            acc = (self.ds - before) / self.hand.dt;
        }
        let pose = Isometry3::from_parts(Translation3::from(self.origin.translation.vector + self.axis * self.s), self.origin.rotation);
        // What the hand pushes into the environment: everything but the part's own inertia.
        let applied = six(lin(w) - self.axis * (self.mass * acc), ang(w));
        Motion { pose, twist: six(self.axis * self.ds, Vector3::zeros()), applied }
    }
}

/// The hand on an arc of `radius` about `axis` through `center` (radius 0: the hand turns about
/// an axis through itself, as on a drawer handle).
#[derive(Debug, Clone)]
pub struct RevolutePlant {
    pub center: Vector3<f64>,
    pub axis: Vector3<f64>,
    /// Hand pose at angle 0.
    pub start: Isometry3<f64>,
    pub range: (f64, f64),
    /// Return spring (N·m/rad), Coulomb friction (N·m), inertia about the axis (kg·m²).
    pub spring: f64,
    pub friction_nm: f64,
    pub inertia: f64,
    pub angle: f64,
    pub rate: f64,
    hand: Hand,
}

impl RevolutePlant {
    pub fn new(start: Isometry3<f64>, center: Vector3<f64>, axis: Vector3<f64>, range: (f64, f64)) -> Self {
        let hand = Hand::at(start, HANDLE, HANDLE);
        Self { center, axis: axis.normalize(), start, range, spring: 0.1, friction_nm: 0.05, inertia: 0.02, angle: 0.0, rate: 0.0, hand }
    }

    fn pose_at(&self, angle: f64) -> Isometry3<f64> {
        let turn = UnitQuaternion::from_scaled_axis(self.axis * angle);
        let p = self.center + turn * (self.start.translation.vector - self.center);
        Isometry3::from_parts(Translation3::from(p), turn * self.start.rotation)
    }

    /// Twist of the hand per unit joint rate.
    fn jacobian(&self, pose: &Isometry3<f64>) -> Vector6<f64> {
        six(self.axis.cross(&(pose.translation.vector - self.center)), self.axis)
    }

    fn respond(&mut self, w: &Vector6<f64>) -> Motion {
        let j = self.jacobian(&self.hand.state.pose);
        let effective = self.inertia + (lin(&j).norm_squared()) * 1.0;
        let torque = w.dot(&j) - self.spring * self.angle + friction(self.rate, self.friction_nm);
        let before = self.rate;
        self.rate += torque / effective * self.hand.dt;
        self.angle += self.rate * self.hand.dt;
        if self.angle <= self.range.0 || self.angle >= self.range.1 {
            self.angle = self.angle.clamp(self.range.0, self.range.1);
            self.rate = 0.0;
        }
        let acc = (self.rate - before) / self.hand.dt;
        let pose = self.pose_at(self.angle);
        let j = self.jacobian(&pose);
        let applied = w - j * (effective * acc) / j.norm_squared().max(1e-9);
        Motion { pose, twist: j * self.rate, applied }
    }
}

/// Geometry of [`PassagePlant`], in its frame: x along the channel, z up (pin centre, m).
#[derive(Debug, Clone, Copy)]
pub struct PassageGeometry {
    /// Play of the vertical slot along x: the pin moves in x ∈ [0, play] there.
    pub play: f64,
    /// Junction height (channel axis) above the rest position.
    pub lift: f64,
    /// The vertical slot continues this far above the junction.
    pub overshoot: f64,
    /// Channel clearance: the pin moves in z ∈ [lift − c/2, lift + c/2] inside it.
    pub clearance: f64,
    /// Channel length along x.
    pub travel: f64,
}

impl Default for PassageGeometry {
    /// Lock 1's numbers.
    fn default() -> Self {
        Self { play: 0.002, lift: 0.030, overshoot: 0.008, clearance: 0.0012, travel: 0.060 }
    }
}

/// The L-shaped narrow passage with overshoot (see the module docs), placed at `frame`.
#[derive(Debug, Clone)]
pub struct PassagePlant {
    pub geometry: PassageGeometry,
    pub frame: Isometry3<f64>,
    /// Friction coefficient on the walls, mass (kg), return springs toward the rest (N/m).
    pub mu: f64,
    pub mass: f64,
    pub spring: f64,
    /// Pin position (x, z) in the passage frame and its velocity.
    pub pin: (f64, f64),
    velocity: (f64, f64),
    hand: Hand,
}

impl PassagePlant {
    pub fn new(frame: Isometry3<f64>, geometry: PassageGeometry) -> Self {
        let hand = Hand::at(frame, HANDLE, HANDLE);
        Self { geometry, frame, mu: 0.3, mass: 1.0, spring: 30.0, pin: (0.0, 0.0), velocity: (0.0, 0.0), hand }
    }

    /// Nearest feasible pin position to (x, z): the union of the slot and the channel.
    fn project(&self, x: f64, z: f64) -> (f64, f64) {
        let g = &self.geometry;
        let slot = (x.clamp(0.0, g.play), z.clamp(0.0, g.lift + g.overshoot));
        let channel = (x.clamp(0.0, g.travel), z.clamp(g.lift - g.clearance / 2.0, g.lift + g.clearance / 2.0));
        let d = |p: (f64, f64)| (p.0 - x).hypot(p.1 - z);
        if d(slot) <= d(channel) {
            slot
        } else {
            channel
        }
    }

    /// Puts the pin (and the hand holding it) at (x, z) of the passage frame, at rest.
    pub fn set_pin(&mut self, x: f64, z: f64) {
        self.pin = self.project(x, z);
        self.velocity = (0.0, 0.0);
        let p = self.frame.translation.vector + self.frame.rotation * Vector3::new(self.pin.0, 0.0, self.pin.1);
        self.hand.state.pose = Isometry3::from_parts(Translation3::from(p), self.frame.rotation);
    }

    /// The pin has entered the channel beyond the vertical slot.
    pub fn in_channel(&self) -> bool {
        self.pin.0 > self.geometry.play + 1e-4
    }

    /// The pin is above the channel in the slot's overshoot.
    pub fn overshot(&self) -> bool {
        self.pin.1 > self.geometry.lift + self.geometry.clearance / 2.0 + 1e-4
    }

    fn respond(&mut self, w: &Vector6<f64>) -> Motion {
        let rot = self.frame.rotation;
        let local = rot.inverse() * lin(w);
        let (fx, fz) = (local.x - self.spring * self.pin.0, local.z - self.spring * self.pin.1);
        let (vx, vz) = self.velocity;
        // Free motion, then projection on the feasible set; a blocked axis feels wall friction
        // against the motion along the other.
        let (mut nx, mut nz) = (vx + fx / self.mass * self.hand.dt, vz + fz / self.mass * self.hand.dt);
        let target = (self.pin.0 + nx * self.hand.dt, self.pin.1 + nz * self.hand.dt);
        let projected = self.project(target.0, target.1);
        let blocked_x = (projected.0 - target.0).abs() > 1e-12;
        let blocked_z = (projected.1 - target.1).abs() > 1e-12;
        if blocked_x {
            nx = 0.0;
            nz += friction(nz, self.mu * fx.abs()) / self.mass * self.hand.dt;
        }
        if blocked_z {
            nz = 0.0;
            nx += friction(nx, self.mu * fz.abs()) / self.mass * self.hand.dt;
        }
        let next = self.project(self.pin.0 + nx * self.hand.dt, self.pin.1 + nz * self.hand.dt);
        let (ax, az) = ((nx - vx) / self.hand.dt, (nz - vz) / self.hand.dt);
        self.pin = next;
        self.velocity = (nx, nz);
        let pose = Isometry3::from_parts(Translation3::from(self.frame.translation.vector + rot * Vector3::new(next.0, 0.0, next.1)), self.frame.rotation);
        let inertial = rot * Vector3::new(self.mass * ax, 0.0, self.mass * az);
        let applied = six(lin(w) - inertial, ang(w));
        let twist = six(rot * Vector3::new(nx, 0.0, nz), Vector3::zeros());
        Motion { pose, twist, applied }
    }
}

/// A joint-space arm of unit inertia with viscous friction (0.5 N·m·s/rad) and no gravity,
/// `q̈ = τ − 0.5 q̇`; it reports the commanded torque as measured and leaves the gripper as it
/// is (a rig that models the fingers sets them).
#[derive(Debug, Clone)]
pub struct UnitInertiaArm {
    pub state: ArmState,
    pub dt: f64,
}

impl UnitInertiaArm {
    /// The arm at rest at `q`, stepping every millisecond.
    pub fn at(q: JointVector) -> Self {
        Self { state: ArmState { q, ..ArmState::default() }, dt: 0.001 }
    }
}

impl Plant for UnitInertiaArm {
    type State = ArmState;
    type Command = ArmCommand;
    type Error = Never;

    fn state(&self) -> &ArmState {
        &self.state
    }

    fn step(&mut self, command: &ArmCommand) -> Result<&ArmState, Never> {
        let ddq = command.tau - self.state.dq * 0.5;
        self.state.dq += ddq * self.dt;
        self.state.q += self.state.dq * self.dt;
        self.state.time += self.dt;
        self.state.tau_measured = command.tau;
        Ok(&self.state)
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}
