//! Resim of one file N times in one process (default 200): the best and median of resim's own
//! wall time, warm (README, Figures, Resim).
fn main() {
    let mut args = std::env::args().skip(1);
    let path = std::path::PathBuf::from(args.next().expect("file"));
    let n: usize = args.next().map(|s| s.parse().expect("n")).unwrap_or(200);
    let mut walls = Vec::new();
    let mut computes = Vec::new();
    let mut trial = 0;
    for _ in 0..n {
        let r = onav_replay::resim::resim(&path).expect("resim");
        walls.push(r.wall_ns);
        computes.push(r.compute_ns);
        trial = r.trial_ns;
    }
    walls.sort();
    computes.sort();
    let ratio = |ns: u64| trial as f64 / ns as f64;
    println!(
        "wall: best {} us ({:.0}x), median {} us ({:.0}x); ticks alone: median {} us",
        walls[0] / 1000,
        ratio(walls[0]),
        walls[n / 2] / 1000,
        ratio(walls[n / 2]),
        computes[n / 2] / 1000
    );
}
