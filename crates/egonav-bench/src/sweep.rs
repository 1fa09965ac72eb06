//! Sweeps: a grid of `KEY=V1,V2,…` parameters over a suite (tuning the momentum weight and the
//! latency compensation), each point a whole suite run.

use serde::{Deserialize, Serialize};

/// One axis of the grid: a scenario key and its values (as written on the command line).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Axis {
    /// Dotted key (`stack.rhc.momentum_weight`).
    pub key: String,
    /// Values.
    pub values: Vec<String>,
}

impl Axis {
    /// Parses `KEY=V1,V2,…`. Values may not be empty; a TOML array value needs a single point
    /// per axis (`KEY=[1, 2]` is one value).
    pub fn parse(text: &str) -> Result<Self, String> {
        let (key, values) =
            text.split_once('=').ok_or_else(|| format!("--param {text:?}: expected KEY=V1,V2,…"))?;
        let key = key.trim();
        if key.is_empty() || key.split('.').any(str::is_empty) {
            return Err(format!("--param {text:?}: the key {key:?} is not a dotted scenario key"));
        }
        let values: Vec<String> = if values.trim_start().starts_with('[') {
            vec![values.trim().to_string()]
        } else {
            values.split(',').map(|v| v.trim().to_string()).collect()
        };
        if values.iter().any(String::is_empty) {
            return Err(format!("--param {text:?}: an empty value"));
        }
        Ok(Self { key: key.to_string(), values })
    }
}

/// A point of the grid: one value per axis, in axis order.
pub type Point = Vec<(String, String)>;

/// The grid's points, the last axis varying fastest.
pub fn grid(axes: &[Axis]) -> Vec<Point> {
    let mut points: Vec<Point> = vec![Vec::new()];
    for axis in axes {
        points = points
            .into_iter()
            .flat_map(|p| {
                axis.values.iter().map(move |v| {
                    let mut q = p.clone();
                    q.push((axis.key.clone(), v.clone()));
                    q
                })
            })
            .collect();
    }
    points
}

/// A folder-safe label of a point (`momentum_weight=0.5,compensate=true`).
pub fn label(point: &Point) -> String {
    point
        .iter()
        .map(|(k, v)| {
            let short = k.rsplit('.').next().unwrap_or(k);
            let v: String = v
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() || c == '.' || c == '-' { c } else { '_' })
                .collect();
            format!("{short}={v}")
        })
        .collect::<Vec<_>>()
        .join(",")
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn axes_parse_and_the_grid_is_their_product_in_order() {
        let a = Axis::parse("stack.rhc.momentum_weight=0.2, 0.5,1.0").unwrap();
        assert_eq!(a.values, ["0.2", "0.5", "1.0"]);
        let b = Axis::parse("stack.rhc.latency_compensation=true,false").unwrap();
        let g = grid(&[a, b]);
        assert_eq!(g.len(), 6);
        assert_eq!(label(&g[1]), "momentum_weight=0.2,latency_compensation=false");
        assert!(Axis::parse("momentum").is_err());
        assert!(Axis::parse("a..b=1").is_err());
        assert!(Axis::parse("a=1,,2").is_err());
        assert_eq!(Axis::parse("start=[1.0, 2.0, 0.0]").unwrap().values.len(), 1);
    }
}
