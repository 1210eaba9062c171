//! Disturbances in the plant (`[[disturbances]]`): what the world does to the arm
//! beside its motors. A force pushing on the tip for a while, the tip held (a hand
//! or a clamp grabbing it), one joint blocked by an obstacle, a payload picked up.
//! They act on the emulated arm only: the controller's model never hears of them,
//! as it would not on the real arm.
//!
//! Each entry is resolved once, when the emulator starts ([`Schedule::resolve`]):
//! random elements (`at_jitter_s`, `force_random`) are drawn from the emulator's seed
//! (`[sim] seed`, `sim_drive --seed`), one stream per entry, so a trial repeats
//! exactly and adding an entry does not change the others' draws. An entry without
//! random elements is fully deterministic. The plant then keeps the schedule as a
//! fixed-size array ([`MAX_DISTURBANCES`] slots, with their start and end events):
//! its step never allocates, in `sim_drive` as beside the gateway's real-time loop.
//!
//! Times are the plant's: seconds since the drives' first cycle (the first SYNC, or
//! the first round of commands), the clock of `TruthRecord::t`. The gateway's
//! `/control.t` starts later, at its first control cycle, after the drives' enable
//! sequence (a few cycles).
//!
//! Each disturbance acts from the RK4 sub-step whose midpoint is past its start to
//! the last one whose midpoint is before its end, so its timing is that of the
//! sub-steps (0.1 ms at 10 per 1 ms period), not of the drives' cycles.

use crate::faults::SplitMix;
use arm::range::{above, sig, within};
use arm::{ArmParams, Mat2, Vec2};
use serde::{Deserialize, Serialize};

/// Most disturbances a set-up may list: the plant keeps them in a fixed array (and
/// the truth record's bit mask of active ones has 16 bits).
pub const MAX_DISTURBANCES: usize = 16;

/// Latest start and longest duration, s: a day, longer than any trial.
pub const TIME_MAX_S: f64 = 86_400.0;

/// Largest force at the tip, N: 5 kN, what the largest direct-drive motors
/// (5 kN·m) resist at a 1 m lever; no trial of these arms needs more.
pub const FORCE_MAX_N: f64 = 5_000.0;

/// Default stiffness of the hand that holds the tip, N/m: a rigid clamp (a human
/// arm gives ~ 1–5 kN/m and would let the tip move centimetres). Chosen so that
/// the tip moves less than 1 mm from where it is grabbed. Under the largest torques
/// the CICESE motors give (200 and 15 N·m, every sign) against gravity, the tip is
/// pushed with at most 1.22 kN on the paper's circle (J⁻ᵀ(τ − g), every posture of
/// the circle): 0.024 mm at rest. The harder case is the grab itself: catching the
/// arm moving along the circle at the field's c0 = 0.65 m/s (up to ≈ 3 J of kinetic
/// energy), either way round and anywhere on it, with the motors at their peaks,
/// stops it within 0.71 mm (0.1 ms sub-steps, Dahl joints; 1.65 mm at 10 MN/m,
/// 0.93 mm at 30 MN/m, which is why it is this stiff). The test
/// `the_held_tip_moves_less_than_a_millimetre_under_the_peak_torques` keeps both.
pub const HOLD_STIFFNESS_N_M: f64 = 5.0e7;

/// The hand's default damping, N·s/m: critical damping 2√(K m) of the arm's
/// lightest tip direction (m = 1/[`lightest_tip`], 0.503 kg on the CICESE arm:
/// D = 10.0 kN·s/m at the default K), so the grab does not ring where the tip is
/// lightest, and every mode of the held tip stays inside RK4's stability region
/// at a 0.1 ms sub-step (the double root at ωh = 1.00 on the CICESE arm, 1.63 on
/// the Pelican, against 2.78; checked for the set-up's arm, see [`plant_problems`]). Heavier directions ring
/// briefly (ζ = √(m_lightest / m)), damped by the joints' friction too.
pub fn critical_damping(arm: &ArmParams, stiffness_n_m: f64) -> f64 {
    2.0 * (stiffness_n_m / lightest_tip(arm)).sqrt()
}

/// What a disturbance does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DisturbanceKind {
    /// A force on the tip (N, base frame) for `duration_s`: τ_ext = Jᵀ(q) F.
    TipForce,
    /// The tip held where it is at `at_s`, for `duration_s`: a stiff spring-damper
    /// anchored at the grab point, τ_ext = Jᵀ(q) (K (y0 − y) − D ẏ).
    ///
    /// Modelled as a force at the tip rather than as both joints stopped (q̇ = 0):
    /// a hand or a clamp acts on the tip, so the motors, the joints' friction and
    /// the encoders keep their own physics while held (the bristles and the
    /// encoders see the hand's give); grabbing a moving arm is a collision of
    /// finite force, whose peak force and stopping distance the end event reports,
    /// not a velocity reset; the truth carries the hand's force (`f_ext`); and a grip
    /// can give way above a force (`max_force_n`). With the default stiffness the
    /// tip moves less than 1 mm: still in all but name.
    HoldTip,
    /// One joint blocked (an obstacle) for `duration_s`: its velocity held at zero.
    HoldJoint,
    /// A point mass picked up at the tip at `at_s`, carried from then on.
    Payload,
}

impl DisturbanceKind {
    /// Its name in the set-up file.
    pub fn name(&self) -> &'static str {
        match self {
            DisturbanceKind::TipForce => "tip_force",
            DisturbanceKind::HoldTip => "hold_tip",
            DisturbanceKind::HoldJoint => "hold_joint",
            DisturbanceKind::Payload => "payload",
        }
    }
}

/// A force of a given size in a direction drawn from the emulator's seed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomForce {
    /// |F|, N.
    pub magnitude: f64,
}

