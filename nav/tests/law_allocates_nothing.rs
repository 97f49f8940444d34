//! The law's step allocates nothing, with 32 humans in view (a counting global allocator proves it).

use nalgebra::Vector2;
use onav_nav::law::{step, Human, LawState, Observation, RobotPose};
use onav_nav::observe::{quat_of_yaw, Observer, NO_HUMANS};
use onav_nav::params::NavParams;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn observing_a_frame_and_stepping_the_law_allocate_nothing_with_32_bodies() {
    let mut frame = onav_bus::MocapFrame::EMPTY;
    frame.push(onav_bus::Body::tracked(
        0,
        "jackal",
        [0.0, 0.0, 0.0],
        quat_of_yaw(1.5),
    ));
    for i in 1..32u32 {
        let a = f64::from(i) * 0.7;
        frame.push(onav_bus::Body::tracked(
            i,
            "h",
            [3.0 * a.cos(), 4.0 + 3.0 * a.sin(), 1.7],
            quat_of_yaw(-1.5 + 0.05 * f64::from(i)),
        ));
    }
    let observer = Observer::new("jackal", None);
    let mut buf = NO_HUMANS;
    let goal = Vector2::new(0.0, 6.1);
    for params in [NavParams::deadlock(), NavParams::two_human()] {
        let mut state = LawState::new(Vector2::zeros());
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        for _ in 0..1000 {
            let (robot, humans): (RobotPose, &[Human]) =
                observer.observe(&frame, &mut buf).expect("robot");
            let out = step(
                &state,
                &Observation {
                    robot,
                    goal,
                    humans,
                },
                &params,
                0.001,
            );
            state = out.state;
        }
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(after - before, 0, "allocations during 1000 ticks");
        assert!(state.u > 0.0, "the crowd was seen");
    }
}
