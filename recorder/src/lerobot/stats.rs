//! `meta/stats.json`: per-feature `min`, `max`, `mean`, `std` (population) and `count`, as
//! LeRobot's `compute_stats` lays them out: vectors per dimension; images per channel with
//! shape `[C, 1, 1]` over pixel values scaled to [0, 1]; `count` a one-element list (frames).
//! Quantiles (`q01` ... `q99`, used only by LeRobot's quantile normalisation modes) are not
//! written.

use serde_json::{Value, json};

/// Running statistics of one feature (per dimension or per channel).
#[derive(Debug, Clone, PartialEq)]
pub struct Running {
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
    /// Values seen per dimension (pixels per channel for images).
    values: u64,
    /// Frames seen.
    frames: u64,
    image: bool,
}

impl Running {
    /// For a vector of `dim` values.
    pub fn vector(dim: usize) -> Running {
        Running::new(dim, false)
    }

    /// For an image of `channels` channels.
    pub fn image(channels: usize) -> Running {
        Running::new(channels, true)
    }

    fn new(dim: usize, image: bool) -> Running {
        Running {
            sum: vec![0.0; dim],
            sum_sq: vec![0.0; dim],
            min: vec![f64::INFINITY; dim],
            max: vec![f64::NEG_INFINITY; dim],
            values: 0,
            frames: 0,
            image,
        }
    }

    /// Adds one frame's vector (`dim` values).
    pub fn push(&mut self, v: &[f64]) {
        for (d, &x) in v.iter().enumerate().take(self.sum.len()) {
            self.sum[d] += x;
            self.sum_sq[d] += x * x;
            self.min[d] = self.min[d].min(x);
            self.max[d] = self.max[d].max(x);
        }
        self.values += 1;
        self.frames += 1;
    }

    /// Adds one frame's image (channels last, u8 values, scaled to [0, 1]).
    pub fn push_image(&mut self, pixels: &[u8]) {
        let c = self.sum.len();
        let mut hist = vec![[0u64; 256]; c];
        for p in pixels.chunks_exact(c) {
            for (ch, &v) in p.iter().enumerate() {
                hist[ch][v as usize] += 1;
            }
        }
        for (ch, h) in hist.iter().enumerate() {
            for (v, &n) in h.iter().enumerate() {
                if n == 0 {
                    continue;
                }
                let x = v as f64 / 255.0;
                self.sum[ch] += x * n as f64;
                self.sum_sq[ch] += x * x * n as f64;
                self.min[ch] = self.min[ch].min(x);
                self.max[ch] = self.max[ch].max(x);
            }
        }
        self.values += (pixels.len() / c.max(1)) as u64;
        self.frames += 1;
    }

    /// The JSON object of the statistics.
    pub fn to_json(&self) -> Value {
        let n = self.values.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std: Vec<f64> = self
            .sum_sq
            .iter()
            .zip(&mean)
            .map(|(sq, m)| (sq / n - m * m).max(0.0).sqrt())
            .collect();
        let finite = |v: &[f64]| -> Vec<f64> {
            v.iter()
                .map(|x| if x.is_finite() { *x } else { 0.0 })
                .collect()
        };
        let shape = |v: Vec<f64>| -> Value {
            if self.image {
                Value::Array(v.into_iter().map(|x| json!([[x]])).collect())
            } else {
                json!(v)
            }
        };
        json!({
            "min": shape(finite(&self.min)),
            "max": shape(finite(&self.max)),
            "mean": shape(mean),
            "std": shape(std),
            "count": [self.frames],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectors_and_images() {
        let mut r = Running::vector(2);
        r.push(&[1.0, 10.0]);
        r.push(&[3.0, 10.0]);
        let j = r.to_json();
        assert_eq!(j["mean"], json!([2.0, 10.0]));
        assert_eq!(j["std"], json!([1.0, 0.0]));
        assert_eq!(j["min"], json!([1.0, 10.0]));
        assert_eq!(j["count"], json!([2]));
        let mut i = Running::image(3);
        i.push_image(&[0, 255, 51, 0, 255, 51]);
        let j = i.to_json();
        assert_eq!(j["mean"], json!([[[0.0]], [[1.0]], [[0.2]]]));
        assert_eq!(j["count"], json!([1]));
    }
}
