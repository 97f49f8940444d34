//! The virtual lab's world, with no process around it: scenario files ([`scenario`]), human
//! movers, scripted and recorded ETH/UCY people ([`movers`]) and people who react to the robot
//! and each other ([`reactive`], with ORCA in [`orca`]), the Jackal unicycle ([`jackal`]),
//! the true state of the lab and the virtual Vicon that films it ([`vicon::World`],
//! [`vicon::VirtualVicon`]), and trial metrics ([`metrics`]). The lockstep sim, the live lab
//! process and replay's scenario source all build on it.
//!
//! ```
//! use onav_world::scenario::Scenario;
//! use onav_world::vicon::World;
//! use std::path::Path;
//! let text = "name = \"t\"\nperiod_s = 0.01\nduration_s = 1\n[robot]\nstart = [0.0, 0.0]\n\
//!             heading_deg = 0\ngoal = [5.0, 0.0]\n";
//! let scenario = Scenario::from_toml_str(text, Path::new("/")).unwrap();
//! assert!(World::from_scenario(&scenario).is_ok());
//! ```

pub mod jackal;
pub mod metrics;
pub mod movers;
pub mod orca;
pub mod reactive;
pub mod scenario;
pub mod vicon;
