//! The pitchfork of the paper's section III: the reduced opinion dynamics dz/dt = -d z + u tanh(alpha z + c),
//! its critical attention u* = d / alpha, its equilibria for a given u and c = gamma tan(eta_h) + b, and their
//! stability.
//!
//! For c = 0 and u < u*, z = 0 is the only equilibrium and it is stable (deadlock); for u > u* it is unstable
//! and two symmetric stable equilibria exist. For c != 0 the pitchfork unfolds towards the sign of c: the robot
//! prefers left iff gamma tan(eta_h) + b > 0.

/// The critical attention u* = d / alpha at which z = 0 loses stability.
pub fn critical_attention(d: f64, alpha: f64) -> f64 {
    d / alpha
}

/// The reduced dynamics f(z) = -d z + u tanh(alpha z + c).
pub fn reduced_rate(z: f64, u: f64, c: f64, d: f64, alpha: f64) -> f64 {
    -d * z + u * libm::tanh(alpha * z + c)
}

/// df/dz = -d + u alpha (1 - tanh²(alpha z + c)).
pub fn reduced_slope(z: f64, u: f64, c: f64, d: f64, alpha: f64) -> f64 {
    let t = libm::tanh(alpha * z + c);
    -d + u * alpha * (1.0 - t * t)
}

/// An equilibrium of the reduced dynamics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Equilibrium {
    /// The opinion z at equilibrium.
    pub z: f64,
    /// Linearly stable (df/dz < 0).
    pub stable: bool,
}

/// Up to three equilibria, in increasing z.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Equilibria {
    len: usize,
    items: [Equilibrium; 3],
}

impl Equilibria {
    /// The equilibria found, in increasing z.
    pub fn as_slice(&self) -> &[Equilibrium] {
        &self.items[..self.len]
    }

    /// The stable ones.
    pub fn stable(&self) -> impl Iterator<Item = &Equilibrium> {
        self.as_slice().iter().filter(|e| e.stable)
    }

    fn push(&mut self, e: Equilibrium) {
        if self.len < 3
            && self
                .as_slice()
                .last()
                .is_none_or(|last| (e.z - last.z).abs() > 1e-9)
        {
            self.items[self.len] = e;
            self.len += 1;
        }
    }
}

/// The equilibria of dz/dt = -d z + u tanh(alpha z + c) for attention `u >= 0` (d, alpha > 0).
///
/// Every equilibrium satisfies abs(z) <= u / d, so the roots are bracketed on a fine grid of that interval and
/// refined by bisection. A root exactly at a fold (tangency) may be missed; that is a measure-zero set of u.
pub fn equilibria(u: f64, c: f64, d: f64, alpha: f64) -> Equilibria {
    const GRID: usize = 4000;
    let mut out = Equilibria {
        len: 0,
        items: [Equilibrium {
            z: 0.0,
            stable: false,
        }; 3],
    };
    let f = |z: f64| reduced_rate(z, u, c, d, alpha);
    let bound = u.abs() / d + 1e-6;
    let (lo, hi) = (-bound, bound);
    let mut z0 = lo;
    let mut f0 = f(z0);
    for i in 1..=GRID {
        let z1 = lo + (hi - lo) * i as f64 / GRID as f64;
        let f1 = f(z1);
        let root = if f0 == 0.0 {
            Some(z0)
        } else if f0 * f1 < 0.0 {
            let (mut a, mut b, mut fa) = (z0, z1, f0);
            for _ in 0..200 {
                let m = 0.5 * (a + b);
                if m <= a || m >= b {
                    break;
                }
                let fm = f(m);
                if fm == 0.0 {
                    a = m;
                    b = m;
                    break;
                }
                if fa * fm < 0.0 {
                    b = m;
                } else {
                    a = m;
                    fa = fm;
                }
            }
            Some(0.5 * (a + b))
        } else {
            None
        };
        if let Some(z) = root {
            out.push(Equilibrium {
                z,
                stable: reduced_slope(z, u, c, d, alpha) < 0.0,
            });
        }
        z0 = z1;
        f0 = f1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::NavParams;

    #[test]
    fn critical_attention_is_d_over_alpha() {
        let p = NavParams::deadlock();
        assert_eq!(critical_attention(p.d, p.alpha), 5.0);
        // The linearisation at 0 changes sign exactly there.
        assert!(reduced_slope(0.0, 4.999, 0.0, p.d, p.alpha) < 0.0);
        assert!(reduced_slope(0.0, 5.001, 0.0, p.d, p.alpha) > 0.0);
    }

    #[test]
    fn below_critical_attention_deadlock_is_the_only_equilibrium_and_stable() {
        let (d, alpha) = (0.5, 0.1);
        for u in [0.0, 1.0, 4.0, 4.9] {
            let eq = equilibria(u, 0.0, d, alpha);
            assert_eq!(eq.as_slice().len(), 1, "u = {u}: {eq:?}");
            assert!(eq.as_slice()[0].z.abs() < 1e-9);
            assert!(eq.as_slice()[0].stable);
        }
    }

    #[test]
    fn above_critical_attention_two_symmetric_stable_opinions_appear() {
        let (d, alpha) = (0.5, 0.1);
        for u in [5.5, 8.0, 20.0] {
            let eq = equilibria(u, 0.0, d, alpha);
            let s = eq.as_slice();
            assert_eq!(s.len(), 3, "u = {u}: {eq:?}");
            assert!(s[0].stable && !s[1].stable && s[2].stable, "{eq:?}");
            assert!(s[1].z.abs() < 1e-9);
            assert!((s[0].z + s[2].z).abs() < 1e-9, "symmetric: {eq:?}");
            assert!(s[2].z > 0.0);
        }
        // The strength of the opinion grows with attention.
        let z_at = |u| equilibria(u, 0.0, d, alpha).as_slice()[2].z;
        assert!(z_at(20.0) > z_at(8.0));
    }

    /// Integrates the reduced dynamics from z = 0 with attention rising past u*.
    fn decision(c: f64) -> f64 {
        let (d, alpha) = (0.5, 0.1);
        let mut z = 0.0;
        let dt = 0.01;
        for i in 0..3000 {
            let u = 10.0 * (i as f64 / 3000.0);
            z += dt * reduced_rate(z, u, c, d, alpha);
        }
        z
    }

    #[test]
    fn the_unfolding_picks_left_iff_gamma_tan_eta_plus_bias_is_positive() {
        let p = NavParams::deadlock();
        for (eta_h, b) in [
            (0.1, 0.0),
            (0.0, 0.5),
            (-0.1, 0.5),
            (0.2, -0.5),
            (-0.1, 0.0),
            (0.0, -0.5),
        ] {
            let c = p.gamma * libm::tan(eta_h) + b;
            let z = decision(c);
            assert_eq!(
                z > 0.0,
                c > 0.0,
                "eta_h = {eta_h}, b = {b}: c = {c}, z = {z}"
            );
            assert!(z.abs() > 1.0, "a strong opinion forms: {z}");
            // Just above u*, the only stable equilibrium is on the side of c.
            let eq = equilibria(5.2, c, p.d, p.alpha);
            let stable: Vec<f64> = eq.stable().map(|e| e.z).collect();
            assert_eq!(stable.len(), 1, "{eq:?}");
            assert_eq!(stable[0] > 0.0, c > 0.0);
        }
    }
}
