//! One module per subcommand, plus options shared between them.

pub mod calibrate;
pub mod characterize;
pub mod common;
pub mod course;
pub mod evaluate;
pub mod fit;
pub mod idm;
pub mod loglik;
pub mod params_table;
pub mod population;
pub mod real;
pub mod realism;
pub mod sample;
pub mod scenario;
pub mod simulate;
pub mod study;
pub mod sumo;
pub mod trials;
