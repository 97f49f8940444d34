//! The law's step, and the loop's tick with the speed governor, allocate nothing with 32 bodies
//! in view (a counting global allocator proves it, counting each test's own thread).

use nalgebra::Vector2;
use onav_nav::law::{step, Human, LawState, Observation, RobotPose};
use onav_nav::observe::{quat_of_yaw, Observer, NO_HUMANS};
use onav_nav::params::NavParams;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;
thread_local! {
    /// Allocations made by this thread (a const initialiser: reading it allocates nothing).
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

/// Allocations made so far by the calling thread.
fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // `try_with`: a thread being torn down has no counter any more.
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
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
        let before = allocations();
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
        let after = allocations();
        assert_eq!(after - before, 0, "allocations during 1000 ticks");
        assert!(state.u > 0.0, "the crowd was seen");
    }
}

#[test]
fn the_loops_tick_with_the_speed_governor_allocates_nothing_with_32_bodies() {
    use onav_nav::safety::SafetyParams;
    use onav_nav::tick::{HeldInput, LoopLaw};
    use onav_nav::watchdog::Health;
    let observer = Observer::new("jackal", None);
    let mut buf = NO_HUMANS;
    let goal = Vector2::new(0.0, 6.1);
    let mut params = NavParams::two_human();
    params.safety = SafetyParams::LAB;
    let mut core = LoopLaw::default();
    let mut frame = onav_bus::MocapFrame::EMPTY;
    let counted = allocations();
    drop(std::hint::black_box(Box::new(7u64)));
    assert_eq!(allocations(), counted + 1, "the counter counts this thread");
    let before = allocations();
    let mut slowed = false;
    for tick in 0..1000u64 {
        // 31 humans walking across, a new frame each tick.
        frame.clear();
        frame.push(onav_bus::Body::tracked(
            0,
            "jackal",
            [0.0, 0.0, 0.0],
            quat_of_yaw(1.5),
        ));
        for i in 1..32u32 {
            let a = f64::from(i) * 0.7;
            let x = 3.0 * a.cos() + 0.0012 * tick as f64;
            frame.push(onav_bus::Body::tracked(
                i,
                "h",
                [x, 2.0 + 3.0 * a.sin(), 1.7],
                quat_of_yaw(0.0),
            ));
        }
        frame.seq = tick;
        let (robot, humans) = observer.observe(&frame, &mut buf).expect("robot");
        let held = HeldInput {
            robot,
            humans,
            frame_number: tick,
            seq: tick,
        };
        let out = core.step(tick, Health::Ok, Some(held), goal, &params, 0.001);
        slowed |= out.nav.speed_scale < 1.0;
    }
    let after = allocations();
    assert_eq!(after - before, 0, "allocations during 1000 ticks");
    assert!(slowed, "the governor acted");
}