/// One `[[disturbances]]` entry as written. Which fields an entry needs depends
/// on its `kind` ([`DisturbanceSpec::problems`] says which are missing or do not
/// belong).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceSpec {
    /// What happens.
    pub kind: DisturbanceKind,
    /// When it begins, s of plant time (from the drives' first cycle).
    pub at_s: f64,
    /// A random delay of the onset, uniform in [0, at_jitter_s), drawn from the seed.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub at_jitter_s: f64,
    /// How long it lasts, s (every kind but `payload`, which stays).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// `tip_force`: the force on the tip, N, base frame (y1 horizontal, y2 up).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force: Option<[f64; 2]>,
    /// `tip_force`: a force of this size in a random direction, instead of `force`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force_random: Option<RandomForce>,
    /// `hold_joint`: the joint blocked, 1 (shoulder) or 2 (elbow).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint: Option<u8>,
    /// `payload`: the point mass at the tip, kg.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass_kg: Option<f64>,
    /// `hold_tip`: the hand's stiffness K, N/m ([`HOLD_STIFFNESS_N_M`] if not given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stiffness_n_m: Option<f64>,
    /// `hold_tip`: the hand's damping D, N·s/m ([`critical_damping`] if not given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping_n_s_m: Option<f64>,
    /// `hold_tip`: the most the hand transmits, N; asked for more, its grip slides
    /// (the force stays at this size and the grab point follows the tip). Not given:
    /// the hand holds whatever the arm does.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_force_n: Option<f64>,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// A field the entry's kind needs, absent.
fn missing(kind: DisturbanceKind, field: &str, what: &str) -> (String, String) {
    (field.into(), format!("missing: a {} needs {what}", kind.name()))
}

/// A field the entry's kind has no use for.
fn foreign(kind: DisturbanceKind, field: &str, whose: &str) -> (String, String) {
    (field.into(), format!("a {} has no {field} ({whose})", kind.name()))
}

impl DisturbanceSpec {
    /// Every value of this entry that cannot work, as (field within the entry, why);
    /// `period` is the control period, s (the shortest a disturbance may last).
    pub fn problems(&self, period: f64) -> Vec<(String, String)> {
        use DisturbanceKind::*;
        let mut out = Vec::new();
        let k = self.kind;
        let when = "plant time from the drives' first cycle; at most a day";
        if let Some(why) = within(self.at_s, 0.0, TIME_MAX_S, "s", when) {
            out.push(("at_s".into(), why));
        }
        if let Some(why) = within(self.at_jitter_s, 0.0, TIME_MAX_S, "s", "0 for none; at most a day") {
            out.push(("at_jitter_s".into(), why));
        }
        match (k, self.duration_s) {
            (Payload, Some(_)) => out.push(foreign(k, "duration_s", "a payload stays from at_s on")),
            (Payload, None) => {}
            (_, None) => out.push(missing(k, "duration_s", "duration_s, s")),
            (_, Some(d)) => {
                let lo = if period > 0.0 && period.is_finite() { period } else { 1e-3 };
                let why = format!(
                    "at least one period ({} ms), so that the drives sample the arm while it acts; at most a day",
                    sig(lo * 1e3)
                );
                if let Some(why) = within(d, lo, TIME_MAX_S, "s", &why) {
                    out.push(("duration_s".into(), why));
                }
            }
        }
        let force_why = format!("base frame; at most {} kN either way", sig(FORCE_MAX_N * 1e-3));
        match (k, self.force, self.force_random) {
            (TipForce, None, None) => {
                out.push(missing(k, "force", "force = [F1, F2] (N, base frame) or force_random = { magnitude = N }"))
            }
            (TipForce, Some(_), Some(_)) => {
                out.push(("force_random".into(), "a tip_force has either force or force_random, not both".into()))
            }
            (TipForce, Some(f), None) => {
                for (i, fi) in f.iter().enumerate() {
                    if let Some(why) = within(*fi, -FORCE_MAX_N, FORCE_MAX_N, "N", &force_why) {
                        out.push((format!("force[{i}]"), why));
                    }
                }
            }
            (TipForce, None, Some(r)) => {
                let why = format!("positive, at most {} kN", sig(FORCE_MAX_N * 1e-3));
                if let Some(why) = above(r.magnitude, 0.0, FORCE_MAX_N, "N", &why) {
                    out.push(("force_random.magnitude".into(), why));
                }
            }
            (_, f, r) => {
                if f.is_some() {
                    out.push(foreign(k, "force", "only a tip_force has"));
                }
                if r.is_some() {
                    out.push(foreign(k, "force_random", "only a tip_force has"));
                }
            }
        }
        match (k, self.joint) {
            (HoldJoint, None) => out.push(missing(k, "joint", "joint = 1 (shoulder) or 2 (elbow)")),
            (HoldJoint, Some(j)) => {
                if let Some(why) = within(j as f64, 1.0, 2.0, "", "joint 1 is the shoulder, 2 the elbow") {
                    out.push(("joint".into(), why));
                }
            }
            (_, Some(_)) => out.push(foreign(k, "joint", "only a hold_joint has; hold_tip holds both")),
            (_, None) => {}
        }
        match (k, self.mass_kg) {
            (Payload, None) => out.push(missing(k, "mass_kg", "mass_kg, kg")),
            (Payload, Some(m)) => {
                let why = "positive; link 2 with it at most the 500 kg of any link";
                if let Some(why) = above(m, 0.0, arm::params::LINK_MASS.1, "kg", why) {
                    out.push(("mass_kg".into(), why));
                }
            }
            (_, Some(_)) => out.push(foreign(k, "mass_kg", "only a payload has")),
            (_, None) => {}
        }
        let hand = [
            ("stiffness_n_m", self.stiffness_n_m, 1e9, "N/m", "positive; at most 1 GN/m, a steel clamp's"),
            ("damping_n_s_m", self.damping_n_s_m, 1e7, "N·s/m", "positive; at most 10 MN·s/m"),
            ("max_force_n", self.max_force_n, FORCE_MAX_N, "N", "positive; at most the 5 kN of any tip force"),
        ];
        for (field, v, hi, unit, why) in hand {
            match (k, v) {
                (HoldTip, Some(v)) => {
                    if let Some(why) = above(v, 0.0, hi, unit, why) {
                        out.push((field.into(), why));
                    }
                }
                (_, Some(_)) => out.push(foreign(k, field, "only a hold_tip's hand has")),
                _ => {}
            }
        }
        out
    }
}

