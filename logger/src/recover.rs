//! A damaged trial file (typically one a crash left without footer) rewritten into a proper
//! one: [`recover_trial`] streams the original's closed chunks with a [`TrialReader`], says how
//! much came back and why the original stopped, and writes it all again through a
//! [`TrialWriter`], keeping the trial's own metadata, configuration and start time.

use std::path::Path;

use crate::options::WriterOptions;
use crate::read::{ReadError, Recovery, Select, TrialHead, TrialReader};
use crate::schema::DEFAULT_TF_FRAME;
use crate::writer::{FinishError, TrialSummary, TrialWriter, WriteError};

/// A recovered copy could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    /// The damaged file could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The copy could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The copy could not be finished.
    #[error(transparent)]
    Finish(#[from] FinishError),
}

/// Rewrites what can be read of a trial file into a proper MCAP file at `dst`: every onav
/// payload of its closed chunks in file order (`/tf` and `/cmd_vel` derived from them again),
/// the original's name, scenario, host, parameters, attachment and start time, its `onav`
/// metadata kept as `original_<key>` notes beside `recovered_from`, `recovered_messages` and
/// `recovery_error`. Returns the copy's summary and how much was recovered.
pub fn recover_trial(src: &Path, dst: &Path) -> Result<(TrialSummary, Recovery), RecoverError> {
    let head = TrialHead::read(src)?;
    let mut meta = head.meta("recovered");
    let onav = head.onav().cloned().unwrap_or_default();
    for (k, v) in &onav {
        meta.notes.insert(format!("original_{k}"), v.clone());
    }
    let options = WriterOptions {
        tf_frame_id: onav
            .get("tf_frame_id")
            .cloned()
            .unwrap_or_else(|| DEFAULT_TF_FRAME.to_owned()),
        ..WriterOptions::default()
    };
    // A first pass counts what comes back (the notes precede the messages in the copy), a
    // second one copies it: both stream, so a long trial is never held in memory.
    let mut counter = TrialReader::open(src, Select::PAYLOADS)?;
    counter.by_ref().for_each(drop);
    let recovery = counter.recovery().clone();
    meta.notes
        .insert("recovered_from".to_owned(), src.display().to_string());
    meta.notes.insert(
        "recovered_messages".to_owned(),
        recovery.messages().to_string(),
    );
    if let Some(e) = &recovery.error {
        meta.notes.insert("recovery_error".to_owned(), e.clone());
    }
    let mut writer = TrialWriter::create_at(dst, &meta, &options)?;
    let mut copy = TrialReader::open(src, Select::PAYLOADS)?;
    for sample in copy.samples() {
        writer.write_sample(&sample)?;
    }
    Ok((writer.finish()?, recovery))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::read::read_trial;
    use crate::schema::tests::{sample_cmd, sample_frame, sample_state, sample_timing};
    use crate::schema::Channel;
    use crate::TrialMeta;

    #[test]
    fn a_crashed_file_is_rewritten_into_a_finished_copy_keeping_its_start() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("lab.toml");
        std::fs::write(&cfg, "scenario = \"crossing\"\n").unwrap();
        let meta = TrialMeta::new("crash").with_config_file(&cfg).unwrap();
        let opts = WriterOptions {
            chunk_size: 4096,
            ..WriterOptions::default()
        };
        let mut w = TrialWriter::create(dir.path(), &meta, &opts).unwrap();
        for seq in 0..300 {
            w.write(&sample_frame(seq)).unwrap();
            w.write(&sample_cmd(seq)).unwrap();
            w.write(&sample_state(seq)).unwrap();
            w.write(&sample_timing(seq)).unwrap();
        }
        let original = w.finish().unwrap().path;
        let full = std::fs::read(&original).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &full[..full.len() / 2]).unwrap();

        let copy = dir.path().join("recovered.mcap");
        let (summary, recovery) = recover_trial(&cut, &copy).unwrap();
        assert!(!recovery.complete);
        assert!(recovery.error.is_some());
        let trial = read_trial(&copy).unwrap();
        assert!(trial.complete);
        // The onav channels as recovered; /tf and /cmd_vel are derived from them again.
        for c in &Channel::ALL[..5] {
            assert_eq!(trial.counts[c.index()], recovery.counts[c.index()], "{c:?}");
        }
        assert_eq!(trial.counts[Channel::Tf.index()], trial.frames.len() as u64);
        assert_eq!(
            summary.channel(Channel::MocapFrames).written,
            trial.frames.len() as u64
        );
        assert_eq!(trial.frames[5], sample_frame(5));
        let onav = &trial.metadata["onav"];
        let before = &read_trial(&original).unwrap().metadata["onav"];
        assert_eq!(onav["scenario"], "crossing");
        assert_eq!(onav["recovered_from"], cut.display().to_string());
        assert_eq!(onav["recovered_messages"], recovery.messages().to_string());
        assert!(onav.contains_key("recovery_error"));
        for key in ["start_time_utc", "start_unix_ns", "start_monotonic_ns"] {
            assert_eq!(onav[key], before[key], "{key}");
        }
        assert_eq!(trial.attachments[0].name, "lab.toml");
        assert_eq!(trial.attachments[0].data, std::fs::read(&cfg).unwrap());
    }
}
