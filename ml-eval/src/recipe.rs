//! Named pipeline recipes: the settings of a measured `vca-ml-eval pipeline` run under one
//! name, so that `vca pipeline --recipe cpu --out DIR` repeats it. A recipe fills in the
//! options the command line leaves out; an option given on the command line wins. The values
//! are written as they would be typed, so the command line's parser checks them as it checks
//! a user's.

use std::ffi::OsString;

/// A named set of pipeline options.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Recipe {
    /// The CI machine's recipe (2 cores, no GPU; release build): 300 expert episodes, a fifth
    /// of them with a mid-reach reset; 48,000 steps at batch 16 (what two hours hold at about
    /// 100 ms a step), both learning rates 3e-4, constant to step 24,000 and then a half cosine
    /// to zero; the onset drawn 8 more times;
    /// learning-curve points every 8,000 steps; 100 trials each of basic and basic+reset, two
    /// at once (the results of one at a time, in about half the wall time).
    Cpu,
}

impl Recipe {
    /// The options it sets: (clap argument id, the value as typed).
    pub fn settings(self) -> &'static [(&'static str, &'static str)] {
        match self {
            Recipe::Cpu => &[
                ("episodes", "300"),
                ("reset_fraction", "0.2"),
                ("steps", "48000"),
                ("batch_size", "16"),
                ("lr", "3e-4"),
                ("backbone_lr", "3e-4"),
                ("lr_decay_from", "24000"),
                ("onset_repeat", "8"),
                ("curve_every", "8000"),
                ("curve_trials", "10"),
                ("trials", "100"),
                ("condition", "basic,basic+reset"),
                ("eval_jobs", "2"),
            ],
        }
    }

    /// The recipe's options that `given` (is this argument id on the command line?) leaves
    /// out, as command-line arguments (`--reset-fraction 0.2 ...`).
    pub fn arguments(self, given: impl Fn(&str) -> bool) -> Vec<OsString> {
        self.settings()
            .iter()
            .filter(|(id, _)| !given(id))
            .flat_map(|(id, value)| {
                [
                    OsString::from(format!("--{}", id.replace('_', "-"))),
                    OsString::from(*value),
                ]
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_on_the_command_line_win_over_the_recipe() {
        let all = Recipe::Cpu.arguments(|_| false);
        assert_eq!(all.len(), 2 * Recipe::Cpu.settings().len());
        assert_eq!(all[0], "--episodes");
        assert_eq!(all[1], "300");
        let some = Recipe::Cpu.arguments(|id| id == "steps" || id == "reset_fraction");
        assert_eq!(some.len(), all.len() - 4);
        assert!(
            !some
                .iter()
                .any(|a| a == "--steps" || a == "--reset-fraction")
        );
        assert!(some.iter().any(|a| a == "--lr-decay-from"));
    }
}
