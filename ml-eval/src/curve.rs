//! A policy's learning curve: validation loss and evaluation outcomes at points of its
//! training, one CSV per policy (`<policy>/curve.csv`), so an interrupted run resumes after
//! its last point and the plot ([`crate::plot`]) is drawn from the files alone.
//!
//! Columns: `step,val_l1,train_loss,trials,success,bad_grasp,handover_failure,wrong_target,
//! misplacement,eval_wall_s`; `val_l1` is empty when the run holds no validation episodes,
//! `wrong_target` is empty for a policy that takes no target (vanilla ACT).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use vca_sim_scene::eval::ConditionReport;

/// The curve file's name inside a policy's checkpoint folder.
pub const CURVE_FILE: &str = "curve.csv";

const HEADER: &str = "step,val_l1,train_loss,trials,success,bad_grasp,handover_failure,\
                      wrong_target,misplacement,eval_wall_s";

/// One point of the curve.
#[derive(Debug, Clone, PartialEq)]
pub struct CurvePoint {
    /// Optimiser steps done.
    pub step: usize,
    /// Validation L1 (normalised) at `step`, if the run validates.
    pub val_l1: Option<f64>,
    /// The training loss of step `step`.
    pub train_loss: f64,
    /// Trials evaluated at `step` (the first condition of the evaluation).
    pub trials: usize,
    /// Successful trials.
    pub success: usize,
    /// Trials judged bad grasp.
    pub bad_grasp: usize,
    /// Trials judged handover failure.
    pub handover_failure: usize,
    /// Trials judged wrong target (`None`: an untargeted policy).
    pub wrong_target: Option<usize>,
    /// Trials judged misplacement.
    pub misplacement: usize,
    /// Wall-clock time of the evaluation, s.
    pub eval_wall_s: f64,
}

impl CurvePoint {
    /// The point of an evaluated condition at `step`.
    pub fn new(step: usize, val_l1: Option<f64>, train_loss: f64, r: &ConditionReport) -> Self {
        CurvePoint {
            step,
            val_l1,
            train_loss,
            trials: r.trials,
            success: r.success,
            bad_grasp: r.bad_grasp,
            handover_failure: r.handover_failure,
            wrong_target: r.wrong_target,
            misplacement: r.misplacement,
            eval_wall_s: r.wall_s,
        }
    }

    /// Success rate, % (0 without trials).
    pub fn success_pct(&self) -> f64 {
        if self.trials == 0 {
            0.0
        } else {
            100.0 * self.success as f64 / self.trials as f64
        }
    }
}

/// Why a curve file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CurveError {
    /// Reading or writing the file failed.
    #[error("{0}: {1}")]
    Io(PathBuf, std::io::Error),
    /// A line of the file is not a curve point.
    #[error("{file}:{line}: {why}")]
    Parse {
        /// The file.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        why: String,
    },
}

/// One policy's curve.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Curve {
    /// The points, by increasing step.
    pub points: Vec<CurvePoint>,
}

