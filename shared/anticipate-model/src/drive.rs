//! The structure of the drive, `xdot = f(x) + F(x) theta + u` (eq. 10), behind a
//! small trait so that another drive with its own f and F can be plugged in.

use crate::{Params, State};
use nalgebra::Matrix4x2;
use serde::{Deserialize, Serialize};

/// The known structure of a drive system: f and F of eq. (3). Both responses
/// use the same structure as the drive (the report's "structurally identical"
/// responses); only the parameters are unknown.
pub trait DriveModel {
    /// The parameter-free part f(z) of the dynamics.
    fn f(&self, z: &State) -> State;
    /// The regressor F(z) that multiplies the parameters.
    fn big_f(&self, z: &State) -> Matrix4x2<f64>;
}

/// The report's drive: a point in the image plane moved by a constant
/// acceleration (a ball rolling down a plane, eq. 19). f(z) = [0, 0, z_vel1,
/// z_vel2], `F = [[1,0],[0,1],[0,0],[0,0]]`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Ramp;

impl Ramp {
    /// theta of eq. (19) for a plane of slope `slope_rad` (radians) under gravity
    /// `g` (m/s^2): `[-g sin(b) cos(b), -g sin(b)^2]`, the ball's horizontal and
    /// vertical acceleration.
    pub fn theta(g: f64, slope_rad: f64) -> Params {
        let (s, c) = slope_rad.sin_cos();
        Params::new(-g * s * c, -g * s * s)
    }
}

impl DriveModel for Ramp {
    fn f(&self, z: &State) -> State {
        State::new(0.0, 0.0, z[0], z[1])
    }

    fn big_f(&self, _z: &State) -> Matrix4x2<f64> {
        Matrix4x2::new(1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn theta_of_a_fifteen_degree_plane_matches_the_report() {
        let t = Ramp::theta(9.81, std::f64::consts::PI / 12.0);
        assert!((t[0] + 9.81 * 0.25).abs() < 1e-12, "{t}");
        let s = (std::f64::consts::PI / 12.0).sin();
        assert!((t[1] + 9.81 * s * s).abs() < 1e-12, "{t}");
    }

    #[test]
    fn ramp_f_moves_positions_by_velocities_and_f_selects_velocities() {
        let z = State::new(1.0, 2.0, 3.0, 4.0);
        assert_eq!(Ramp.f(&z), State::new(0.0, 0.0, 1.0, 2.0));
        assert_eq!(
            Ramp.big_f(&z) * Params::new(5.0, 6.0),
            State::new(5.0, 6.0, 0.0, 0.0)
        );
    }
}
