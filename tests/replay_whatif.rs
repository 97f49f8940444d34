//! What-if on a live trial, through the real `onav-replay`: the shipped sim lab recorded by
//! `onav run` with the speed governor on (`[loop.safety] enabled = true`), then
//! `resim --set beta_deg=30 --set bias=0 --out DIR` writes the what-if's plots, trajectory and
//! metrics beside the logged run's; without `--set` the same file still re-simulates bit for
//! bit (the governor's fields included); bad settings are refused naming the key.
#![allow(clippy::unwrap_used)]

mod common;
mod replay_support;

use common::*;
use onav_logger::schema::Sample;
use onav_logger::{Select, TrialReader};
use replay_support::*;
use std::path::PathBuf;
use std::sync::OnceLock;

/// One trial for every test of this file, recorded under the stack lock in cargo's target tmp
/// dir; the governor is on, as in the lab configs.
fn trial() -> &'static PathBuf {
    static TRIAL: OnceLock<PathBuf> = OnceLock::new();
    TRIAL.get_or_init(|| {
        let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("replay_whatif");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let _stack = stack_lock();
        let prefix = Prefix::unique("whatif");
        let cfg = sim_stack(
            &dir,
            "sim-governed.toml",
            free_udp_port(),
            &[("[ingest]", "[loop.safety]\nenabled = true\n\n[ingest]")],
        );
        onav_run(
            &cfg,
            &dir.join("trials"),
            &prefix,
            std::time::Duration::from_secs(90),
        );
        let files = mcaps_in(&dir.join("trials"));
        assert_eq!(files.len(), 1, "one MCAP for the trial: {files:?}");
        files[0].clone()
    })
}

#[test]
fn resim_without_set_is_still_identical_and_the_log_records_the_governor() {
    let out = replay(&["resim", trial().to_str().unwrap()], &[]);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", out.stderr);
    assert!(text.lines().any(|l| l.starts_with("identical: ")), "{text}");
    // The governor acted in the logged run (the human passes within its slow distance) and
    // the log says so tick by tick.
    let scales: Vec<f64> = TrialReader::open(trial(), Select::RESIM)
        .unwrap()
        .samples()
        .filter_map(|s| match s {
            Sample::State(s) => Some(s.speed_scale),
            _ => None,
        })
        .collect();
    assert!(scales.len() > 300, "{} states", scales.len());
    assert!(scales.iter().all(|s| (0.0..=1.0).contains(s)), "{scales:?}");
    assert!(scales.iter().any(|s| *s < 1.0), "the governor never slowed");
}

#[test]
fn a_what_if_writes_plots_trajectory_and_metrics_beside_the_logged_run() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("whatif");
    let out = replay(
        &[
            "resim",
            trial().to_str().unwrap(),
            "--set",
            "beta_deg=30",
            "--set",
            "bias=0",
            "--out",
            out_dir.to_str().unwrap(),
        ],
        &[],
    );
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", out.stderr);
    assert!(text.contains("| time to goal |"), "{text}");
    let png = std::fs::read(out_dir.join("whatif.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    assert!(png.len() > 20_000, "{} bytes", png.len());

    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("metrics.json")).unwrap()).unwrap();
    let beta = |run: &str| m[run]["beta"].as_f64().unwrap().to_degrees();
    assert!((beta("logged_params") - 45.0).abs() < 1e-9, "{m}");
    assert!((beta("whatif_params") - 30.0).abs() < 1e-9, "{m}");
    assert_eq!(
        m["whatif_params"]["safety"]["enabled"], true,
        "kept from the log"
    );
    for run in ["logged", "whatif"] {
        for key in [
            "side",
            "min_distance_m",
            "path_length_m",
            "max_curvature",
            "collided",
        ] {
            assert!(m[run].get(key).is_some(), "{run}.{key}: {m}");
        }
        assert!(
            m[run]["time_to_goal_s"].is_f64(),
            "{run} reaches the goal: {m}"
        );
        assert_eq!(m[run]["collided"], false, "{m}");
    }

    let csv = std::fs::read_to_string(out_dir.join("trajectory.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (lx, wx) = (col("logged_x"), col("whatif_x"));
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(
        rows.len() as u64,
        m["logged_ticks"].as_u64().unwrap() + m["extended_ticks"].as_u64().unwrap()
    );
    // Both start where the logged robot started, then part.
    let first = rows.iter().find(|r| !r[wx].is_empty()).unwrap();
    assert_eq!(first[lx], first[wx]);
    let widest = rows
        .iter()
        .filter(|r| !r[lx].is_empty() && !r[wx].is_empty())
        .map(|r| (r[lx].parse::<f64>().unwrap() - r[wx].parse::<f64>().unwrap()).abs())
        .fold(0.0f64, f64::max);
    assert!(widest > 0.05, "the paths never part: {widest} m");
}

#[test]
fn bad_settings_are_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("whatif");
    let trial = trial().to_str().unwrap();
    let out_dir = out_dir.to_str().unwrap();
    for (args, names) in [
        (vec!["--set", "betta_deg=30", "--out", out_dir], "betta_deg"),
        (
            vec!["--set", "beta_deg=120", "--out", out_dir],
            "nav.beta_deg",
        ),
        (
            vec!["--set", "ttc_stop_s=-1", "--out", out_dir],
            "safety.ttc_stop_s",
        ),
        (vec!["--set", "beta_deg", "--out", out_dir], "KEY=VALUE"),
        (vec!["--set", "bias=0"], "--out"),
        (vec!["--out", out_dir], "--set"),
    ] {
        let mut all = vec!["resim", trial];
        all.extend(&args);
        let out = replay(&all, &[]);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}{}",
            out.stdout,
            out.stderr
        );
        assert!(out.stderr.contains(names), "{args:?}: {}", out.stderr);
        assert!(!out.stdout.contains("identical"), "{args:?} ran a resim");
    }
    assert!(!std::path::Path::new(out_dir).exists(), "nothing written");
}
