//! Options and helpers shared by several subcommands.

use anyhow::Result;
use riskfield_model::{ControlGrid, Course, ObstacleTerm, RiskParams};
use std::path::PathBuf;
use std::sync::Arc;

/// Parses `A,B,C,D,E` for clap.
pub fn parse_params(s: &str) -> Result<RiskParams, String> {
    s.parse::<RiskParams>().map_err(|e| e.to_string())
}

/// Parses a finite, positive number of seconds for clap.
pub fn parse_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("{s:?} is not a number"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(format!("{s} must be a positive, finite number of seconds"));
    }
    Ok(v)
}

/// The obstacle-term choice on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ObstacleTermArg {
    /// The paper's point-to-obstacle distance.
    Paper,
    /// Distance from the car's footprint to the obstacle's edge.
    Footprint,
}

/// Model options shared by every command that evaluates the model on a course.
#[derive(Debug, clap::Args)]
pub struct ModelArgs {
    /// Course file (JSON: centerline, obstacles, obstacle_diameter, target_speed, lane_width).
    #[arg(long, value_name = "FILE")]
    pub course: PathBuf,
    /// Control grid acceleration axis MIN:MAX:COUNT (m/s^2).
    #[arg(long, default_value = "-1:1:21", value_name = "MIN:MAX:N")]
    pub u1_grid: String,
    /// Control grid turn-rate axis MIN:MAX:COUNT (rad/s).
    #[arg(long, default_value = "-0.5:0.5:21", value_name = "MIN:MAX:N")]
    pub u2_grid: String,
    /// Obstacle distance term.
    #[arg(long, value_enum, default_value_t = ObstacleTermArg::Paper)]
    pub obstacle_term: ObstacleTermArg,
    /// Car length (m) for the footprint obstacle term.
    #[arg(long, default_value_t = 4.5)]
    pub car_length: f64,
    /// Car width (m) for the footprint obstacle term.
    #[arg(long, default_value_t = 1.8)]
    pub car_width: f64,
}

impl ModelArgs {
    /// Loads the course and builds the grid and obstacle term.
    pub fn load(&self) -> Result<(Arc<Course>, ControlGrid, ObstacleTerm)> {
        let course = Arc::new(Course::load(&self.course)?);
        let grid = ControlGrid::new(
            ControlGrid::parse_axis(&self.u1_grid)?,
            ControlGrid::parse_axis(&self.u2_grid)?,
        );
        let term = match self.obstacle_term {
            ObstacleTermArg::Paper => ObstacleTerm::Paper,
            ObstacleTermArg::Footprint => ObstacleTerm::Footprint { length: self.car_length, width: self.car_width },
        };
        Ok((course, grid, term))
    }
}
