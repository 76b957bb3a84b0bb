//! Scripted rigid motion for kinematic handles and moving obstacles.

use crate::math::{Mat3, Real, Vec3};
use serde::{Deserialize, Serialize};

/// `p(t) = c + v t + R(axis, θ(t)) (p₀ − c)`: a translation at constant velocity combined with a
/// rotation about an axis through `center` (which moves with `v`) by the angle
/// `θ(t) = ω t + A sin(2π f t)`: a constant angular speed ω plus an optional [`Swing`] (a joint
/// swinging back and forth, e.g. a leg about its hip). `t` counts from `start`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigidMotion {
    /// Linear velocity `v` [m/s].
    pub velocity: Vec3,
    /// Rotation axis (normalised on use; any non-zero vector).
    pub axis: Vec3,
    /// Angular speed ω about `axis` [rad/s] (right-handed).
    pub angular_velocity: Real,
    /// A point on the rotation axis at t = 0 [m].
    pub center: Vec3,
    /// The motion starts at this time [s] (the body rests before).
    pub start: Real,
    /// The motion stops at this time [s] (the body rests after); infinite by default.
    pub stop: Real,
    /// A sinusoidal swing about the same axis, added to the angle `ω t`.
    pub swing: Swing,
}

/// The oscillating part `A sin(2π f t)` of a [`RigidMotion`]'s angle: the angle is 0 at the
/// start and swings between ±`amplitude` (a negative amplitude swings the other way first:
/// half a period out of phase).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Swing {
    /// Amplitude A [degrees].
    pub amplitude: Real,
    /// Frequency f [Hz].
    pub frequency: Real,
}

impl Swing {
    /// Whether the swing moves at all.
    pub fn is_active(&self) -> bool {
        self.amplitude != 0.0 && self.frequency != 0.0
    }

    /// `A sin(2π f τ)` [rad].
    pub fn angle(&self, tau: Real) -> Real {
        if !self.is_active() {
            return 0.0;
        }
        self.amplitude.to_radians() * (std::f64::consts::TAU * self.frequency * tau).sin()
    }

    /// `dθ/dτ = 2π f A cos(2π f τ)` [rad/s].
    pub fn rate(&self, tau: Real) -> Real {
        if !self.is_active() {
            return 0.0;
        }
        let w = std::f64::consts::TAU * self.frequency;
        w * self.amplitude.to_radians() * (w * tau).cos()
    }

    /// The largest `|dθ/dτ|` [rad/s].
    pub fn max_rate(&self) -> Real {
        if !self.is_active() {
            return 0.0;
        }
        (std::f64::consts::TAU * self.frequency * self.amplitude.to_radians()).abs()
    }
}

impl Default for RigidMotion {
    fn default() -> Self {
        RigidMotion {
            velocity: Vec3::ZERO,
            axis: Vec3::Y,
            angular_velocity: 0.0,
            center: Vec3::ZERO,
            start: 0.0,
            stop: Real::INFINITY,
            swing: Swing::default(),
        }
    }
}

impl RigidMotion {
    /// A body that never moves.
    pub fn fixed() -> Self {
        Self::default()
    }

    /// True when the motion is the identity at all times.
    pub fn is_fixed(&self) -> bool {
        self.velocity == Vec3::ZERO && !self.rotates()
    }

    /// True when the rotation part can be other than the identity.
    fn rotates(&self) -> bool {
        self.axis.length_squared() > 0.0 && (self.angular_velocity != 0.0 || self.swing.is_active())
    }

    /// The rotation angle θ after `tau` seconds of motion [rad].
    fn angle(&self, tau: Real) -> Real {
        self.angular_velocity * tau + self.swing.angle(tau)
    }

    /// A bound on the angular speed `|dθ/dt|` at any time [rad/s] (0 without rotation):
    /// `|ω| + 2π f |A|`.
    pub fn max_angular_speed(&self) -> Real {
        if !self.rotates() {
            return 0.0;
        }
        self.angular_velocity.abs() + self.swing.max_rate()
    }

    fn active_time(&self, t: Real) -> Real {
        t.clamp(self.start, self.stop.max(self.start)) - self.start
    }

    /// Rotation part at time `t`.
    pub fn rotation(&self, t: Real) -> Mat3 {
        if !self.rotates() {
            return Mat3::IDENTITY;
        }
        let angle = self.angle(self.active_time(t));
        if angle == 0.0 {
            return Mat3::IDENTITY;
        }
        Mat3::from_axis_angle(self.axis.normalize(), angle)
    }