/// Every problem of a list of entries, as (dotted field path, why): each entry's
/// own ([`DisturbanceSpec::problems`]) and the list's length.
pub fn problems(list: &[DisturbanceSpec], period: f64) -> Vec<(String, String)> {
    let mut out = Vec::new();
    if list.len() > MAX_DISTURBANCES {
        out.push((
            "disturbances".into(),
            format!(
                "{} entries: expected at most {MAX_DISTURBANCES} (the plant keeps a fixed list, so that its step never \
                 allocates)",
                list.len()
            ),
        ));
    }
    for (i, d) in list.iter().enumerate() {
        out.extend(d.problems(period).into_iter().map(|(f, why)| (format!("disturbances[{i}].{f}"), why)));
    }
    out
}

/// The problems of the list against the plant's arm and sub-step (each entry's own
/// values sane): link 2 with every payload within the links' mass range, and each
/// hand's spring-damper stable under RK4 at the sub-step `period / substeps`.
pub fn plant_problems(list: &[DisturbanceSpec], arm: &ArmParams, period: f64, substeps: u32) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut carried = arm.m2;
    for (i, d) in list.iter().enumerate() {
        if let (DisturbanceKind::Payload, Some(m)) = (d.kind, d.mass_kg) {
            carried += m;
            let hi = arm::params::LINK_MASS.1 - (carried - m);
            if carried > arm::params::LINK_MASS.1 {
                let why = format!(
                    "link 2 (m2 = {} kg) with the payloads picked up so far must stay within the 500 kg of any link",
                    sig(arm.m2)
                );
                out.push((format!("disturbances[{i}].mass_kg"), arm::range::outside(m, 0.0, hi.max(0.0), "kg", &why)));
            }
        }
    }
    let h = period / substeps.max(1) as f64;
    let mu = lightest_tip(arm);
    for (i, d) in list.iter().enumerate() {
        if d.kind != DisturbanceKind::HoldTip {
            continue;
        }
        let k = d.stiffness_n_m.unwrap_or(HOLD_STIFFNESS_N_M);
        let c = d.damping_n_s_m.unwrap_or_else(|| 2.0 * (k / mu).sqrt());
        if let Some(z) = unstable_mode(k, c, mu, h) {
            out.push((
                format!("disturbances[{i}].stiffness_n_m"),
                format!(
                    "K = {} N/m with D = {} N·s/m on the arm's lightest tip direction ({} kg) gives the held tip a \
                     mode at h·s = {} per RK4 sub-step of {} ms, outside RK4's stability region (the emulated hand \
                     would blow up instead of holding): lower K or D, or raise plant.substeps",
                    sig(k),
                    sig(c),
                    sig(1.0 / mu),
                    sig(z),
                    sig(h * 1e3)
                ),
            ));
        }
    }
    out
}

/// The largest eigenvalue of J M⁻¹ Jᵀ over every elbow angle, 1/kg: how light the
/// tip is in its lightest direction. J = R(q1) J(0, q2) and M depends on q2 only, so
/// the eigenvalues depend on q2 alone; scanned in 0.1° steps.
pub fn lightest_tip(arm: &ArmParams) -> f64 {
    let mut worst: f64 = 0.0;
    for k in 0..=3600 {
        let q = Vec2::new(0.0, -std::f64::consts::PI + k as f64 * std::f64::consts::TAU / 3600.0);
        let j = arm::jacobian(arm, &q);
        let Some(m_inv) = arm::inertia(arm, &q).try_inverse() else { continue };
        let a = j * m_inv * j.transpose();
        worst = worst.max(a.symmetric_eigenvalues().max());
    }
    worst
}

/// The held tip's mode s² + D μ s + K μ = 0 in the lightest direction (μ the
/// inverse mass) leaves RK4's stability region |1 + z + z²/2 + z³/6 + z⁴/24| ≤ 1
/// at z = h·s: `Some(|z|)` then.
fn unstable_mode(k: f64, d: f64, mu: f64, h: f64) -> Option<f64> {
    let (b, c) = (d * mu, k * mu);
    let disc = b * b - 4.0 * c;
    let roots = if disc >= 0.0 {
        let r = disc.sqrt();
        [((-b + r) / 2.0, 0.0), ((-b - r) / 2.0, 0.0)]
    } else {
        let r = (-disc).sqrt();
        [(-b / 2.0, r / 2.0), (-b / 2.0, -r / 2.0)]
    };
    roots.into_iter().find_map(|(re, im)| {
        let (x, y) = (re * h, im * h);
        // R(z) = 1 + z + z²/2 + z³/6 + z⁴/24 in complex arithmetic.
        let mul = |a: (f64, f64), b: (f64, f64)| (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
        let z = (x, y);
        let z2 = mul(z, z);
        let z3 = mul(z2, z);
        let z4 = mul(z3, z);
        let r = (1.0 + x + z2.0 / 2.0 + z3.0 / 6.0 + z4.0 / 24.0, y + z2.1 / 2.0 + z3.1 / 6.0 + z4.1 / 24.0);
        (r.0 * r.0 + r.1 * r.1 > 1.0).then(|| (x * x + y * y).sqrt())
    })
}

/// What a resolved disturbance does, with its drawn values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Effect {
    /// A force on the tip, N, base frame.
    TipForce {
        /// F.
        force: [f64; 2],
    },
    /// The tip held by a spring-damper anchored where it was grabbed.
    HoldTip {
        /// K, N/m.
        stiffness_n_m: f64,
        /// D, N·s/m.
        damping_n_s_m: f64,
        /// The most the hand transmits, N (infinite: it never gives way).
        max_force_n: f64,
    },
    /// A joint blocked.
    HoldJoint {
        /// 0 (shoulder) or 1 (elbow).
        joint: usize,
    },
    /// A point mass at the tip.
    Payload {
        /// kg.
        mass_kg: f64,
    },
}

