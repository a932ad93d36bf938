//! The streaming input guard lives in the model crate ([`riskfield_model::guard`]), shared with
//! the FCD, CSV and parameter readers.

pub(crate) use riskfield_model::guard::{Guarded, Tracker};