    /// Where the material point that was at `p0` at t = 0 is at time `t`.
    pub fn apply(&self, p0: Vec3, t: Real) -> Vec3 {
        self.apply_by(&self.rotation(t), p0, t)
    }

    /// [`apply`](Self::apply) with the rotation at `t` already computed
    /// (`rotation == self.rotation(t)`; the same result, without evaluating it again).
    #[inline]
    pub fn apply_by(&self, rotation: &Mat3, p0: Vec3, t: Real) -> Vec3 {
        let tau = self.active_time(t);
        self.center + self.velocity * tau + *rotation * (p0 - self.center)
    }

    /// Maps a point at time `t` back to its t = 0 position (for evaluating body-fixed shapes).
    pub fn inverse_apply(&self, p: Vec3, t: Real) -> Vec3 {
        self.inverse_apply_by(&self.rotation(t), p, t)
    }

    /// [`inverse_apply`](Self::inverse_apply) with the rotation at `t` already computed
    /// (`rotation == self.rotation(t)`; the same result, without evaluating it again).
    #[inline]
    pub fn inverse_apply_by(&self, rotation: &Mat3, p: Vec3, t: Real) -> Vec3 {
        let tau = self.active_time(t);
        self.center + rotation.transpose() * (p - self.center - self.velocity * tau)
    }

    /// Where the rotation axis point `center` is at time `t` (`apply(center, t)`, without the
    /// rotation).
    #[inline]
    pub fn center_at(&self, t: Real) -> Vec3 {
        self.center + self.velocity * self.active_time(t)
    }

    /// Velocity of the body at the (current) point `p` at time `t`.
    pub fn velocity_at(&self, p: Vec3, t: Real) -> Vec3 {
        if t < self.start || t > self.stop {
            return Vec3::ZERO;
        }
        let tau = self.active_time(t);
        let c = self.center + self.velocity * tau;
        let w = if self.rotates() {
            self.axis.normalize() * (self.angular_velocity + self.swing.rate(tau))
        } else {
            Vec3::ZERO
        };
        self.velocity + w.cross(p - c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn swinging() -> RigidMotion {
        RigidMotion {
            velocity: Vec3::new(0.0, 0.0, 0.3),
            axis: Vec3::new(2.0, 0.0, 0.0),
            angular_velocity: 0.5,
            center: Vec3::new(0.1, 0.9, 0.0),
            start: 0.1,
            swing: Swing {
                amplitude: 30.0,
                frequency: 1.5,
            },
            ..Default::default()
        }
    }

    #[test]
    fn swing_starts_at_rest_angle_and_inverse_undoes_apply() {
        let m = swinging();
        assert!(!m.is_fixed());
        let p0 = Vec3::new(0.1, 0.5, 0.05);
        // before the start and at it: where it was put
        assert!((m.apply(p0, 0.0) - p0).length() < 1e-15);
        assert!((m.apply(p0, 0.1) - p0).length() < 1e-15);
        for t in [0.13, 0.4, 0.77, 2.0] {
            let p = m.apply(p0, t);
            assert!((m.inverse_apply(p, t) - p0).length() < 1e-12);
            // the distance from the (moving) pivot is kept
            let c = m.center + m.velocity * (t - m.start);
            assert!(((p - c).length() - (p0 - m.center).length()).abs() < 1e-12);
        }
        let fixed = RigidMotion {
            swing: Swing {
                amplitude: 0.0,
                frequency: 2.0,
            },
            ..Default::default()
        };
        assert!(fixed.is_fixed());
        assert_eq!(fixed.max_angular_speed(), 0.0);
    }

    #[test]
    fn velocity_is_the_time_derivative_and_bounded() {
        let m = swinging();
        let p0 = Vec3::new(0.1, 0.2, -0.1);
        let bound = m.max_angular_speed();
        assert!((bound - (0.5 + std::f64::consts::TAU * 1.5 * 30f64.to_radians())).abs() < 1e-12);
        for t in [0.2, 0.35, 0.9, 1.4] {
            let h = 1e-6;
            let fd = (m.apply(p0, t + h) - m.apply(p0, t - h)) / (2.0 * h);
            let v = m.velocity_at(m.apply(p0, t), t);
            assert!((fd - v).length() < 1e-6, "t {t}: {fd} vs {v}");
            let c = m.center + m.velocity * (t - m.start);
            let spin = (v - m.velocity).length() / (m.apply(p0, t) - c).length();
            assert!(spin <= bound + 1e-9);
        }
    }
}
