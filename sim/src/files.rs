//! The files a trial leaves in its directory: `summary.json` and `trajectory.csv` (the trial's data,
//! [`crate::trial`]) and `trial.png` (its plot, [`crate::plot::trial`]). The one place that depends on
//! both, so the trial knows nothing of plots.

use std::path::{Path, PathBuf};

use crate::plot::trial_plot;
use crate::trial::{TrialError, TrialResult};

/// Writes `DIR/summary.json`, `DIR/trajectory.csv` and `DIR/trial.png` (creating DIR).
pub fn write_trial(result: &TrialResult, dir: &Path) -> Result<(), TrialError> {
    let fail = |path: PathBuf, e: &dyn std::fmt::Display| TrialError::Write {
        message: e.to_string(),
        path,
    };
    std::fs::create_dir_all(dir).map_err(|e| fail(dir.to_path_buf(), &e))?;
    let summary = dir.join("summary.json");
    std::fs::write(&summary, result.summary_json() + "\n")
        .map_err(|e| fail(summary.clone(), &e))?;
    let csv = dir.join("trajectory.csv");
    std::fs::write(&csv, result.trajectory_csv()).map_err(|e| fail(csv.clone(), &e))?;
    let png = dir.join("trial.png");
    trial_plot(result, &png).map_err(|e| fail(png.clone(), &e))?;
    Ok(())
}
