//! Frames: the model's car centre and math heading vs SUMO's front bumper and compass angle.
//!
//! The model ([`riskfield_model::State`]) places the car at its centre with heading `psi` in
//! radians counter-clockwise from +x. SUMO's `moveToXY` and `getPosition` use the centre of the
//! front bumper, and `getAngle` a navigational angle: degrees, 0 = north, clockwise. So
//! `angle = (90 - deg(psi)) mod 360` and `front = centre + length / 2 * (cos psi, sin psi)`.

use std::f64::consts::PI;

/// Math heading (rad, CCW from +x) to SUMO's navigational angle in `[0, 360)` degrees.
pub fn heading_to_angle(psi: f64) -> f64 {
    let a = (90.0 - psi.to_degrees()).rem_euclid(360.0);
    // rem_euclid can return 360.0 for tiny negative inputs.
    if a >= 360.0 {
        0.0
    } else {
        a
    }
}

/// SUMO's navigational angle (degrees) to a math heading in `(-pi, pi]`.
pub fn angle_to_heading(angle: f64) -> f64 {
    wrap_angle((90.0 - angle).to_radians())
}

/// Wraps an angle (rad) into `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    let mut w = a.rem_euclid(2.0 * PI);
    if w > PI {
        w -= 2.0 * PI;
    }
    w
}

/// Smallest absolute difference of two headings (rad), in `[0, pi]`.
pub fn heading_difference(a: f64, b: f64) -> f64 {
    wrap_angle(a - b).abs()
}

/// Car centre to front-bumper centre.
pub fn centre_to_front(x: f64, y: f64, psi: f64, length: f64) -> (f64, f64) {
    let h = 0.5 * length;
    (x + h * psi.cos(), y + h * psi.sin())
}

/// Front-bumper centre to car centre.
pub fn front_to_centre(x: f64, y: f64, psi: f64, length: f64) -> (f64, f64) {
    let h = 0.5 * length;
    (x - h * psi.cos(), y - h * psi.sin())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn compass_points() {
        assert_eq!(heading_to_angle(0.0), 90.0); // east
        assert_eq!(heading_to_angle(PI / 2.0), 0.0); // north
        assert!((heading_to_angle(PI) - 270.0).abs() < 1e-12); // west
        assert!((heading_to_angle(-PI / 2.0) - 180.0).abs() < 1e-12); // south
        assert!((angle_to_heading(0.0) - PI / 2.0).abs() < 1e-15);
        assert!((angle_to_heading(180.0) + PI / 2.0).abs() < 1e-15);
    }

    #[test]
    fn bumper_is_half_a_length_ahead() {
        let (fx, fy) = centre_to_front(1.0, 2.0, PI / 2.0, 4.5);
        assert!((fx - 1.0).abs() < 1e-12 && (fy - 4.25).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn heading_round_trip(psi in -20.0f64..20.0) {
            let back = angle_to_heading(heading_to_angle(psi));
            prop_assert!(heading_difference(back, psi) < 1e-12);
            let a = heading_to_angle(psi);
            prop_assert!((0.0..360.0).contains(&a));
        }

        #[test]
        fn bumper_round_trip(x in -1e4f64..1e4, y in -1e4f64..1e4, psi in -7.0f64..7.0, l in 0.1f64..20.0) {
            let (fx, fy) = centre_to_front(x, y, psi, l);
            let (cx, cy) = front_to_centre(fx, fy, psi, l);
            prop_assert!((cx - x).abs() < 1e-9 && (cy - y).abs() < 1e-9);
            prop_assert!(((fx - x).hypot(fy - y) - l / 2.0).abs() < 1e-9);
        }
    }
}
