//! The car's footprint: a `length x width` rectangle centred on the model's reference point.
//!
//! Used for geometric collisions with the obstacle discs, obstacle clearance (footprint edge to
//! obstacle edge) and lane departures (a corner outside the lane).

/// A car footprint at a pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// Centre x (m).
    pub x: f64,
    /// Centre y (m).
    pub y: f64,
    /// Heading (rad, CCW from +x).
    pub psi: f64,
    /// Length (m).
    pub length: f64,
    /// Width (m).
    pub width: f64,
}

impl Footprint {
    /// Distance from the rectangle to a point (0 when the point is inside).
    pub fn distance_to_point(&self, px: f64, py: f64) -> f64 {
        let (s, c) = self.psi.sin_cos();
        let dx = px - self.x;
        let dy = py - self.y;
        let along = dx * c + dy * s;
        let across = -dx * s + dy * c;
        let qa = (along.abs() - 0.5 * self.length).max(0.0);
        let qc = (across.abs() - 0.5 * self.width).max(0.0);
        qa.hypot(qc)
    }

    /// Clearance from the rectangle's edge to a disc's edge; `<= 0` means contact.
    pub fn clearance_to_disc(&self, cx: f64, cy: f64, radius: f64) -> f64 {
        self.distance_to_point(cx, cy) - radius
    }

    /// The four corners: front-left, front-right, rear-right, rear-left.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (s, c) = self.psi.sin_cos();
        let (hl, hw) = (0.5 * self.length, 0.5 * self.width);
        let pt = |a: f64, b: f64| [self.x + a * c - b * s, self.y + a * s + b * c];
        [pt(hl, hw), pt(hl, -hw), pt(-hl, -hw), pt(-hl, hw)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_half_a_metre_from_a_tire_is_a_hit() {
        // The example: a car (1.8 m wide) whose centre passes 0.5 m beside a tire.
        let f = Footprint {
            x: 0.0,
            y: 0.5,
            psi: 0.0,
            length: 4.5,
            width: 1.8,
        };
        assert!(f.clearance_to_disc(0.0, 0.0, 0.15) < 0.0);
        let f = Footprint { y: 1.2, ..f };
        assert!((f.clearance_to_disc(0.0, 0.0, 0.15) - (1.2 - 0.9 - 0.15)).abs() < 1e-12);
    }

    #[test]
    fn rotated_rectangle() {
        let f = Footprint {
            x: 10.0,
            y: 10.0,
            psi: std::f64::consts::FRAC_PI_2,
            length: 4.0,
            width: 2.0,
        };
        // Ahead along +y: 2 m half length.
        assert!((f.distance_to_point(10.0, 15.0) - 3.0).abs() < 1e-12);
        // Beside along -x: 1 m half width.
        assert!((f.distance_to_point(7.0, 10.0) - 2.0).abs() < 1e-12);
        // Corner region.
        assert!((f.distance_to_point(14.0, 16.0) - 5.0).abs() < 1e-12);
        let c = f.corners();
        assert!((c[0][0] - 9.0).abs() < 1e-12 && (c[0][1] - 12.0).abs() < 1e-12);
    }
}
