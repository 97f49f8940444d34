//! The law's parameters: the paper's presets, the `[nav]` configuration table, and validation that names the field.
//!
//! Configuration keys of the `[nav]` table (every one optional but `preset`, which defaults to `"deadlock"`):
//!
//! | key | meaning | deadlock | two-human |
//! |---|---|---|---|
//! | `preset` | `"deadlock"` or `"two-human"` | | |
//! | `d` | opinion damping d_r | 0.5 | 0.1 |
//! | `alpha` | self-reinforcement alpha_r | 0.1 | 0.1 |
//! | `gamma` | weight of the human's proxy opinion gamma_r | 3 | 4 |
//! | `bias` | robot bias b_r (> 0: left) | 0 | 0 |
//! | `k` | heading gain k_r, 1/s | 1 | 1.5 |
//! | `beta_deg` | heading deviation beta_r, degrees, in (0, 90] | 45 | 45 |
//! | `speed` | constant forward speed V_r, m/s | 0.7 | 0.75 |
//! | `attention` | `"first-order"` or `"hill"` | first-order | hill |
//! | `tau_u` | attention time constant (first order), s | 1 | |
//! | `r` | critical distance R_r, m | 11 | 7 |
//! | `e_max` | clip of the exponent of exp(kappa (R - chi)) (first order; a guard: 700 never binds for R < 700) | 700 | |
//! | `u_lo`, `u_hi`, `n` | Hill floor, ceiling, exponent | | 0, 1.5, 7 |
//!
//! Each preset holds what its section of the paper states and nothing more: the field of view
//! (+-60 degrees), the 20 m range and the reset of z and u with no focal human are stated for the
//! two-human experiment only (section IV-A), so the `deadlock` preset (section IV-B) has none of
//! them. `eta_max_deg` and `e_max` are numeric guards the paper does not have (the first never binds
//! before the focal human is within 10 degrees of abreast, the second never for R = 11).
//! | `range_m` | detection range, m (`inf`: none) | inf | 20 |
//! | `fov_deg` | half field of view, degrees (180: the whole circle) | 180 | 60 |
//! | `reset_without_focal` | with no focal human, z = u = 0 (else they evolve with no human: no cue, no attention drive) | false | true |
//! | `eta_max_deg` | clamp of abs(eta_h) inside tan | 80 | 80 |
//! | `goal_radius_m` | arrival radius | 0.2 | 0.2 |
//! | `goal_line_half_width_m` | half width of the goal line (see [`crate::law`]) | 1.0 | 1.0 |
//! | `v_max`, `omega_max` | platform speed limits (Jackal: 2.0 m/s, 4.0 rad/s) | | |
//! | `accel_max`, `angular_accel_max` | platform acceleration limits (Jackal: 20 m/s², 25 rad/s²) | | |
//!
//! The speed governor's keys are a table of their own, `[safety]` ([`crate::safety`]); the
//! presets have it off. [`NavConfig::resolve_with`] resolves both into one [`NavParams`].

use serde::{Deserialize, Serialize};

use crate::safety::{SafetyConfig, SafetyError, SafetyParams};

/// How attention u follows the focal human.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "form", rename_all = "kebab-case")]
pub enum Attention {
    /// tau_u -> 0: u = u_lo + (u_hi - u_lo) (R kappa)^n / ((R kappa)^n + chi^n).
    Hill {
        /// Floor u_lo (>= 0).
        u_lo: f64,
        /// Ceiling u_hi (> u_lo).
        u_hi: f64,
        /// Critical distance R, m.
        r: f64,
        /// Hill exponent n (> 0).
        n: f64,
    },
    /// tau_u du/dt = -u + exp(min(kappa (R - chi), e_max)).
    FirstOrder {
        /// Time constant tau_u, s.
        tau_u: f64,
        /// Critical distance R, m.
        r: f64,
        /// Clip of the exponent, so u stays finite.
        e_max: f64,
    },
}

/// The platform's limits, applied to every command before it leaves the loop.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlatformLimits {
    /// Most forward speed magnitude, m/s.
    pub v_max: f64,
    /// Most turn rate magnitude, rad/s.
    pub omega_max: f64,
    /// Most forward acceleration magnitude, m/s².
    pub accel_max: f64,
    /// Most angular acceleration magnitude, rad/s².
    pub angular_accel_max: f64,
}

impl PlatformLimits {
    /// The Clearpath Jackal's controller limits.
    pub const JACKAL: PlatformLimits = PlatformLimits {
        v_max: 2.0,
        omega_max: 4.0,
        accel_max: 20.0,
        angular_accel_max: 25.0,
    };
}