impl Effect {
    /// The kind it is.
    pub fn kind(&self) -> DisturbanceKind {
        match self {
            Effect::TipForce { .. } => DisturbanceKind::TipForce,
            Effect::HoldTip { .. } => DisturbanceKind::HoldTip,
            Effect::HoldJoint { .. } => DisturbanceKind::HoldJoint,
            Effect::Payload { .. } => DisturbanceKind::Payload,
        }
    }
}

/// One disturbance, resolved: its window in plant time and what it does.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Disturbance {
    /// Its place in `[[disturbances]]`.
    pub index: u8,
    /// When it begins, s (at_s plus the drawn jitter).
    pub start_s: f64,
    /// When it ends, s (infinite for a payload).
    pub end_s: f64,
    /// What it does.
    pub effect: Effect,
}

/// Seed of each entry's random stream: the emulator's seed mixed with the entry's
/// place, so that the entries' draws are independent of each other and of the
/// fault generator's.
fn stream(seed: u64, index: usize) -> SplitMix {
    SplitMix::new(seed ^ 0xD15C_0B0E_5EED_0001u64.wrapping_mul(index as u64 + 1))
}

impl Disturbance {
    /// Entry `index` with its random elements drawn from `seed`, on `arm` (a hand's
    /// default damping is the arm's, [`critical_damping`]). Two draws are taken from
    /// the entry's stream whatever it uses, in this order: the onset's jitter, the
    /// random force's direction.
    pub fn resolve(spec: &DisturbanceSpec, index: usize, seed: u64, arm: &ArmParams) -> Disturbance {
        let mut rng = stream(seed, index);
        let (u_jitter, u_angle) = (rng.next_f64(), rng.next_f64());
        let start_s = spec.at_s + u_jitter * spec.at_jitter_s;
        let end_s = match spec.kind {
            DisturbanceKind::Payload => f64::INFINITY,
            _ => start_s + spec.duration_s.unwrap_or(0.0),
        };
        let effect = match spec.kind {
            DisturbanceKind::TipForce => {
                let force = match (spec.force, spec.force_random) {
                    (Some(f), _) => f,
                    (None, Some(r)) => {
                        let a = u_angle * std::f64::consts::TAU;
                        [r.magnitude * a.cos(), r.magnitude * a.sin()]
                    }
                    (None, None) => [0.0; 2],
                };
                Effect::TipForce { force }
            }
            DisturbanceKind::HoldTip => {
                let stiffness_n_m = spec.stiffness_n_m.unwrap_or(HOLD_STIFFNESS_N_M);
                Effect::HoldTip {
                    stiffness_n_m,
                    damping_n_s_m: spec.damping_n_s_m.unwrap_or_else(|| critical_damping(arm, stiffness_n_m)),
                    max_force_n: spec.max_force_n.unwrap_or(f64::INFINITY),
                }
            }
            DisturbanceKind::HoldJoint => Effect::HoldJoint { joint: spec.joint.unwrap_or(1).clamp(1, 2) as usize - 1 },
            DisturbanceKind::Payload => Effect::Payload { mass_kg: spec.mass_kg.unwrap_or(0.0) },
        };
        Disturbance { index: index as u8, start_s, end_s, effect }
    }
}

/// Every entry of `list` resolved with `seed` on `arm` (the plant's, without
/// payload): the disturbances a trial with this set-up and seed has, for a reader of
/// its log (the set-up is in every log's `trial` metadata) as for the plant.
pub fn timeline(list: &[DisturbanceSpec], seed: u64, arm: &ArmParams) -> Vec<Disturbance> {
    list.iter().enumerate().map(|(i, d)| Disturbance::resolve(d, i, seed, arm)).collect()
}

/// The disturbances a set-up file's text describes, resolved with its `[sim] seed`
/// (1 when absent) on its `[arm]`: for a reader of a trial log, whose `trial`
/// metadata holds the set-up as run (`gateway trial` takes the seed from the file).
/// Reads only `[[disturbances]]`, `[sim] seed` and `[arm]`.
pub fn of_set_up(text: &str) -> Result<Vec<Disturbance>, String> {
    let table: toml::Table = toml::from_str(text).map_err(|e| e.message().trim().to_string())?;
    let arm: ArmParams = match table.get("arm") {
        None => return Err("arm: missing".into()),
        Some(a) => a.clone().try_into().map_err(|e: toml::de::Error| format!("arm: {}", e.message().trim()))?,
    };
    let seed = match table.get("sim").and_then(|s| s.get("seed")) {
        None => 1,
        Some(v) => v.as_integer().and_then(|s| u64::try_from(s).ok()).ok_or("sim.seed: not a seed")?,
    };
    let list: Vec<DisturbanceSpec> = match table.get("disturbances") {
        None => Vec::new(),
        Some(v) => {
            v.clone().try_into().map_err(|e: toml::de::Error| format!("disturbances: {}", e.message().trim()))?
        }
    };
    Ok(timeline(&list, seed, &arm))
}

