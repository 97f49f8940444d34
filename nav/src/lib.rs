//! The opinion-navigation law of the paper, pure: its equations ([`law`]), parameters and
//! presets ([`params`]), the pitchfork analysis ([`bifurcation`]), mocap frames to the law's
//! observation ([`observe`]), the watchdog's verdict ([`watchdog`]), the speed governor of
//! `[safety]` ([`safety`]) and what one loop tick does with them ([`tick::LoopLaw`]). No clock,
//! no IO, no allocation on the per-tick path: the live loop, the lockstep sim and resim all run
//! this crate, so a logged trial re-simulates through the very code that ran on the robot.
//!
//! ```
//! use onav_nav::bifurcation::critical_attention;
//! use onav_nav::params::NavParams;
//! let p = NavParams::deadlock();
//! assert_eq!(critical_attention(p.d, p.alpha), p.d / p.alpha);
//! ```

pub mod bifurcation;
pub mod law;
pub mod observe;
pub mod params;
pub mod safety;
pub mod tick;
pub mod watchdog;
