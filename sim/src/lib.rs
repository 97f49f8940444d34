//! onav's virtual lab on top of its world (`onav-world`: scenarios, movers, the Jackal, the virtual
//! Vicon, metrics):
//! - [`trial`]: [`trial::run_trial`], deterministic, the loop's own tick on simulated time, and its data
//!   (summary, trajectory);
//! - [`grid`]: the paper's 9 configurations x 2 betas x N seeds;
//! - [`sweep`]: one configuration over the human's bearing angle and onset (adapt, keep, collide);
//! - [`plot`]: the PNGs, one module per figure (trial, grid, bifurcation, sweep);
//! - [`files`]: a trial's directory (`summary.json`, `trajectory.csv`, `trial.png`);
//! - [`live`]: the lab as a process (`onav-sim live`), on the bus or as Vicon UDP;
//! - [`crowd`]: beyond the paper, the robot crossing a recorded ETH/UCY crowd (`onav-sim crowd`):
//!   a straight line, the law, and the law with the speed governor.
//!
//! ```
//! use onav_sim::grid::{grid_scenario, Lean};
//! use onav_world::metrics::Side;
//! use onav_sim::trial::run_trial;
//! // The robot biased left meets a human bearing to their own left (towards the robot's right): it passes left.
//! let result = run_trial(&grid_scenario(Lean::L, Lean::L, 45.0, 1)).unwrap();
//! assert_eq!(result.metrics.side, Side::Left);
//! assert!(!result.metrics.collided && !result.metrics.deadlock);
//! ```

pub mod crowd;
pub mod files;
pub mod grid;
pub mod live;
pub mod plot;
pub mod sweep;
pub mod trial;
