//! Where played frames come from: a trial's logged MocapFrames, an ETH/UCY file of real people,
//! or a sim scenario's humans, each as [`TimedFrame`]s (time since the source's start, frame).
//!
//! - **MCAP** ([`McapFrames`]): the logged frames in file order, timed by their logged publish
//!   stamp, streamed ([`TrialReader`]), so an unfinished file plays its closed chunks.
//! - **ETH/UCY** ([`EthFrames`], `*.txt`): every track of the file through the sim's reader
//!   ([`onav_world::movers::load_eth`], interpolated, heading from motion), sampled at a rate;
//!   each frame holds the people present at that instant (at most `MAX_BODIES`, ids = the
//!   file's pedestrian ids, names `p<id>`), from the file's first annotation to its last.
//! - **Scenario** ([`ScenarioFrames`], `*.toml`): the scenario's humans, scripted and recorded,
//!   filmed by the sim's own [`VirtualVicon`] (its rate, noise and seed) for its `duration_s`.
//!
//! ETH/UCY and scenario frames carry **humans only**: no robot body (nothing here drives a
//! robot). A loop fed only these frames sees no robot and holds; play them beside a source
//! that tracks the robot (the real Vicon through ingest, or the sim lab), which publishes its
//! own frames, or record them with the logger to look at the crowd.

use std::path::{Path, PathBuf};

use onav_bus::{Body, MocapFrame};
use onav_logger::{ReadError, Recovery, Sample, Select, TrialReader};
use onav_nav::observe::quat_of_yaw;
use onav_world::movers::{load_eth, Track, TrackError};
use onav_world::scenario::{Scenario, ScenarioError};
use onav_world::vicon::{s_to_ns, VirtualVicon, World, WorldError};

/// Height of a human's hat marker in generated frames, m (as the sim's Vicon).
const HAT_Z: f64 = 1.7;

/// One frame to play and when, relative to the source's first frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimedFrame {
    /// Time since the source's start, ns.
    pub t_ns: u64,
    /// The frame (seq and stamps are set again when published).
    pub frame: MocapFrame,
}

/// A source of frames could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The trial file cannot be opened.
    #[error(transparent)]
    Open(#[from] ReadError),
    /// The ETH/UCY file is unreadable or malformed.
    #[error(transparent)]
    Track(#[from] TrackError),
    /// The scenario is refused.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The scenario's world cannot be built.
    #[error(transparent)]
    World(#[from] WorldError),
    /// The rate is not positive and finite.
    #[error("the frame rate must be a positive number of Hz, got {0}")]
    Rate(f64),
    /// The file's kind is not known by its extension.
    #[error("{0}: not a trial (.mcap), an ETH/UCY file (.txt) or a scenario (.toml)")]
    UnknownKind(PathBuf),
}

/// What kind of file a path names, by its extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SourceKind {
    /// A trial (`.mcap`).
    Mcap,
    /// An ETH/UCY track file (`.txt`).
    Eth,
    /// A sim scenario (`.toml`).
    Scenario,
}

impl SourceKind {
    /// The kind of `path`.
    pub fn of(path: &Path) -> Result<SourceKind, SourceError> {
        match path.extension().and_then(|e| e.to_str()) {
            Some("mcap") => Ok(SourceKind::Mcap),
            Some("txt") => Ok(SourceKind::Eth),
            Some("toml") => Ok(SourceKind::Scenario),
            _ => Err(SourceError::UnknownKind(path.to_owned())),
        }
    }
}

/// Frames to play, in order.
pub trait FrameSource: Iterator<Item = TimedFrame> {
    /// How much of the file has been read (MCAP sources only).
    fn recovery(&self) -> Option<&Recovery> {
        None
    }
}

/// The logged frames of a trial file (see the module docs).
pub struct McapFrames {
    stream: TrialReader<std::io::BufReader<std::fs::File>>,
    first_ns: Option<u64>,
}

impl McapFrames {
    /// Opens a trial file.
    pub fn open(path: &Path) -> Result<McapFrames, SourceError> {
        Ok(McapFrames {
            stream: TrialReader::open(path, Select::FRAMES)?,
            first_ns: None,
        })
    }
}

impl Iterator for McapFrames {
    type Item = TimedFrame;
    fn next(&mut self) -> Option<TimedFrame> {
        for sample in self.stream.samples() {
            if let Sample::Mocap(frame) = sample {
                let first = *self.first_ns.get_or_insert(frame.publish_time_ns);
                return Some(TimedFrame {
                    t_ns: frame.publish_time_ns.saturating_sub(first),
                    frame,
                });
            }
        }
        None
    }
}

impl FrameSource for McapFrames {
    fn recovery(&self) -> Option<&Recovery> {
        Some(self.stream.recovery())
    }
}

/// The people of an ETH/UCY file as frames (see the module docs).
pub struct EthFrames {
    tracks: Vec<Track>,
    rate_hz: f64,
    period_ns: u64,
    first_t: f64,
    end_ns: u64,
    k: u64,
}

impl EthFrames {
    /// Loads `path` and samples it at `rate_hz`.
    pub fn open(path: &Path, rate_hz: f64) -> Result<EthFrames, SourceError> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(SourceError::Rate(rate_hz));
        }
        let tracks = load_eth(path)?;
        let first_t = tracks
            .iter()
            .map(Track::first_t)
            .fold(f64::INFINITY, f64::min);
        let last_t = tracks
            .iter()
            .map(Track::last_t)
            .fold(f64::NEG_INFINITY, f64::max);
        let span = if first_t.is_finite() && last_t >= first_t {
            last_t - first_t
        } else {
            0.0
        };
        Ok(EthFrames {
            tracks,
            rate_hz,
            period_ns: s_to_ns(1.0 / rate_hz).max(1),
            first_t: if first_t.is_finite() { first_t } else { 0.0 },
            end_ns: s_to_ns(span),
            k: 0,
        })
    }

    /// The length of the recording, ns.
    pub fn span_ns(&self) -> u64 {
        self.end_ns
    }
}