/// A disturbance began or ended, at plant time `t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "phase", rename_all = "snake_case")]
pub enum DisturbanceEvent {
    /// It acts from `t` on.
    Started {
        /// Its place in `[[disturbances]]`.
        index: u8,
        /// Plant time of the first sub-step it acts on, s.
        t: f64,
        /// What it does (with its drawn values).
        effect: Effect,
        /// The tip there, m (for a hold_tip: the grab point).
        tip: [f64; 2],
    },
    /// It acts no more from `t` on.
    Ended {
        /// Its place in `[[disturbances]]`.
        index: u8,
        /// Plant time of the first sub-step it no longer acts on, s.
        t: f64,
        /// Its kind.
        kind: DisturbanceKind,
        /// The largest force it put on the tip, N (tip_force, hold_tip; 0 otherwise).
        peak_force_n: f64,
        /// hold_tip: how far the tip got from where the hand last held it, m (a
        /// grip that slides carries the grab point along); 0 otherwise.
        peak_deflection_m: f64,
        /// The tip there, m.
        tip: [f64; 2],
    },
}

impl DisturbanceEvent {
    /// The disturbance's place in `[[disturbances]]`.
    pub fn index(&self) -> u8 {
        match self {
            DisturbanceEvent::Started { index, .. } | DisturbanceEvent::Ended { index, .. } => *index,
        }
    }

    /// Plant time, s.
    pub fn t(&self) -> f64 {
        match self {
            DisturbanceEvent::Started { t, .. } | DisturbanceEvent::Ended { t, .. } => *t,
        }
    }
}

impl std::fmt::Display for DisturbanceEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DisturbanceEvent::Started { index, t, effect, tip } => {
                write!(f, "disturbances[{index}] {} from {t:.4} s: ", effect.kind().name())?;
                match effect {
                    Effect::TipForce { force } => write!(f, "F = ({:.3}, {:.3}) N on the tip", force[0], force[1]),
                    Effect::HoldTip { stiffness_n_m, damping_n_s_m, max_force_n } => {
                        write!(
                            f,
                            "the tip held at ({:.4}, {:.4}) m (K = {} N/m, D = {} N·s/m",
                            tip[0],
                            tip[1],
                            sig(*stiffness_n_m),
                            sig(*damping_n_s_m)
                        )?;
                        if max_force_n.is_finite() {
                            write!(f, ", giving way above {} N)", sig(*max_force_n))
                        } else {
                            write!(f, ")")
                        }
                    }
                    Effect::HoldJoint { joint } => write!(f, "joint {} blocked", joint + 1),
                    Effect::Payload { mass_kg } => write!(f, "{} kg picked up at the tip", sig(*mass_kg)),
                }
            }
            DisturbanceEvent::Ended { index, t, kind, peak_force_n, peak_deflection_m, tip } => {
                write!(f, "disturbances[{index}] {} ended at {t:.4} s", kind.name())?;
                match kind {
                    DisturbanceKind::TipForce => write!(f, ""),
                    DisturbanceKind::HoldTip => write!(
                        f,
                        ": released at ({:.4}, {:.4}) m; the hand held with up to {} N, the tip moved up to {} mm",
                        tip[0],
                        tip[1],
                        sig(*peak_force_n),
                        sig(peak_deflection_m * 1e3)
                    ),
                    _ => write!(f, ": the tip at ({:.4}, {:.4}) m", tip[0], tip[1]),
                }
            }
        }
    }
}

/// Where a slot is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
enum Phase {
    #[default]
    Pending,
    Active,
    Done,
}

/// One disturbance and its state in the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Slot {
    d: Disturbance,
    phase: Phase,
    /// hold_tip: the grab point, m.
    anchor: Vec2,
    peak_force: f64,
    peak_deflection: f64,
}

const EMPTY: Slot = Slot {
    d: Disturbance {
        index: 0,
        start_s: f64::INFINITY,
        end_s: f64::INFINITY,
        effect: Effect::TipForce { force: [0.0; 2] },
    },
    phase: Phase::Done,
    anchor: Vec2::new(0.0, 0.0),
    peak_force: 0.0,
    peak_deflection: 0.0,
};

/// Start and end events the plant can have queued: two per slot, each once.
const EVENTS: usize = 2 * MAX_DISTURBANCES;

/// The plant's disturbances: a fixed array of slots, the external load they put on
/// the arm now, and the events not yet taken. Nothing here allocates after
/// [`Schedule::resolve`].
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    slots: [Slot; MAX_DISTURBANCES],
    len: usize,
    /// True while any slot is active (the plant's fast path otherwise).
    any: bool,
    /// Joints held still now.
    held: [bool; 2],
    events: [Option<DisturbanceEvent>; EVENTS],
    written: usize,
    read: usize,
}

impl Default for Schedule {
    fn default() -> Self {
        Schedule::none()
    }
}

/// The external load on the arm at one state: the force on the tip and the joint
/// torques from it and from the blocked joints.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct External {
    /// Force on the tip, N, base frame (tip forces and the hands holding it).
    pub f_tip: Vec2,
    /// Joint torques from outside the motors, N·m: Jᵀ f_tip plus, on a blocked joint,
    /// the torque the obstacle exerts to keep it still.
    pub tau: Vec2,
}

