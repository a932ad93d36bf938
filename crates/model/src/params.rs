//! The weights A..E of the paper's risk (Eq. vehicle-model-risk) and cost (Eq. vehicle-control-cost).

use crate::error::{check_non_negative, ModelError, Result};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Names of the five paper weights, in feature order.
pub const PARAM_NAMES: [&str; 5] = ["A", "B", "C", "D", "E"];

/// Validated risk and cost weights: every weight is finite and non-negative.
///
/// `A` weighs the squared distance to the centre line, `B` the obstacle kernel, `C` the squared
/// speed error, `D` the squared acceleration and `E` the squared turn rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RiskParams {
    w: [f64; 5],
}

impl RiskParams {
    /// Builds validated weights.
    pub fn new(a: f64, b: f64, c: f64, d: f64, e: f64) -> Result<Self> {
        Self::from_array([a, b, c, d, e])
    }

    /// Builds validated weights from `[A, B, C, D, E]`.
    pub fn from_array(w: [f64; 5]) -> Result<Self> {
        for (name, v) in PARAM_NAMES.iter().zip(w) {
            check_non_negative(name, v)?;
        }
        Ok(Self { w })
    }

    /// The paper's Table 1 medians (A = 0.544, B = 16.349, C = 0, D = 1.416, E = 40.782).
    pub fn paper_median() -> Self {
        Self {
            w: [0.544, 16.349, 0.0, 1.416, 40.782],
        }
    }

    /// The weights as `[A, B, C, D, E]`.
    pub fn as_array(&self) -> [f64; 5] {
        self.w
    }

    /// Weight A (centre-line distance).
    pub fn a(&self) -> f64 {
        self.w[0]
    }
    /// Weight B (obstacle kernel).
    pub fn b(&self) -> f64 {
        self.w[1]
    }
    /// Weight C (speed error).
    pub fn c(&self) -> f64 {
        self.w[2]
    }
    /// Weight D (acceleration cost).
    pub fn d(&self) -> f64 {
        self.w[3]
    }
    /// Weight E (turn-rate cost).
    pub fn e(&self) -> f64 {
        self.w[4]
    }
}

impl Serialize for RiskParams {
    fn serialize<S: serde::Serializer>(&self, ser: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = ser.serialize_struct("RiskParams", 5)?;
        for (name, v) in PARAM_NAMES.iter().zip(self.w) {
            st.serialize_field(name, &v)?;
        }
        st.end()
    }
}

impl<'de> Deserialize<'de> for RiskParams {
    fn deserialize<D: serde::Deserializer<'de>>(de: D) -> std::result::Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[allow(non_snake_case)]
        struct Raw {
            A: f64,
            B: f64,
            C: f64,
            D: f64,
            E: f64,
        }
        let r = Raw::deserialize(de)?;
        RiskParams::new(r.A, r.B, r.C, r.D, r.E).map_err(serde::de::Error::custom)
    }
}

impl FromStr for RiskParams {
    type Err = ModelError;

    /// Parses `"A,B,C,D,E"`, e.g. `"0.544,16.349,0,1.416,40.782"`.
    fn from_str(s: &str) -> Result<Self> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        if parts.len() != 5 {
            return Err(ModelError::ParameterList {
                input: s.to_string(),
                reason: format!(
                    "expected 5 comma-separated numbers A,B,C,D,E, got {}",
                    parts.len()
                ),
            });
        }
        let mut w = [0.0; 5];
        for (i, p) in parts.iter().enumerate() {
            w[i] = p.parse::<f64>().map_err(|_| ModelError::ParameterList {
                input: s.to_string(),
                reason: format!("{} = {p:?} is not a number", PARAM_NAMES[i]),
            })?;
        }
        Self::from_array(w)
    }
}

impl fmt::Display for RiskParams {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let w = self.w;
        write!(f, "{},{},{},{},{}", w[0], w[1], w[2], w[3], w[4])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects() {
        let p: RiskParams = "1,2,3,4,5".parse().unwrap();
        assert_eq!(p.as_array(), [1.0, 2.0, 3.0, 4.0, 5.0]);
        assert!("1,2,3,4".parse::<RiskParams>().is_err());
        assert!("1,2,x,4,5".parse::<RiskParams>().is_err());
        let e = "1,-2,3,4,5".parse::<RiskParams>().unwrap_err().to_string();
        assert!(e.contains("B") && e.contains("negative"), "{e}");
        assert!("1,NaN,3,4,5".parse::<RiskParams>().is_err());
        assert!("1,inf,3,4,5".parse::<RiskParams>().is_err());
        assert!(RiskParams::new(0.0, 0.0, 0.0, 0.0, f64::INFINITY).is_err());
    }

    #[test]
    fn json_round_trip_validates() {
        let p = RiskParams::paper_median();
        let s = serde_json::to_string(&p).unwrap();
        assert!(s.contains("\"B\":16.349"), "{s}");
        assert_eq!(serde_json::from_str::<RiskParams>(&s).unwrap(), p);
        let bad = r#"{"A":1,"B":-1,"C":0,"D":0,"E":0}"#;
        assert!(serde_json::from_str::<RiskParams>(bad).is_err());
        let good = r#"{"A":1,"B":1,"C":0,"D":0,"E":0}"#;
        assert_eq!(serde_json::from_str::<RiskParams>(good).unwrap().b(), 1.0);
    }
}
