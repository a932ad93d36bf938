//! Plots for riskfield, drawn with plotters to PNG or SVG (chosen by the file extension).
//!
//! - [`course_map`]: a course seen from above with equal scales on both axes: the centre
//!   line C of the paper's risk term `A * ptLineDistance((x, y), C)^2`, the lane edges,
//!   and the obstacles O of the term `B * exp(-obstacleDistance^2 / d_o^2)`, numbered in
//!   driving order, with one close-up panel per obstacle (a 0.3 m tire is invisible at
//!   the scale of a 4.8 km course).
//! - [`study`]: the study's figures: trajectory fans with median, baseline and ground truth
//!   ([`fan_plot`], equal scales by default), time series ([`line_plot`]), parameter
//!   distributions ([`histograms`]), the risk field as a heat map ([`heat_map`]) and grouped
//!   bars ([`bar_panels`]).
//!
//! Text is rendered with plotters' `ttf` feature, which finds a sans-serif font through
//! fontconfig.
//!
//! User guide: `docs/src/study.md` in the repository (an mdBook: `mdbook build docs`).
#![deny(missing_docs)]

mod clip;
mod course;
pub mod study;

pub use course::{course_map, CourseMap};
pub use study::{
    bar_panels, fan_plot, heat_map, histograms, line_plot, FanPlot, HeatMap, LinePlot, Series,
};

/// Errors from plotting.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The output file's extension names no supported format.
    #[error("{path}: unknown image format (use .png or .svg)")]
    Format {
        /// The output file.
        path: String,
    },
    /// Nothing to draw.
    #[error("{0}")]
    Input(String),
    /// plotters failed while drawing or writing the file.
    #[error("{path}: drawing failed: {message}")]
    Draw {
        /// The output file.
        path: String,
        /// plotters' message.
        message: String,
    },
}