impl Schedule {
    /// No disturbances.
    pub fn none() -> Schedule {
        Schedule {
            slots: [EMPTY; MAX_DISTURBANCES],
            len: 0,
            any: false,
            held: [false; 2],
            events: [None; EVENTS],
            written: 0,
            read: 0,
        }
    }

    /// The entries of `list` resolved with `seed` on `arm` ([`timeline`]); refused
    /// beyond [`MAX_DISTURBANCES`].
    pub fn resolve(list: &[DisturbanceSpec], seed: u64, arm: &ArmParams) -> Result<Schedule, String> {
        if list.len() > MAX_DISTURBANCES {
            return Err(format!("disturbances: {} entries: expected at most {MAX_DISTURBANCES}", list.len()));
        }
        let mut s = Schedule::none();
        for (i, d) in timeline(list, seed, arm).into_iter().enumerate() {
            s.slots[i] = Slot { d, phase: Phase::Pending, ..EMPTY };
        }
        s.len = list.len();
        Ok(s)
    }

    /// The resolved disturbances.
    pub fn disturbances(&self) -> impl Iterator<Item = &Disturbance> {
        self.slots[..self.len].iter().map(|s| &s.d)
    }

    /// How many disturbances there are.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// True while any disturbance acts.
    pub fn any_active(&self) -> bool {
        self.any
    }

    /// Joints held still now.
    pub fn held(&self) -> [bool; 2] {
        self.held
    }

    /// Bit i set while `[[disturbances]]` entry i acts.
    pub fn active_mask(&self) -> u16 {
        self.slots[..self.len].iter().enumerate().fold(0, |m, (i, s)| m | ((s.phase == Phase::Active) as u16) << i)
    }

    /// The next start or end event not yet taken.
    pub fn poll_event(&mut self) -> Option<DisturbanceEvent> {
        (self.read < self.written)
            .then(|| {
                self.read += 1;
                self.events[self.read - 1]
            })
            .flatten()
    }

    fn push(&mut self, e: DisturbanceEvent) {
        // Each slot starts and ends once: EVENTS never runs out.
        if self.written < EVENTS {
            self.events[self.written] = Some(e);
            self.written += 1;
        }
    }

    /// Before the RK4 sub-step [t, t + h): end and begin the disturbances whose
    /// boundary the sub-step's midpoint has passed, applying what happens at that
    /// instant to `state` and `arm` (a blocked joint stops, a payload is grabbed, a
    /// hand closes on the tip). `base` is the arm without payloads.
    pub fn begin_substep(&mut self, t: f64, h: f64, q: &Vec2, qd: &mut Vec2, arm: &mut ArmParams) {
        let mid = t + 0.5 * h;
        let tip_of = |arm: &ArmParams| -> [f64; 2] { arm::forward(arm, q).into() };
        for i in 0..self.len {
            let s = self.slots[i];
            if s.phase == Phase::Active && mid >= s.d.end_s {
                self.slots[i].phase = Phase::Done;
                self.push(DisturbanceEvent::Ended {
                    index: s.d.index,
                    t,
                    kind: s.d.effect.kind(),
                    peak_force_n: s.peak_force,
                    peak_deflection_m: s.peak_deflection,
                    tip: tip_of(arm),
                });
            }
        }
        self.update_held();
        for i in 0..self.len {
            let s = self.slots[i];
            if s.phase != Phase::Pending || mid < s.d.start_s {
                continue;
            }
            match s.d.effect {
                Effect::HoldJoint { joint } => {
                    stop_joint(arm, q, qd, joint, self.held);
                }
                Effect::Payload { mass_kg } => {
                    let before = arm::inertia(arm, q);
                    *arm = with_payload(arm, mass_kg);
                    conserve_momentum(&before, &arm::inertia(arm, q), qd, self.held);
                }
                Effect::HoldTip { .. } => self.slots[i].anchor = Vec2::from(tip_of(arm)),
                Effect::TipForce { force } => self.slots[i].peak_force = Vec2::from(force).norm(),
            }
            self.slots[i].phase = Phase::Active;
            self.update_held();
            self.push(DisturbanceEvent::Started { index: s.d.index, t, effect: s.d.effect, tip: tip_of(arm) });
        }
        self.any = self.slots[..self.len].iter().any(|s| s.phase == Phase::Active);
    }

    fn update_held(&mut self) {
        self.held = [false; 2];
        for s in &self.slots[..self.len] {
            if let (Phase::Active, Effect::HoldJoint { joint }) = (s.phase, s.d.effect) {
                self.held[joint] = true;
            }
        }
    }

    /// The force on the tip at (q, q̇), N: the tip forces and each hand's
    /// K (y0 − y) − D ẏ, a hand's force no larger than its `max_force_n`.
    fn tip_force(&self, arm: &ArmParams, q: &Vec2, qd: &Vec2, j: &Mat2) -> Vec2 {
        let mut f = Vec2::zeros();
        let mut tip = None;
        for s in &self.slots[..self.len] {
            if s.phase != Phase::Active {
                continue;
            }
            match s.d.effect {
                Effect::TipForce { force } => f += Vec2::from(force),
                Effect::HoldTip { stiffness_n_m, damping_n_s_m, max_force_n } => {
                    let y = *tip.get_or_insert_with(|| arm::forward(arm, q));
                    f += hand_force(stiffness_n_m, damping_n_s_m, max_force_n, s.anchor - y, j * qd);
                }
                _ => {}
            }
        }
        f
    }

    /// Joint torques of the forces on the tip at (q, q̇), Jᵀ F, N·m (no constraint
    /// torques: the plant applies the blocked joints as constraints).
    pub fn force_torque(&self, arm: &ArmParams, q: &Vec2, qd: &Vec2) -> Vec2 {
        let j = arm::jacobian(arm, q);
        j.transpose() * self.tip_force(arm, q, qd, &j)
    }