impl Iterator for EthFrames {
    type Item = TimedFrame;
    fn next(&mut self) -> Option<TimedFrame> {
        let t_ns = self.k * self.period_ns;
        if t_ns > self.end_ns {
            return None;
        }
        // k / rate, not ns * 1e-9: the last annotation's time is then hit exactly.
        let t = self.first_t + self.k as f64 / self.rate_hz;
        let mut frame = MocapFrame::EMPTY;
        frame.frame_number = self.k;
        frame.source_time_ns = t_ns;
        for track in &self.tracks {
            let s = track.at(t);
            if !s.present {
                continue;
            }
            let body = Body::tracked(
                track.ped_id,
                &format!("p{}", track.ped_id),
                [s.position.x, s.position.y, HAT_Z],
                quat_of_yaw(s.heading),
            );
            if !frame.push(body) {
                break;
            }
        }
        self.k += 1;
        Some(TimedFrame { t_ns, frame })
    }
}

impl FrameSource for EthFrames {}

/// A scenario's humans filmed by the sim's Vicon (see the module docs).
pub struct ScenarioFrames {
    world: World,
    vicon: VirtualVicon,
    end_ns: u64,
}

impl ScenarioFrames {
    /// Loads the scenario (and the recorded files it names).
    pub fn open(path: &Path) -> Result<ScenarioFrames, SourceError> {
        let scenario = Scenario::load(path)?;
        let world = World::from_scenario(&scenario)?;
        let vicon = VirtualVicon::new(&scenario.mocap, &world);
        Ok(ScenarioFrames {
            world,
            vicon,
            end_ns: s_to_ns(scenario.duration_s),
        })
    }

    /// The scenario's duration, ns.
    pub fn span_ns(&self) -> u64 {
        self.end_ns
    }
}

impl Iterator for ScenarioFrames {
    type Item = TimedFrame;
    fn next(&mut self) -> Option<TimedFrame> {
        let t_ns = self.vicon.next_frame_ns();
        if t_ns > self.end_ns {
            return None;
        }
        self.world.advance_to(t_ns);
        let filmed = self.vicon.capture(&self.world);
        // Body 0 is the robot: humans only (module docs).
        let mut frame = filmed;
        frame.clear();
        for body in filmed.bodies().iter().skip(1) {
            frame.push(*body);
        }
        Some(TimedFrame { t_ns, frame })
    }
}

impl FrameSource for ScenarioFrames {}

/// Opens `path` as its kind says; `rate_hz` is the ETH/UCY sampling rate.
pub fn open_source(path: &Path, rate_hz: f64) -> Result<Box<dyn FrameSource>, SourceError> {
    Ok(match SourceKind::of(path)? {
        SourceKind::Mcap => Box::new(McapFrames::open(path)?),
        SourceKind::Eth => Box::new(EthFrames::open(path, rate_hz)?),
        SourceKind::Scenario => Box::new(ScenarioFrames::open(path)?),
    })
}

/// How many frames a source holds and the time of its last one, ns (one pass over it).
pub fn survey(path: &Path, rate_hz: f64) -> Result<(u64, u64), SourceError> {
    let mut n = 0;
    let mut last = 0;
    for f in open_source(path, rate_hz)? {
        n += 1;
        last = f.t_ns;
    }
    Ok((n, last))
}