/// Every parameter of the law, resolved and validated.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NavParams {
    /// Opinion damping d_r (> 0).
    pub d: f64,
    /// Self-reinforcement alpha_r (> 0).
    pub alpha: f64,
    /// Weight gamma_r of the proxy opinion tan(eta_h) (> 0).
    pub gamma: f64,
    /// Bias b_r (> 0 favours passing left).
    pub bias: f64,
    /// Heading gain k_r, 1/s (> 0).
    pub k: f64,
    /// Heading deviation beta_r, rad, in (0, pi/2].
    pub beta: f64,
    /// Constant forward speed V_r, m/s.
    pub speed: f64,
    /// Attention form and its parameters.
    pub attention: Attention,
    /// Detection range, m (infinite: no range; `null` in JSON).
    #[serde(with = "unbounded")]
    pub range_m: f64,
    /// Half field of view, rad: candidates have a bearing in (-fov_half, fov_half); pi: the whole
    /// circle.
    pub fov_half: f64,
    /// With no focal human, reset z = u = 0 (the two-human experiment); otherwise they evolve
    /// with no human: no proxy opinion, no attention drive (first order: g = 0; Hill: u = u_lo).
    pub reset_without_focal: bool,
    /// Clamp of abs(eta_h) inside tan(eta_h), rad, in (0, pi/2).
    pub eta_max: f64,
    /// Arrival radius around the goal, m.
    pub goal_radius_m: f64,
    /// Half width of the goal line: crossing it within this distance of the goal is arrival, m.
    pub goal_line_half_width_m: f64,
    /// Platform limits.
    pub limits: PlatformLimits,
    /// The speed governor (`[safety]`; off in the presets).
    pub safety: SafetyParams,
}

/// The `e_max` that clips nothing the paper's attention can reach (exp(700) is still finite).
pub const E_MAX_NONE: f64 = 700.0;

/// `range_m` in JSON: a number, or `null` for no range (JSON has no infinity).
mod unbounded {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
    }
}

/// The names of the paper's parameter sets.
pub const PRESETS: [&str; 2] = ["deadlock", "two-human"];

impl NavParams {
    /// The deadlock-breaking experiment (paper section IV-B): d = 0.5, alpha = 0.1, gamma = 3, tau_u = k = 1,
    /// first-order attention with R = 11, V_r = 0.7, b = 0, beta = pi/4. The section states no field of
    /// view, no range and no reset without a focal human, so the preset has none.
    pub fn deadlock() -> NavParams {
        NavParams {
            d: 0.5,
            alpha: 0.1,
            gamma: 3.0,
            bias: 0.0,
            k: 1.0,
            beta: core::f64::consts::FRAC_PI_4,
            speed: 0.7,
            attention: Attention::FirstOrder {
                tau_u: 1.0,
                r: 11.0,
                e_max: E_MAX_NONE,
            },
            range_m: f64::INFINITY,
            fov_half: core::f64::consts::PI,
            reset_without_focal: false,
            ..NavParams::common()
        }
    }

    /// The two-human runs (paper section IV-A): d = alpha = 0.1, gamma = 4, k = 1.5, beta = pi/4, Hill attention
    /// with u_lo = 0, u_hi = 1.5 (2.5 in the last trial), R = n = 7, V_r = 0.75; humans within 20 m and
    /// (-pi/3, pi/3) of the heading; z = u = 0 with none.
    pub fn two_human() -> NavParams {
        NavParams {
            d: 0.1,
            alpha: 0.1,
            gamma: 4.0,
            bias: 0.0,
            k: 1.5,
            beta: core::f64::consts::FRAC_PI_4,
            speed: 0.75,
            attention: Attention::Hill {
                u_lo: 0.0,
                u_hi: 1.5,
                r: 7.0,
                n: 7.0,
            },
            range_m: 20.0,
            fov_half: core::f64::consts::FRAC_PI_3,
            reset_without_focal: true,
            ..NavParams::common()
        }
    }

    fn common() -> NavParams {
        NavParams {
            d: 0.0,
            alpha: 0.0,
            gamma: 0.0,
            bias: 0.0,
            k: 0.0,
            beta: 0.0,
            speed: 0.0,
            attention: Attention::Hill {
                u_lo: 0.0,
                u_hi: 0.0,
                r: 0.0,
                n: 0.0,
            },
            range_m: f64::INFINITY,
            fov_half: core::f64::consts::PI,
            reset_without_focal: false,
            eta_max: 80f64.to_radians(),
            goal_radius_m: 0.2,
            goal_line_half_width_m: 1.0,
            limits: PlatformLimits::JACKAL,
            safety: SafetyParams::OFF,
        }
    }