    /// The force on the tip now, N.
    pub fn force_on_tip(&self, arm: &ArmParams, q: &Vec2, qd: &Vec2) -> Vec2 {
        self.tip_force(arm, q, qd, &arm::jacobian(arm, q))
    }

    /// After a sub-step, at the new (q, q̇): each hand's grip slides where its
    /// spring alone would pull harder than it can (the grab point is moved toward
    /// the tip until K |y0 − y| = max_force_n), and the peaks are kept.
    pub fn end_substep(&mut self, arm: &ArmParams, q: &Vec2, qd: &Vec2) {
        if !self.any {
            return;
        }
        let mut tip = None;
        for i in 0..self.len {
            let s = &mut self.slots[i];
            if s.phase != Phase::Active {
                continue;
            }
            if let Effect::HoldTip { stiffness_n_m, damping_n_s_m, max_force_n } = s.d.effect {
                let (y, yd) = *tip.get_or_insert_with(|| (arm::forward(arm, q), arm::jacobian(arm, q) * qd));
                let stretch = s.anchor - y;
                if stiffness_n_m * stretch.norm() > max_force_n {
                    s.anchor = y + stretch * (max_force_n / (stiffness_n_m * stretch.norm()));
                }
                let f = hand_force(stiffness_n_m, damping_n_s_m, max_force_n, s.anchor - y, yd);
                s.peak_force = s.peak_force.max(f.norm());
                s.peak_deflection = s.peak_deflection.max((s.anchor - y).norm());
            }
        }
    }
}

/// A hand's force on the tip: K·stretch − D·ẏ, no larger than `max_force`.
fn hand_force(k: f64, d: f64, max_force: f64, stretch: Vec2, yd: Vec2) -> Vec2 {
    let f = stretch * k - yd * d;
    let n = f.norm();
    if n > max_force {
        f * (max_force / n)
    } else {
        f
    }
}

/// Link 2 carrying a point mass `m` at its tip (l2 from joint 2): mass m2 + m, its
/// centre of mass moved to (m2 lc2 + m l2)/(m2 + m), and its inertia about the new
/// centre by the parallel-axis theorem, I2 + m2 (lc2' − lc2)² + m (l2 − lc2')².
pub fn with_payload(arm: &ArmParams, m: f64) -> ArmParams {
    let m2 = arm.m2 + m;
    let lc2 = (arm.m2 * arm.lc2 + m * arm.l2) / m2;
    let i2 = arm.i2 + arm.m2 * (lc2 - arm.lc2).powi(2) + m * (arm.l2 - lc2).powi(2);
    ArmParams { m2, lc2, i2, ..*arm }
}

/// A joint meets an obstacle: an inelastic impact that stops it. The obstacle's
/// impulse acts on that joint only, so the other joint's velocity changes by what
/// the coupling passes on: Δq̇ = −M⁻¹ eⱼ q̇ⱼ / (M⁻¹)ⱼⱼ (the free joint keeps its
/// momentum along the constraint). With the other joint already held, it simply
/// stops.
fn stop_joint(arm: &ArmParams, q: &Vec2, qd: &mut Vec2, joint: usize, held: [bool; 2]) {
    let other = 1 - joint;
    if held[other] {
        qd[joint] = 0.0;
        return;
    }
    let Some(m_inv) = arm::inertia(arm, q).try_inverse() else {
        qd[joint] = 0.0;
        return;
    };
    let v = qd[joint];
    qd[other] -= m_inv[(other, joint)] * v / m_inv[(joint, joint)];
    qd[joint] = 0.0;
}

