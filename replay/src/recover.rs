//! Recovering a crashed trial file, and rewriting a trial with an edit (for determinism tests).
//!
//! [`recover`] is the logger's own [`onav_logger::recover_trial`] (one implementation of the
//! format): every message of the closed chunks of an unfinished file, rewritten with a footer
//! into a file the seeking readers open. [`rewrite_trial`] copies a trial through the logger's
//! writer, letting the caller change any payload on the way (the attached config, metadata and
//! start time kept), so a test can alter one logged pose and see `resim` name the tick.

use std::path::Path;

use onav_logger::{
    recover_trial, FinishError, ReadError, RecoverError, Recovery, Sample, Select, TrialHead,
    TrialReader, TrialSummary, TrialWriter, WriteError, WriterOptions,
};

/// Rewrites what can be read of `src` (typically left without footer by a crash) into a
/// finished MCAP file at `dst`; returns the copy's counts and how much was recovered.
pub fn recover(src: &Path, dst: &Path) -> Result<(TrialSummary, Recovery), RecoverError> {
    recover_trial(src, dst)
}

/// A trial could not be rewritten.
#[derive(Debug, thiserror::Error)]
pub enum RewriteError {
    /// The source cannot be opened, or its head read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The copy cannot be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The copy cannot be finished.
    #[error(transparent)]
    Finish(#[from] FinishError),
}

/// Copies the onav payloads of `src` into a new trial file `dst` through the logger's writer,
/// in file order, after `edit` had its chance to change each one (`/tf` and `/cmd_vel` are
/// derived again from the edited payloads). Name, scenario, host, parameters, the attached
/// config and the start time are kept. Returns the copy's counts and how much of `src` was
/// read.
pub fn rewrite_trial(
    src: &Path,
    dst: &Path,
    mut edit: impl FnMut(&mut Sample),
) -> Result<(TrialSummary, Recovery), RewriteError> {
    let mut meta = TrialHead::read(src)?.meta("rewritten");
    meta.notes
        .insert("rewritten_from".to_owned(), src.display().to_string());
    let mut writer = TrialWriter::create_at(dst, &meta, &WriterOptions::default())?;
    let mut reader = TrialReader::open(src, Select::PAYLOADS)?;
    for mut sample in reader.samples() {
        edit(&mut sample);
        writer.write_sample(&sample)?;
    }
    let recovery = reader.recovery().clone();
    Ok((writer.finish()?, recovery))
}