    /// A preset by name (see [`PRESETS`]).
    pub fn preset(name: &str) -> Result<NavParams, ParamError> {
        match name {
            "deadlock" => Ok(NavParams::deadlock()),
            "two-human" => Ok(NavParams::two_human()),
            other => Err(ParamError::UnknownPreset(other.to_string())),
        }
    }

    /// The critical attention u* = d / alpha.
    pub fn critical_attention(&self) -> f64 {
        self.d / self.alpha
    }

    /// Checks every bound; the error names the `[nav]` key at fault.
    pub fn validate(&self) -> Result<(), ParamError> {
        use core::f64::consts::{FRAC_PI_2, PI};
        positive("d", self.d)?;
        positive("alpha", self.alpha)?;
        positive("gamma", self.gamma)?;
        finite("bias", self.bias)?;
        positive("k", self.k)?;
        within(
            "beta_deg",
            self.beta.to_degrees(),
            self.beta > 0.0 && self.beta <= FRAC_PI_2,
            "in (0, 90]",
        )?;
        positive("speed", self.speed)?;
        match self.attention {
            Attention::Hill { u_lo, u_hi, r, n } => {
                within("u_lo", u_lo, u_lo.is_finite() && u_lo >= 0.0, ">= 0")?;
                within("u_hi", u_hi, u_hi.is_finite() && u_hi > u_lo, "> u_lo")?;
                positive("r", r)?;
                positive("n", n)?;
            }
            Attention::FirstOrder { tau_u, r, e_max } => {
                positive("tau_u", tau_u)?;
                positive("r", r)?;
                within(
                    "e_max",
                    e_max,
                    e_max.is_finite() && e_max > 0.0 && e_max <= 700.0,
                    "in (0, 700]",
                )?;
            }
        }
        within(
            "range_m",
            self.range_m,
            self.range_m > 0.0,
            "> 0 (inf: no range)",
        )?;
        within(
            "fov_deg",
            self.fov_half.to_degrees(),
            self.fov_half > 0.0 && self.fov_half <= PI,
            "in (0, 180]",
        )?;
        within(
            "eta_max_deg",
            self.eta_max.to_degrees(),
            self.eta_max > 0.0 && self.eta_max < FRAC_PI_2,
            "in (0, 90)",
        )?;
        positive("goal_radius_m", self.goal_radius_m)?;
        within(
            "goal_line_half_width_m",
            self.goal_line_half_width_m,
            self.goal_line_half_width_m.is_finite() && self.goal_line_half_width_m >= 0.0,
            ">= 0",
        )?;
        positive("v_max", self.limits.v_max)?;
        positive("omega_max", self.limits.omega_max)?;
        positive("accel_max", self.limits.accel_max)?;
        positive("angular_accel_max", self.limits.angular_accel_max)?;
        within(
            "speed",
            self.speed,
            self.speed <= self.limits.v_max,
            "<= v_max",
        )?;
        self.safety.validate()?;
        Ok(())
    }
}

fn within(field: &'static str, value: f64, ok: bool, rule: &'static str) -> Result<(), ParamError> {
    if ok {
        Ok(())
    } else {
        Err(ParamError::OutOfRange { field, value, rule })
    }
}

fn positive(field: &'static str, value: f64) -> Result<(), ParamError> {
    within(
        field,
        value,
        value.is_finite() && value > 0.0,
        "> 0 and finite",
    )
}

fn finite(field: &'static str, value: f64) -> Result<(), ParamError> {
    within(field, value, value.is_finite(), "finite")
}

/// A parameter set that cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// The preset name is not one of [`PRESETS`].
    #[error("nav.preset: unknown preset {0:?} (known: deadlock, two-human)")]
    UnknownPreset(String),
    /// A value is outside its bound.
    #[error("nav.{field}: {value} is not {rule}")]
    OutOfRange {
        /// The `[nav]` key.
        field: &'static str,
        /// The value given (degrees for the `_deg` keys).
        value: f64,
        /// The bound it breaks.
        rule: &'static str,
    },
    /// The `[safety]` table is refused (the message names its key).
    #[error(transparent)]
    Safety(#[from] SafetyError),
    /// A key of one attention form was given while the other form is in use.
    #[error("nav.{field}: only applies to {form} attention (set attention = \"{form}\")")]
    WrongAttentionForm {
        /// The `[nav]` key.
        field: &'static str,
        /// The form the key belongs to.
        form: &'static str,
    },
}