/// A mass at rest grabbed by the tip: the impact is inelastic and the arm's
/// generalized momentum is conserved, M' q̇⁺ = M q̇⁻ (the mass brings none), on the
/// joints not held (a held one stays still, its share taken by the obstacle).
fn conserve_momentum(before: &Mat2, after: &Mat2, qd: &mut Vec2, held: [bool; 2]) {
    match held {
        [true, true] => {}
        [true, false] => qd[1] = before[(1, 1)] * qd[1] / after[(1, 1)],
        [false, true] => qd[0] = before[(0, 0)] * qd[0] / after[(0, 0)],
        [false, false] => {
            if let Some(inv) = after.try_inverse() {
                *qd = inv * (before * *qd);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const A: ArmParams = ArmParams::CICESE;

    fn spec(kind: DisturbanceKind) -> DisturbanceSpec {
        DisturbanceSpec {
            kind,
            at_s: 1.0,
            at_jitter_s: 0.0,
            duration_s: None,
            force: None,
            force_random: None,
            joint: None,
            mass_kg: None,
            stiffness_n_m: None,
            damping_n_s_m: None,
            max_force_n: None,
        }
    }

    #[test]
    fn each_kind_names_what_it_lacks_and_what_it_has_no_use_for() {
        let p = |s: DisturbanceSpec| problems(&[s], 1e-3);
        let f = p(spec(DisturbanceKind::TipForce));
        assert!(f.iter().any(|(k, w)| k == "disturbances[0].duration_s" && w.contains("missing")), "{f:?}");
        assert!(f.iter().any(|(k, w)| k == "disturbances[0].force" && w.contains("force_random")), "{f:?}");
        let f = p(DisturbanceSpec { mass_kg: Some(1.0), duration_s: Some(1.0), ..spec(DisturbanceKind::HoldTip) });
        assert_eq!(
            f,
            vec![("disturbances[0].mass_kg".into(), "a hold_tip has no mass_kg (only a payload has)".into())]
        );
        let f = p(DisturbanceSpec {
            at_s: -1.0,
            duration_s: Some(0.5),
            joint: Some(3),
            ..spec(DisturbanceKind::HoldJoint)
        });
        assert_eq!(f[0].0, "disturbances[0].at_s");
        assert!(f[0].1.starts_with("-1 s: expected 0–86400"), "{}", f[0].1);
        assert_eq!(
            f[1],
            ("disturbances[0].joint".into(), "3: expected 1–2 (joint 1 is the shoulder, 2 the elbow)".into())
        );
        let f = p(DisturbanceSpec { duration_s: Some(1.0), mass_kg: Some(2.0), ..spec(DisturbanceKind::Payload) });
        assert_eq!(f[0].0, "disturbances[0].duration_s");
        let ok =
            DisturbanceSpec { duration_s: Some(0.5), force: Some([0.0, -20.0]), ..spec(DisturbanceKind::TipForce) };
        assert!(p(ok).is_empty());
        assert!(p(DisturbanceSpec { duration_s: Some(1e-4), ..ok })[0].1.contains("at least one period"));
        assert_eq!(problems(&[ok; 17], 1e-3)[0].0, "disturbances");
    }

    /// The shipped hand on both shipped arms is stable at 10 sub-steps; a hand 500
    /// times stiffer is not, and is refused naming the sub-step.
    #[test]
    fn the_hand_is_checked_against_rk4() {
        let hold = DisturbanceSpec { duration_s: Some(0.5), ..spec(DisturbanceKind::HoldTip) };
        for arm in [ArmParams::CICESE, ArmParams::PELICAN] {
            assert!(plant_problems(&[hold], &arm, 1e-3, 10).is_empty());
        }
        let m = 1.0 / lightest_tip(&ArmParams::CICESE);
        assert!((m - 0.5027).abs() < 1e-3, "{m}");
        let stiff = DisturbanceSpec { stiffness_n_m: Some(1e9), ..hold };
        let p = plant_problems(&[stiff], &ArmParams::CICESE, 1e-3, 10);
        assert!(p.len() == 1 && p[0].1.contains("plant.substeps"), "{p:?}");
        assert!(plant_problems(&[stiff], &ArmParams::CICESE, 1e-3, 200).is_empty());
    }

    #[test]
    fn a_logged_set_up_tells_its_disturbances() {
        let text = "[arm]\nl1 = 0.45\nl2 = 0.45\nlc1 = 0.091\nlc2 = 0.048\nm1 = 23.902\nm2 = 3.880\ni1 = 1.266\ni2 = 0.093\ng = 9.81\n[sim]\nseed = 7\n[[disturbances]]\nkind = \"hold_tip\"\nat_s = 2.0\nat_jitter_s = 0.5\nduration_s = 0.5\n";
        let d = of_set_up(text).unwrap();
        let s =
            DisturbanceSpec { at_s: 2.0, at_jitter_s: 0.5, duration_s: Some(0.5), ..spec(DisturbanceKind::HoldTip) };
        assert_eq!(d, timeline(&[s], 7, &ArmParams::CICESE));
        let Effect::HoldTip { damping_n_s_m, .. } = d[0].effect else { panic!() };
        assert_eq!(damping_n_s_m, critical_damping(&A, HOLD_STIFFNESS_N_M));
        assert!((damping_n_s_m - 10027.0).abs() < 1.0, "{damping_n_s_m}");
        assert!(of_set_up("name = \"none\"").unwrap_err().contains("arm"));
    }

    #[test]
    fn random_elements_come_from_the_seed_one_stream_per_entry() {
        let r = DisturbanceSpec {
            at_jitter_s: 0.2,
            duration_s: Some(0.5),
            force_random: Some(RandomForce { magnitude: 20.0 }),
            ..spec(DisturbanceKind::TipForce)
        };
        let fixed = DisturbanceSpec { force: Some([1.0, 2.0]), force_random: None, at_jitter_s: 0.0, ..r };
        let a = timeline(&[r, r], 7, &A);
        assert_eq!(a, timeline(&[r, r], 7, &A), "the same seed, the same draws");
        assert_ne!(a[0].effect, a[1].effect, "each entry its own stream");
        assert_ne!(a[0], timeline(&[r], 8, &A)[0], "another seed, other draws");
        assert_eq!(timeline(&[fixed, r], 7, &A)[1].start_s, Disturbance::resolve(&r, 1, 7, &A).start_s);
        for d in &a {
            let Effect::TipForce { force } = d.effect else { panic!() };
            assert!((Vec2::from(force).norm() - 20.0).abs() < 1e-12);
            assert!((1.0..1.2).contains(&d.start_s) && d.end_s == d.start_s + 0.5);
        }
        let f = timeline(&[fixed], 1, &A)[0];
        assert_eq!((f.start_s, f.end_s, f.effect), (1.0, 1.5, Effect::TipForce { force: [1.0, 2.0] }));
        assert_eq!(timeline(&[fixed], 1, &A), timeline(&[fixed], 99, &A), "nothing random: the seed does not matter");
    }

    /// The payload's link 2 has the mass, first moment and inertia about joint 2 of
    /// the link plus a point mass at l2.
    #[test]
    fn a_payload_adds_a_point_mass_at_the_tip() {
        let a = ArmParams::CICESE;
        let p = with_payload(&a, 2.0);
        assert!((p.m2 - 5.88).abs() < 1e-12);
        assert!((p.m2 * p.lc2 - (a.m2 * a.lc2 + 2.0 * a.l2)).abs() < 1e-12);
        let about_joint = |x: &ArmParams| x.i2 + x.m2 * x.lc2 * x.lc2;
        assert!((about_joint(&p) - (about_joint(&a) + 2.0 * a.l2 * a.l2)).abs() < 1e-12);
        assert!(p.problems().is_empty());
    }
}