impl Curve {
    /// The curve as CSV.
    pub fn to_csv(&self) -> String {
        let mut out = format!("{HEADER}\n");
        let opt_f = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.6}"));
        for p in &self.points {
            let _ = writeln!(
                out,
                "{},{},{:.6},{},{},{},{},{},{},{:.3}",
                p.step,
                opt_f(p.val_l1),
                p.train_loss,
                p.trials,
                p.success,
                p.bad_grasp,
                p.handover_failure,
                p.wrong_target.map_or(String::new(), |w| w.to_string()),
                p.misplacement,
                p.eval_wall_s
            );
        }
        out
    }

    /// Parses [`Curve::to_csv`]'s text (`file` names it in errors).
    pub fn parse(text: &str, file: &Path) -> Result<Curve, CurveError> {
        let err = |line: usize, why: String| CurveError::Parse {
            file: file.to_owned(),
            line,
            why,
        };
        let mut lines = text.lines().enumerate();
        match lines.next() {
            Some((_, h)) if h.trim() == HEADER => {}
            _ => return Err(err(1, format!("expected the header {HEADER:?}"))),
        }
        let mut points: Vec<CurvePoint> = Vec::new();
        for (i, line) in lines {
            if line.trim().is_empty() {
                continue;
            }
            let n = i + 1;
            let f: Vec<&str> = line.split(',').collect();
            if f.len() != 10 {
                return Err(err(n, format!("{} fields, expected 10", f.len())));
            }
            let int = |k: usize, name: &str| {
                f[k].trim()
                    .parse::<usize>()
                    .map_err(|e| err(n, format!("{name} {:?}: {e}", f[k])))
            };
            let float = |k: usize, name: &str| {
                f[k].trim()
                    .parse::<f64>()
                    .map_err(|e| err(n, format!("{name} {:?}: {e}", f[k])))
            };
            let p = CurvePoint {
                step: int(0, "step")?,
                val_l1: if f[1].trim().is_empty() {
                    None
                } else {
                    Some(float(1, "val_l1")?)
                },
                train_loss: float(2, "train_loss")?,
                trials: int(3, "trials")?,
                success: int(4, "success")?,
                bad_grasp: int(5, "bad_grasp")?,
                handover_failure: int(6, "handover_failure")?,
                wrong_target: if f[7].trim().is_empty() {
                    None
                } else {
                    Some(int(7, "wrong_target")?)
                },
                misplacement: int(8, "misplacement")?,
                eval_wall_s: float(9, "eval_wall_s")?,
            };
            if points.last().is_some_and(|q| q.step >= p.step) {
                return Err(err(
                    n,
                    format!("step {} does not follow the previous", p.step),
                ));
            }
            points.push(p);
        }
        Ok(Curve { points })
    }

    /// Reads `path`; a missing file is an empty curve.
    pub fn read(path: &Path) -> Result<Curve, CurveError> {
        match std::fs::read_to_string(path) {
            Ok(t) => Curve::parse(&t, path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Curve::default()),
            Err(e) => Err(CurveError::Io(path.to_owned(), e)),
        }
    }

    /// Writes the curve to `path`.
    pub fn write(&self, path: &Path) -> Result<(), CurveError> {
        std::fs::write(path, self.to_csv()).map_err(|e| CurveError::Io(path.to_owned(), e))
    }

    /// Appends `p`, replacing points at or after its step (a rerun of the same point).
    pub fn push(&mut self, p: CurvePoint) {
        self.points.retain(|q| q.step < p.step);
        self.points.push(p);
    }

    /// Whether the curve has a point at `step`.
    pub fn has(&self, step: usize) -> bool {
        self.points.iter().any(|p| p.step == step)
    }
}

/// The steps at which the curve is evaluated before the end of training: every `every` steps
/// up to (not including) `steps`; none when `every` is 0.
pub fn stops(steps: usize, every: usize) -> Vec<usize> {
    if every == 0 {
        return Vec::new();
    }
    (1..)
        .map(|k| k * every)
        .take_while(|&s| s < steps)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(step: usize, wrong: Option<usize>) -> CurvePoint {
        CurvePoint {
            step,
            val_l1: (step > 0).then_some(0.125),
            train_loss: 0.5,
            trials: 20,
            success: 7,
            bad_grasp: 10,
            handover_failure: 1,
            wrong_target: wrong,
            misplacement: 2,
            eval_wall_s: 12.5,
        }
    }

    #[test]
    fn csv_round_trips_and_names_the_bad_line() {
        let c = Curve {
            points: vec![point(0, Some(0)), point(500, None), point(1000, Some(3))],
        };
        let f = Path::new("vca/curve.csv");
        assert_eq!(Curve::parse(&c.to_csv(), f).unwrap(), c);
        assert_eq!(c.points[0].success_pct(), 35.0);
        let broken = c.to_csv().replace("500,", "x,");
        let e = Curve::parse(&broken, f).unwrap_err().to_string();
        assert!(e.starts_with("vca/curve.csv:3: step \"x\""), "{e}");
        let unordered = format!("{HEADER}\n{}", &c.to_csv()[HEADER.len() + 1..])
            + &Curve {
                points: vec![point(10, None)],
            }
            .to_csv()[HEADER.len() + 1..];
        assert!(Curve::parse(&unordered, f).is_err());
    }

    #[test]
    fn push_replaces_later_points_and_stops_end_before_the_last_step() {
        let mut c = Curve::default();
        c.push(point(100, None));
        c.push(point(200, None));
        c.push(point(150, None));
        assert_eq!(
            c.points.iter().map(|p| p.step).collect::<Vec<_>>(),
            [100, 150]
        );
        assert!(c.has(150) && !c.has(200));
        assert_eq!(stops(1000, 250), [250, 500, 750]);
        assert_eq!(stops(1000, 0), Vec::<usize>::new());
        assert_eq!(stops(100, 300), Vec::<usize>::new());
    }
}