/// The kind of attention named in a `[nav]` table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AttentionKind {
    /// Hill function, tau_u -> 0.
    Hill,
    /// First-order dynamics with the clipped exponential.
    FirstOrder,
}

/// The `[nav]` table of a scenario or stack config: a preset and any overrides (see the module docs for keys).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)]
pub struct NavConfig {
    pub preset: Option<String>,
    pub d: Option<f64>,
    pub alpha: Option<f64>,
    pub gamma: Option<f64>,
    pub bias: Option<f64>,
    pub k: Option<f64>,
    pub beta_deg: Option<f64>,
    pub speed: Option<f64>,
    pub attention: Option<AttentionKind>,
    pub tau_u: Option<f64>,
    pub r: Option<f64>,
    pub e_max: Option<f64>,
    pub u_lo: Option<f64>,
    pub u_hi: Option<f64>,
    pub n: Option<f64>,
    pub range_m: Option<f64>,
    pub fov_deg: Option<f64>,
    pub reset_without_focal: Option<bool>,
    pub eta_max_deg: Option<f64>,
    pub goal_radius_m: Option<f64>,
    pub goal_line_half_width_m: Option<f64>,
    pub v_max: Option<f64>,
    pub omega_max: Option<f64>,
    pub accel_max: Option<f64>,
    pub angular_accel_max: Option<f64>,
}

impl NavConfig {
    /// The preset with the overrides applied and the `[safety]` table's governor, validated.
    pub fn resolve_with(&self, safety: &SafetyConfig) -> Result<NavParams, ParamError> {
        let mut p = self.resolve()?;
        p.safety = safety.resolve()?;
        Ok(p)
    }

