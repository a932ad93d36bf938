//! One module per subcommand, plus options shared between them.

pub mod calibrate;
pub mod common;
pub mod course;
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
pub mod sumo;
pub mod characterize;
pub mod evaluate;
pub mod study;
pub mod trials;
