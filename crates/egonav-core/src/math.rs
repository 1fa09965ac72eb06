//! Scalar and transform types used crate-wide, and the few rotation helpers everything needs.

/// The geometry scalar of the stack.
pub type Real = f32;
/// A rigid transform `a_from_b`.
pub type Isometry3 = nalgebra::Isometry3<Real>;
/// A point, named `p_in_<frame>` at use sites.
pub type Point3 = nalgebra::Point3<Real>;
/// A free vector.
pub type Vector3 = nalgebra::Vector3<Real>;
/// A unit quaternion.
pub type UnitQuaternion = nalgebra::UnitQuaternion<Real>;
/// A rotation matrix.
pub type Rotation3 = nalgebra::Rotation3<Real>;
/// A translation.
pub type Translation3 = nalgebra::Translation3<Real>;

/// Heading of a body whose forward axis is x: the angle of its x axis projected onto the
/// horizontal plane, measured from world x toward world y. Independent of roll and pitch as long
/// as the body is not pitched straight up or down.
pub fn yaw_of(rotation: &UnitQuaternion) -> Real {
    let forward = rotation * Vector3::x();
    forward.y.atan2(forward.x)
}

/// A rotation about world z by `yaw` radians.
pub fn yaw_rotation(yaw: Real) -> UnitQuaternion {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
}

/// An angle wrapped into (−π, π].
pub fn wrap_angle(a: Real) -> Real {
    use std::f32::consts::{PI, TAU};
    let a = (a + PI).rem_euclid(TAU) - PI;
    if a <= -PI { a + TAU } else { a }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_into_the_half_open_interval() {
        use std::f32::consts::PI;
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-6);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-6);
        assert!((wrap_angle(0.25) - 0.25).abs() < 1e-7);
    }

    #[test]
    fn yaw_ignores_roll_and_pitch() {
        let yaw = 0.7;
        let q = yaw_rotation(yaw) * UnitQuaternion::from_euler_angles(0.3, -0.4, 0.0);
        assert!((yaw_of(&q) - yaw).abs() < 1e-5, "{}", yaw_of(&q));
    }
}