    /// The preset with the overrides applied (the governor off), validated.
    pub fn resolve(&self) -> Result<NavParams, ParamError> {
        let mut p = NavParams::preset(self.preset.as_deref().unwrap_or("deadlock"))?;
        let set = |slot: &mut f64, v: Option<f64>| {
            if let Some(v) = v {
                *slot = v;
            }
        };
        set(&mut p.d, self.d);
        set(&mut p.alpha, self.alpha);
        set(&mut p.gamma, self.gamma);
        set(&mut p.bias, self.bias);
        set(&mut p.k, self.k);
        if let Some(b) = self.beta_deg {
            p.beta = b.to_radians();
        }
        set(&mut p.speed, self.speed);
        set(&mut p.range_m, self.range_m);
        if let Some(r) = self.reset_without_focal {
            p.reset_without_focal = r;
        }
        if let Some(f) = self.fov_deg {
            p.fov_half = f.to_radians();
        }
        if let Some(e) = self.eta_max_deg {
            p.eta_max = e.to_radians();
        }
        set(&mut p.goal_radius_m, self.goal_radius_m);
        set(&mut p.goal_line_half_width_m, self.goal_line_half_width_m);
        set(&mut p.limits.v_max, self.v_max);
        set(&mut p.limits.omega_max, self.omega_max);
        set(&mut p.limits.accel_max, self.accel_max);
        set(&mut p.limits.angular_accel_max, self.angular_accel_max);

        // The attention form: switching form starts from that form's paper defaults, keeping R.
        let current_r = match p.attention {
            Attention::Hill { r, .. } | Attention::FirstOrder { r, .. } => r,
        };
        let kind = self.attention.unwrap_or(match p.attention {
            Attention::Hill { .. } => AttentionKind::Hill,
            Attention::FirstOrder { .. } => AttentionKind::FirstOrder,
        });
        p.attention = match (kind, p.attention) {
            (AttentionKind::Hill, Attention::Hill { u_lo, u_hi, r, n }) => {
                Attention::Hill { u_lo, u_hi, r, n }
            }
            (AttentionKind::Hill, _) => Attention::Hill {
                u_lo: 0.0,
                u_hi: 1.5,
                r: current_r,
                n: 7.0,
            },
            (AttentionKind::FirstOrder, Attention::FirstOrder { tau_u, r, e_max }) => {
                Attention::FirstOrder { tau_u, r, e_max }
            }
            (AttentionKind::FirstOrder, _) => Attention::FirstOrder {
                tau_u: 1.0,
                r: current_r,
                e_max: E_MAX_NONE,
            },
        };
        match &mut p.attention {
            Attention::Hill { u_lo, u_hi, r, n } => {
                for (field, v) in [("tau_u", self.tau_u), ("e_max", self.e_max)] {
                    if v.is_some() {
                        return Err(ParamError::WrongAttentionForm {
                            field,
                            form: "first-order",
                        });
                    }
                }
                set(u_lo, self.u_lo);
                set(u_hi, self.u_hi);
                set(r, self.r);
                set(n, self.n);
            }
            Attention::FirstOrder { tau_u, r, e_max } => {
                for (field, v) in [("u_lo", self.u_lo), ("u_hi", self.u_hi), ("n", self.n)] {
                    if v.is_some() {
                        return Err(ParamError::WrongAttentionForm {
                            field,
                            form: "hill",
                        });
                    }
                }
                set(tau_u, self.tau_u);
                set(r, self.r);
                set(e_max, self.e_max);
            }
        }
        p.validate()?;
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nav(toml_text: &str) -> Result<NavParams, ParamError> {
        let cfg: NavConfig = toml::from_str(toml_text).expect("toml");
        cfg.resolve()
    }

    #[test]
    fn presets_are_the_papers_and_valid() {
        for name in PRESETS {
            NavParams::preset(name)
                .expect("preset")
                .validate()
                .expect("valid");
        }
        let p = NavParams::deadlock();
        assert_eq!(
            (p.d, p.alpha, p.gamma, p.k, p.speed),
            (0.5, 0.1, 3.0, 1.0, 0.7)
        );
        assert!((p.critical_attention() - 5.0).abs() < 1e-12);
        // The deadlock section states no field of view, range or reset.
        assert_eq!(p.fov_half, core::f64::consts::PI);
        assert_eq!(p.range_m, f64::INFINITY);
        assert!(!p.reset_without_focal);
        let p = NavParams::two_human();
        assert_eq!(
            (p.d, p.alpha, p.gamma, p.k, p.speed),
            (0.1, 0.1, 4.0, 1.5, 0.75)
        );
        assert_eq!(
            p.attention,
            Attention::Hill {
                u_lo: 0.0,
                u_hi: 1.5,
                r: 7.0,
                n: 7.0
            }
        );
        assert!((p.fov_half.to_degrees() - 60.0).abs() < 1e-12);
        assert_eq!(p.range_m, 20.0);
        assert!(p.reset_without_focal);
    }

    #[test]
    fn the_presets_fields_can_be_set_both_ways() {
        let p = nav("fov_deg = 60
range_m = 20
reset_without_focal = true")
        .expect("ok");
        assert!((p.fov_half.to_degrees() - 60.0).abs() < 1e-12);
        assert!(p.reset_without_focal);
        let p = nav("preset = \"two-human\"\nfov_deg = 180\nrange_m = inf").expect("ok");
        assert_eq!(p.range_m, f64::INFINITY);
        assert_eq!(p.fov_half, core::f64::consts::PI);
    }

    #[test]
    fn overrides_apply_and_bad_fields_are_named() {
        let p = nav("preset = \"deadlock\"\nbias = 0.5\nbeta_deg = 30").expect("ok");
        assert_eq!(p.bias, 0.5);
        assert!((p.beta - core::f64::consts::FRAC_PI_6).abs() < 1e-15);
        let cases = [
            ("preset = \"nope\"", "nav.preset"),
            ("beta_deg = 0", "nav.beta_deg"),
            ("beta_deg = 91", "nav.beta_deg"),
            ("d = 0", "nav.d"),
            ("d = -1", "nav.d"),
            ("alpha = nan", "nav.alpha"),
            ("tau_u = 0", "nav.tau_u"),
            ("speed = 3", "nav.speed"),
            ("fov_deg = 0", "nav.fov_deg"),
            ("u_hi = 1", "nav.u_hi"),
            ("preset = \"two-human\"\nu_hi = -1", "nav.u_hi"),
            ("preset = \"two-human\"\nn = 0", "nav.n"),
        ];
        for (text, field) in cases {
            let err = nav(text).expect_err(text).to_string();
            assert!(err.starts_with(field), "{text}: {err}");
        }
        let unknown: Result<NavConfig, _> = toml::from_str("betta_deg = 3");
        assert!(unknown
            .expect_err("unknown key")
            .to_string()
            .contains("betta_deg"));
    }

    #[test]
    fn switching_attention_form_keeps_r() {
        let p = nav("attention = \"hill\"\nu_hi = 7").expect("ok");
        assert_eq!(
            p.attention,
            Attention::Hill {
                u_lo: 0.0,
                u_hi: 7.0,
                r: 11.0,
                n: 7.0
            }
        );
    }
}
